"""Paper Sec. IV-B in simulation: 4 wires on two trees, y from -0.5 m to +0.5 m by tensions."""

import numpy as np
import pytest

pytestmark = pytest.mark.slow
HALF = 0.13  # cube half edge [m]


def step_window(reader, name):
    times = [t for t, m in reader.read_topic("/mission/step") if m["name"] == name]
    return times[0], times[-1]


def test_mission_succeeds_and_moves_tree_to_tree(mission_log):
    code, reader = mission_log("outdoor_trees")
    assert code == 0
    truth = reader.read_topic("/sim/truth")
    t = np.array([x[0] for x in truth])
    y = np.array([m["position"][1] for _, m in truth])
    z = np.array([m["position"][2] for _, m in truth])
    a, b = step_window(reader, "traverse_to_right_tree")
    lift_end = step_window(reader, "lift_off")[1]
    print(
        f"outdoor_trees: y at traverse start {np.interp(a, t, y):.3f} m, "
        f"at end {np.interp(b, t, y):.3f} m; min z during traverse "
        f"{z[(t >= a) & (t <= b)].min():.3f} m"
    )
    assert np.interp(lift_end, t, y) <= -0.45
    assert np.interp(b, t, y) >= 0.45
    # once lifted off, the cube does not touch the ground during the traverse
    assert z[(t >= a) & (t <= b)].min() > HALF + 0.05


def test_no_tension_above_the_rating(mission_log):
    _, reader = mission_log("outdoor_trees")
    assert max(max(m["tensions"]) for _, m in reader.read_topic("/sim/truth")) <= 180.0
    for _, m in reader.read_topic("/cubix/tension"):
        assert max(m["reference"]) <= 180.0
