"""One run per fault kind: the failsafe reacts in time, tensions stay in bounds,
the robot ends in its safe state, exit code 1, and the log is complete."""

from pathlib import Path

import numpy as np
import pytest

from cubix_mission.cli import main
from cubix_mission.log import LogReader

# one xdist worker runs the whole module: its module-scoped fixture is built once
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("faults")]
ROOT = Path(__file__).resolve().parents[2]
T_FAULT = 5.0

# kind, --inject text, expected fault kind, reaction time bound [s] (docs/safety.md)
CASES = [
    ("wire_break", "wire_break@5.0:wire=w5", "anchor_lost", 0.5),
    ("anchor_slip", "anchor_slip@5.0:wire=w5", "anchor_lost", 1.0),
    ("odometry_dropout", "odometry_dropout@5.0:duration=1", "odometry_lost", 0.2),
    ("motor_saturation", "motor_saturation@5.0:wire=w5,factor=0.05", "motor_saturation", 0.5),
    # 400 N sideways: the wrench is out of reach (0.5 s on the bounds), or first a wire on
    # the far side pays out beyond its anchor's distance (0.29 s since the controller
    # models the layered drum, whose lighter reflected inertia the gust pulls out faster)
    ("gust", "gust@5.0:force=400/0/0", ("wrench_unreachable", "wire_slack"), 1.0),
    # a body 6x as heavy as modelled (the back-driven gears hold a held wire up to ~2x
    # its command, so 3x, which sank the body beyond 30 mm before, now sags 10 mm)
    ("model_mismatch", "model_mismatch@5.0:mass=6.0", "tracking_lost", 2.0),
]


@pytest.fixture(scope="module")
def hover_mission(tmp_path_factory):
    text = (ROOT / "missions" / "frame_8wire.yaml").read_text()
    text = text.split("  - move:\n      name: over_the_box")[0].replace(
        "name: frame_8wire", "name: frame_hover"
    )
    path = tmp_path_factory.mktemp("faults") / "frame_hover.yaml"
    path.write_text(text + "  - hold: {name: hover, duration: 6.0}\n")
    return path


@pytest.mark.parametrize("kind,inject,expected,bound", CASES, ids=[c[0] for c in CASES])
def test_fault_is_survived_safely(hover_mission, tmp_path, kind, inject, expected, bound):
    log = tmp_path / f"{kind}.mcap"
    args = ["run", str(hover_mission), "--log", str(log), "--inject", inject, "--quiet"]
    code = main([*args, "--reality", "ideal"])
    assert code == 1
    reader = LogReader(log)
    assert not reader.truncated
    faults = [(t, m) for t, m in reader.read_topic("/mission/fault")]
    first = next((t, m) for t, m in faults if m["kind"] != "safe_stop")
    print(
        f"{kind}: detected as {first[1]['kind']} after {first[0] - T_FAULT:.3f} s: "
        f"{first[1]['message']}"
    )
    assert first[1]["kind"] in ((expected,) if isinstance(expected, str) else expected)
    assert 0.0 <= first[0] - T_FAULT <= bound
    # the simulator's own record of the injection, on /sim/event at its time
    injected = [m for _, m in reader.read_topic("/sim/event") if m["kind"] == "fault_injected"]
    assert [m["data"]["fault"] for m in injected] == [kind]
    assert abs(injected[0]["t"] - T_FAULT) < 2e-3
    assert any(m["kind"] == "safe_stop" for _, m in faults)
    for _, m in reader.read_topic("/cubix/tension"):
        assert max(m["reference"]) <= max(m["max"]) + 1e-6
    _, last = reader.read_topic("/cubix/current")[-1]
    assert set(last["modes"]) == {"brake"}
    steps = [m for _, m in reader.read_topic("/mission/step")]
    assert steps[-1]["status"] == "failed" and steps[-1]["name"] == "hover"
    _, truth = reader.read_topic("/sim/truth")[-1]
    # the gust's body rebounds on the braked wires (up to ~1 m/s) when the run ends 0.4 s
    # after a slack-wire stop: bounded and no wire broke, but not yet at rest
    assert np.linalg.norm(truth["linear_velocity"]) < (1.5 if kind == "gust" else 0.5)
    assert kind == "wire_break" or not any(truth["broken"])
    assert truth["position"][2] > 0.0  # still in the frame, nothing fell through the floor


def test_current_held_at_the_driver_limit_stops_the_run(hover_mission, tmp_path):
    """Drivers too weak for the lift (0.3 A, about 20 N of stall tension): the
    controller's currents sit on the clamp, the run stops safely within 0.5 s of it."""
    robot = (ROOT / "cubix_mission" / "data" / "cubix.yaml").read_text()
    assert "  current_limit: 3.0 " in robot
    (tmp_path / "weak.yaml").write_text(
        robot.replace("  current_limit: 3.0 ", "  current_limit: 0.3 ")
    )
    mission = tmp_path / "weak_lift.yaml"
    mission.write_text(hover_mission.read_text().replace("robot: cubix", "robot: weak.yaml"))
    log = tmp_path / "weak.mcap"
    assert main(["run", str(mission), "--log", str(log), "--quiet", "--reality", "ideal"]) == 1
    reader = LogReader(log)
    faults = [m for _, m in reader.read_topic("/mission/fault")]
    assert faults[0]["kind"] == "current_clamped"
    assert any(f["kind"] == "safe_stop" for f in faults)
    fault_t = next(t for t, m in reader.read_topic("/mission/fault"))
    onset = None  # start of the clamped stretch that ended in the fault (100 Hz log)
    for t, m in reader.read_topic("/cubix/current"):
        if t > fault_t:
            break
        onset = (onset if onset is not None else t) if any(m["clamped"]) else None
    assert onset is not None and fault_t - onset <= 0.5 + 0.02
    _, last = reader.read_topic("/cubix/current")[-1]
    assert set(last["modes"]) == {"brake"}
