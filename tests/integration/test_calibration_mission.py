"""``calibrate_anchors`` in the simulator: frame_8wire up to its first move, with the
frame's anchors 5 cm (per axis) off the mission's. Without the step the wire-length
monitor stops ``lift_off`` (the encoders disagree with the nominal anchors by ~6 cm);
with it the anchors come within 1 cm of ``/sim/truth`` and the lift succeeds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cubix_mission.cli import main
from cubix_mission.log_reader import LogReader
from cubix_mission.schemas import topics

MISSION = Path(__file__).resolve().parents[2] / "missions" / "frame_8wire.yaml"
CALIBRATE = "  - calibrate_anchors: {name: calibrate, around: {position: [0.0, 0.0, 0.30]}}\n"


def write(tmp_path: Path, calibrate: bool) -> tuple[Path, Path]:
    text = MISSION.read_text().split("  - move:\n      name: over_the_box")[0]
    if calibrate:
        text = text.replace("tension: 10.0}\n", "tension: 10.0}\n" + CALIBRATE, 1)
    mission = tmp_path / ("cal.yaml" if calibrate else "plain.yaml")
    mission.write_text(text)
    reality = tmp_path / "off5.yaml"
    reality.write_text("preset: ideal\nanchor_offset_frame: 0.05\n")
    return mission, reality


@pytest.mark.slow
def test_calibrated_anchors_let_the_lift_run_and_are_within_1_cm(tmp_path, capsys):
    mission, reality = write(tmp_path, calibrate=True)
    log = tmp_path / "cal.mcap"
    assert main(["run", str(mission), "--reality", str(reality), "--log", str(log), "--quiet"]) == 0
    reader = LogReader(log)
    ((_, record),) = reader.read_topic(topics.CALIBRATION)
    assert record["status"] == "calibrated"
    truth = reader.read_topic(topics.TRUTH)[-1][1]["anchors"]
    for wire in record["wires"]:
        true = [truth[int(wire["name"][1:])][k] for k in "xyz"]
        error = np.linalg.norm(np.subtract(wire["anchor"], true))
        before = np.linalg.norm(np.subtract(wire["anchor_nominal"], true))
        assert error < 0.01 and before > 0.03, (wire["name"], error, before)
        assert error < 3.0 * wire["anchor_sigma_max"] + 1e-3
    # the review shows the same: the calibrated and the nominal anchors against the truth
    capsys.readouterr()
    assert main(["review", str(log), "--json"]) == 0
    (cal,) = json.loads(capsys.readouterr().out)["calibration"]
    assert cal["status"] == "calibrated" and len(cal["wires"]) == len(record["wires"])
    for row, wire in zip(cal["wires"], record["wires"], strict=True):
        true = [truth[int(wire["name"][1:])][k] for k in "xyz"]
        assert abs(row["error"] - np.linalg.norm(np.subtract(wire["anchor"], true))) < 1e-9
        assert (
            abs(row["error_nominal"] - np.linalg.norm(np.subtract(wire["anchor_nominal"], true)))
            < 1e-9
        )
        assert row["error"] < row["error_nominal"]


@pytest.mark.slow
def test_without_it_the_wire_length_monitor_stops_the_lift(tmp_path):
    mission, reality = write(tmp_path, calibrate=False)
    log = tmp_path / "plain.mcap"
    assert main(["run", str(mission), "--reality", str(reality), "--log", str(log), "--quiet"]) == 1
    faults = [m["kind"] for _, m in LogReader(log).read_topic(topics.FAULT)]
    assert "wire_slack" in faults


TREES = Path(__file__).resolve().parents[2] / "missions" / "three_trees.yaml"
#: the trunks' anchors, not the measured branch's (w6, to pine_branch): from +-7 cm poses
#: a 3 m anchor's side is known to about 1 deg, 5 cm, so its 4 mm would get worse
CALIBRATE_TREES = (
    "- calibrate_anchors: {name: calibrate, around: {position: [0.0, 0.0, 0.25]},\n"
    "    wires: [w0, w1, w2, w3, w4, w5, w7]}\n"
)


@pytest.mark.slow
@pytest.mark.parametrize("calibrate", [True, False])
def test_trees_10_cm_off_calibrate_on_the_nominal_plant(tmp_path, calibrate):
    """three_trees up to its lift, every tree anchor 10 cm (per axis) off, on ``nominal``
    seed 0. Without the step the lift stops at once (a slack wire: the encoders disagree
    with the nominal anchors by ~13 cm). With it the trunks' anchors come within 2 cm
    (1 cm on average) and the lift runs. Far anchors are judged by the angle they are
    known to: ``w1``'s 1-sigma of 12.3 mm at 1.24 m (0.57 deg) is accepted, while the
    absolute 10 mm alone refuses it and two others."""
    full = TREES.read_text()
    text = full.split("- move:\n    name: toward_oak")[0] + "wires:" + full.split("\nwires:")[1]
    if calibrate:
        text = text.replace("tension: 10.0}\n", "tension: 10.0}\n" + CALIBRATE_TREES, 1)
    mission = tmp_path / "trees.yaml"
    mission.write_text(text)
    reality = tmp_path / "trees10.yaml"
    reality.write_text("preset: nominal\nanchor_offset_tree: 0.10\n")
    log = tmp_path / "trees.mcap"
    args = ["run", str(mission), "--reality", str(reality), "--log", str(log), "--quiet"]
    code = main([*args, "--seed", "0"])
    reader = LogReader(log)
    steps = {m["name"]: m for _, m in reader.read_topic(topics.STEP)}
    if not calibrate:
        assert code == 1 and steps["lift"]["status"] == "failed"
        assert "wire_slack" in [m["kind"] for _, m in reader.read_topic(topics.FAULT)]
        return
    assert code == 0, [m["message"] for m in steps.values() if m["status"] == "failed"]
    ((_, record),) = reader.read_topic(topics.CALIBRATION)
    truth = reader.read_topic(topics.TRUTH)[-1][1]["anchors"]
    errors = []
    for wire in record["wires"]:
        true = [truth[int(wire["name"][1:])][k] for k in "xyz"]
        errors.append(np.linalg.norm(np.subtract(wire["anchor"], true)))
        before = np.linalg.norm(np.subtract(wire["anchor_nominal"], true))
        assert errors[-1] < 0.02 and before > 0.05, (wire["name"], errors[-1], before)
    assert np.mean(errors) < 0.01
