"""Static equilibrium of the hanging body: balance residual, bounds, and the pose
an independent root-finder (scipy.optimize.root) finds for the same tensions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import root

from cubix_mission.cli import main
from cubix_mission.dynamics import GRAVITY, BodyModel
from cubix_mission.errors import MissionError
from cubix_mission.mission.schema import load_mission
from cubix_mission.planning.equilibrium import solve_equilibrium
from cubix_mission.preflight import check_mission
from cubix_mission.spatial import matrix_from_rpy

# one xdist worker runs the whole module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("equilibrium")


@pytest.fixture(scope="module")
def trees():
    mission = load_mission("missions/outdoor_trees.yaml")
    wires = sorted(mission.wires, key=lambda w: w.winch)
    exits = np.asarray(mission.robot.exit_points_in_body)[[w.winch for w in wires]]
    anchors = np.array([w.anchor_position for w in wires])
    return mission, BodyModel(mission.robot), exits, anchors


def independent_balance(body, exits, anchors, x, f):
    """W f - (gravity) written out by hand: s_i, r_i x s_i and m g at the CoM."""
    R = matrix_from_rpy(x[3:])
    rho = exits @ R.T
    d = anchors - (x[:3] + rho)
    s = d / np.linalg.norm(d, axis=1)[:, None]
    weight = np.array([0.0, 0.0, body.mass * GRAVITY])
    force = s.T @ f - weight
    moment = np.cross(rho, s).T @ f - np.cross(R @ body.com_in_body, weight)
    return np.concatenate([force, moment])


def test_outdoor_trees_hand_numbers_are_the_equilibrium(trees):
    """missions/outdoor_trees.yaml: 20.16 N / 14.52 N hold the cube at y = -0.6 m,
    z = 0.45 m, rolled about 12 degrees."""
    mission, body, exits, anchors = trees
    eq = solve_equilibrium(body, exits, anchors, [0.0, -0.6, 0.45], 5.0, 180.0)
    assert eq.ok and eq.residual < 1e-6
    # wires: right_e, right_w, left_w, left_e
    np.testing.assert_allclose(eq.tensions, [14.52, 14.52, 20.16, 20.16], atol=0.01)
    assert abs(np.degrees(eq.rpy[0])) == pytest.approx(12.0, abs=0.5)


@pytest.mark.parametrize("target", [[0.0, -0.6, 0.45], [0.0, 0.3, 0.6], [0.05, 0.0, 0.8]])
def test_independent_root_finder_finds_the_same_pose(trees, target):
    mission, body, exits, anchors = trees
    eq = solve_equilibrium(body, exits, anchors, target, 5.0, 180.0)
    assert eq.ok, eq.message
    assert np.all(eq.tensions >= 5.0) and np.all(eq.tensions <= 180.0)
    x = np.concatenate([target, eq.rpy])
    residual = independent_balance(body, exits, anchors, x, eq.tensions)
    assert np.max(np.abs(residual)) < 1e-6  # N and N m
    # with these tensions, where does the body balance? start 3 cm / 3 deg away
    sol = root(
        lambda y: independent_balance(body, exits, anchors, y, eq.tensions),
        x + [0.03, -0.03, 0.03, 0.05, -0.05, 0.05],
        method="lm",
        options={"xtol": 1e-14, "ftol": 1e-14},
    )
    assert sol.success
    np.testing.assert_allclose(sol.x, x, atol=1e-6)


def test_out_of_reach_says_so(trees):
    mission, body, exits, anchors = trees
    eq = solve_equilibrium(body, exits, anchors, [0.0, 0.0, 2.5], 5.0, 180.0)
    assert not eq.ok
    assert "no equilibrium at [0.0, 0.0, 2.5] m" in eq.message


TREES_BY_POSE = """steps:
  - attach_anchor: {name: tie_wires, wires: all, slack: 0.05}
  - tension_up: {name: take_up_slack, wires: all, tension: 8.0, timeout: 30}
  - tension:
      name: lift_off
      to: {position: [0.0, -0.6, 0.45]}
      ramp: 4.0
      hold: 4.0
      expect: {position: [0.0, -0.6, 0.45], tolerance: 0.1}
"""


def pose_mission(tmp_path, steps=TREES_BY_POSE):
    head = Path("missions/outdoor_trees.yaml").read_text().split("steps:\n")[0]
    path = tmp_path / "trees_by_pose.yaml"
    path.write_text(head + steps)
    return path


def test_tension_step_by_pose_is_checked_and_reached(tmp_path):
    """``tension: {to: {position}}``: check reports the equilibrium, the run gets there."""
    path = pose_mission(tmp_path)
    report = check_mission(load_mission(path))
    assert report.flyable, report.format()
    (note,) = [n for s in report.steps for n in s.notes if n.startswith("to [0.0, -0.6, 0.45]")]
    assert "right_e 14.52 N" in note and "left_w 20.16 N" in note and "[-12.2, " in note
    log = tmp_path / "run.mcap"
    assert main(["run", str(path), "--log", str(log), "--quiet", "--reality", "ideal"]) == 0


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("to: {position: [0.0, -0.6, 0.45]}", "to: {position: [0.0, 0.0, 2.5]}", "no equilibrium"),
        ("      to: {position: [0.0, -0.6, 0.45]}\n", "", "give either 'targets'"),
    ],
)
def test_tension_step_by_pose_errors(tmp_path, old, new, match):
    path = pose_mission(tmp_path, TREES_BY_POSE.replace(old, new))
    try:
        report = check_mission(load_mission(path))
    except MissionError as e:
        assert match in str(e)
        return
    assert not report.flyable and match in report.format()


def test_outdoor_trees_moves_by_pose_to_the_hand_computed_tensions(tmp_path):
    """missions/outdoor_trees.yaml gives its hanging moves as positions: check reports
    the hand-computed tensions and the self-levelling roll for them, and the same
    mission written with those numbers as targets is flyable too."""
    text = Path("missions/outdoor_trees.yaml").read_text()
    report = check_mission(load_mission("missions/outdoor_trees.yaml"))
    assert report.flyable, report.format()
    notes = {s.name: " ".join(s.notes) for s in report.steps}
    assert "rpy [-12.2, 0.0, 0.0] deg" in notes["lift_off"]
    assert "left_w 20.16 N, left_e 20.16 N" in notes["lift_off"]
    assert "right_e 14.52 N, right_w 14.52 N" in notes["lift_off"]
    assert "rpy [12.2, 0.0, 0.0] deg" in notes["traverse_to_right_tree"]
    assert "right_e 20.16 N, right_w 20.16 N" in notes["traverse_to_right_tree"]
    hand = text.replace(
        "to: {position: [0.0, -0.6, 0.45]}",
        "targets: {left_w: 20.16, left_e: 20.16, right_e: 14.52, right_w: 14.52}",
    ).replace(
        "to: {position: [0.0, 0.6, 0.45]}",
        "targets: {left_w: 14.52, left_e: 14.52, right_e: 20.16, right_w: 20.16}",
    )
    assert "to: {position" not in hand.split("steps:\n")[1]
    (tmp_path / "hand.yaml").write_text(hand)
    assert check_mission(load_mission(tmp_path / "hand.yaml")).flyable


def test_a_position_under_the_ground_fails_the_check(tmp_path):
    """A balance the body cannot hang in (a corner under the ground) is refused."""
    path = pose_mission(tmp_path, TREES_BY_POSE.replace("0.45]}\n", "0.10]}\n", 1))
    report = check_mission(load_mission(path))
    assert not report.flyable
    (bad,) = [v for v in report.steps if not v.ok]
    assert bad.name == "lift_off"
    assert "its lowest corner at z=-0.0" in bad.problems[0]
    assert "under the ground (0 m)" in bad.problems[0]


def test_a_wire_of_zero_length_is_no_equilibrium_not_a_crash(trees):
    mission, body, exits, anchors = trees
    eq = solve_equilibrium(body, exits, anchors, anchors[0] - exits[0], 5.0, 180.0)
    assert not eq.ok and "zero length" in eq.message


def test_reachable_region_of_the_two_tree_layout(trees):
    from cubix_mission.planning.equilibrium import reachable_region

    mission = trees[0]
    grid, ok = reachable_region(mission, points=3)
    reachable = {tuple(np.round(p, 2)) for p in grid[ok]}
    assert (0.0, 0.0, 0.83) in reachable  # between the trees, below the anchors
    assert not any(p[2] > 1.3 for p in reachable)  # not up at the anchors' height


def test_a_hooked_payload_is_held_too(trees):
    """``to`` with a box hooked: the tensions balance body and box, each weight at its
    own centre (written out from the robot description and the payload, not from the
    combined model the solver uses)."""
    from types import SimpleNamespace

    from cubix_mission.planning.equilibrium import targets_for_position

    mission, _, exits, anchors = trees
    robot = mission.robot
    box = SimpleNamespace(
        mass=1.5,
        hook_offset_in_body=np.array([0.0, 0.0, -0.23]),
        inertia_about_com=np.eye(3) * 1e-3,
    )
    position = np.array([0.0, -0.3, 0.7])
    targets, eq = targets_for_position(robot, mission.wires, box, position, 5.0, 180.0)
    assert eq.ok, eq.message
    f = np.array([targets[w.name] for w in sorted(mission.wires, key=lambda w: w.winch)])
    R = matrix_from_rpy(eq.rpy)
    rho = exits @ R.T
    d = anchors - (position + rho)
    s = d / np.linalg.norm(d, axis=1)[:, None]
    down = np.array([0.0, 0.0, -GRAVITY])
    force = s.T @ f + (robot.mass + box.mass) * down
    moment = np.cross(rho, s).T @ f
    moment += np.cross(R @ robot.com_in_body, robot.mass * down)
    moment += np.cross(R @ box.hook_offset_in_body, box.mass * down)
    assert np.max(np.abs(np.concatenate([force, moment]))) < 1e-6
    without, _ = targets_for_position(robot, mission.wires, None, position, 5.0, 180.0)
    assert sum(targets.values()) > sum(without.values()) + 5.0
