"""Closed loop: the control core drives the simulator only through currents and
sees it only through odometry and encoders (the 1 m 8-wire frame)."""

import numpy as np
import pytest

from cubix_mission.control import PoseController
from cubix_mission.environment import Environment, Payload
from cubix_mission.layouts import frame_8wire_layout
from cubix_mission.robot import load_robot
from cubix_mission.spatial import log_so3, matrix_from_quat_xyzw
from cubix_mission.trajectory import Pose, Trajectory
from sim import SimRobot, SimWorld

ROBOT = load_robot()
LAYOUT = frame_8wire_layout()
HOOK = np.array([0.0, 0.0, -0.23])


def suspended_world(p0):
    box = Payload("box", np.asarray(p0) + HOOK, np.array([0.15, 0.15, 0.15]), 1.0, HOOK)
    world = SimWorld(ROBOT, Environment(payloads=(box,)), seed=3, start_position=p0)
    for winch, anchor in zip(LAYOUT.winches, LAYOUT.anchors_in_world, strict=True):
        world.attach_wire(winch, anchor, slack=0.0)
    world.attach_payload("box", max_distance=0.01)
    ctrl = PoseController(ROBOT, LAYOUT)
    ctrl.set_payload(box.mass, HOOK, box.inertia_about_com)
    return world, SimRobot(world), ctrl


def run(world, robot, ctrl, traj, t_end):
    errors = []
    dt = 1e-3
    t = world.now()
    while t < t_end:
        state = robot.read()
        ref = traj.sample(t)
        robot.command(ctrl.step(state, ref))
        t += dt
        world.sleep_until(t)
        truth = world.truth()
        R = matrix_from_quat_xyzw(truth["quat_xyzw"])
        ref_now = traj.sample(world.now())
        errors.append(
            (
                world.now(),
                np.linalg.norm(ref_now.position - truth["position_in_world"]),
                np.linalg.norm(log_so3(ref_now.rotation @ R.T)),
            )
        )
    return np.array(errors)


@pytest.mark.slow
def test_hold_with_payload_within_2mm_and_half_a_degree():
    p0 = np.array([0.0, 0.0, 0.305])  # box resting on the ground under the hook
    world, robot, ctrl = suspended_world(p0)
    up = Pose(p0 + [0, 0, 0.2])
    run(world, robot, ctrl, Trajectory.between(Pose(p0), up, 2.0), 2.0)
    err = run(world, robot, ctrl, Trajectory.between(up, up, 0.01), 6.0)
    settled = err[err[:, 0] > 3.0]
    pos_rms = np.sqrt(np.mean(settled[:, 1] ** 2))
    ang_rms = np.degrees(np.sqrt(np.mean(settled[:, 2] ** 2)))
    print(
        f"hold with 1.0 kg payload: position RMS {pos_rms * 1000:.2f} mm, "
        f"orientation RMS {ang_rms:.3f} deg"
    )
    assert pos_rms < 0.002
    assert ang_rms < 0.5
    assert not any(world.truth()["broken"])


@pytest.mark.slow
def test_vertical_045m_spline_move_tracks():
    p0 = np.array([0.0, 0.0, 0.305])
    world, robot, ctrl = suspended_world(p0)
    hold = Pose(p0)
    run(world, robot, ctrl, Trajectory.between(hold, hold, 0.01), 1.5)
    move = Trajectory.between(hold, Pose(p0 + [0, 0, 0.45]), 4.0, start_time=world.now())
    err = run(world, robot, ctrl, move, world.now() + 4.5)
    pos_rms = np.sqrt(np.mean(err[:, 1] ** 2))
    ang_rms = np.degrees(np.sqrt(np.mean(err[:, 2] ** 2)))
    print(
        f"0.45 m lift in 4 s with 1.0 kg: position RMS {pos_rms * 1000:.2f} mm, "
        f"max {err[:, 1].max() * 1000:.2f} mm, orientation RMS {ang_rms:.3f} deg"
    )
    assert pos_rms < 0.005
    assert ang_rms < 1.0
    truth = world.truth()
    assert truth["position_in_world"][2] == pytest.approx(p0[2] + 0.45, abs=0.005)
