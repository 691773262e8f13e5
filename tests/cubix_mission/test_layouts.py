"""The 8-wire frame layout: wrench-closed with margin over the box-lift workspace."""

import numpy as np

from cubix_mission.feasibility import capacity_margin, is_wrench_closed
from cubix_mission.kinematics import wire_matrix
from cubix_mission.layouts import corner_name, frame_8wire_layout
from cubix_mission.robot import load_robot
from cubix_mission.spatial import matrix_from_rpy, transform_from

ROBOT = load_robot()
LAYOUT = frame_8wire_layout()
REQUIRED = np.array([0, 0, (ROBOT.mass + 1.0) * 9.80665, 0, 0, 0])  # body + 1.0 kg box
DISTURBANCE = np.array([10, 10, 10, 1, 1, 1.0])  # N, N m
#: documented in docs/layouts.md: worst margin over the lift workspace grid
MIN_MARGIN = 9.0


def workspace_poses():
    """Box-lift workspace: body centre y in [-0.2, 0.2], z in [0.30, 0.76] (0.45 m of lift
    plus clearance), x in [-0.05, 0.05], tilts up to 3 degrees."""
    for x in (-0.05, 0.0, 0.05):
        for y in np.linspace(-0.2, 0.2, 5):
            for z in np.linspace(0.30, 0.76, 7):
                for rpy in ([0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]):
                    yield transform_from(matrix_from_rpy(rpy), [x, y, z])


def test_margin_positive_over_the_whole_workspace():
    margins = []
    for T in workspace_poses():
        W = wire_matrix(T, ROBOT.exit_points_in_body, LAYOUT.anchors_in_world)
        res = capacity_margin(W, ROBOT.f_min, ROBOT.f_max, REQUIRED, DISTURBANCE)
        margins.append(res.margin)
    print(
        f"capacity margin over {len(margins)} poses: min {min(margins):.1f} N, "
        f"median {np.median(margins):.1f} N"
    )
    assert min(margins) > MIN_MARGIN


def test_wrench_closed_and_wires_leave_outward():
    for T in workspace_poses():
        W = wire_matrix(T, ROBOT.exit_points_in_body, LAYOUT.anchors_in_world)
        assert is_wrench_closed(W)
        R, p = T[:3, :3], T[:3, 3]
        for b, a in zip(ROBOT.exit_points_in_body, LAYOUT.anchors_in_world, strict=True):
            d = R.T @ (a - (p + R @ b))
            d /= np.linalg.norm(d)
            # the wire leaves its vertical relay edge outward in x or y: it does not cross the body
            assert max(np.sign(b[0]) * d[0], np.sign(b[1]) * d[1]) > 0.05


def test_corner_names():
    assert corner_name(0) == "bottom_nx_ny" and corner_name(7) == "top_px_py"
