"""Direct-tension steps check what the body did (issue 14 item 2): a body that does
not rise under targets pulling more than its weight fails the step (safe stop,
exit 1, the reason in the log), and ``expect:`` states lift-off or a position."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from cubix_mission.log import LogReader
from tests.integration.conftest import MISSIONS, run_mission

pytestmark = pytest.mark.slow
OT = (MISSIONS / "outdoor_trees.yaml").read_text()
LIFT = "      ramp: 4.0\n      hold: 4.0\n"


def run(tmp_path: Path, text: str = OT, *extra: str) -> tuple[int, LogReader]:
    path = tmp_path / "m.yaml"
    path.write_text(text)
    log = tmp_path / "m.mcap"
    return run_mission(path, log, *extra), LogReader(log)


#: the heavy body stays down: it rises at most a rounded millimetre
RISE_UNDER_1_MM = re.compile(r"the body rose [01] mm \(odometry")


def step_end(reader: LogReader, name: str) -> dict:
    ends = [m for _, m in reader.read_topic("/mission/step") if m["name"] == name]
    return ends[-1]


def with_expect(expect: str) -> str:
    assert LIFT in OT
    return OT.replace(LIFT, LIFT + f"      expect: {expect}\n", 1)


def test_a_body_heavier_than_modelled_fails_the_lift_off_and_brakes(tmp_path, mission_log):
    code, reader = run(tmp_path, OT, "--inject", "model_mismatch@0:mass=3")
    assert code == 1
    end = step_end(reader, "lift_off")
    assert end["status"] == "failed"
    # (since the controller models the layered drums the stay-down reads 0.5-1 mm)
    assert "did not respond" in end["message"] and RISE_UNDER_1_MM.search(end["message"]), end
    faults = [m for _, m in reader.read_topic("/mission/fault") if m["kind"] == "safe_stop"]
    assert faults and "lift_off" in faults[0]["message"]
    last = list(reader.read_topic("/cubix/current"))[-1][1]
    assert set(last["modes"]) == {"brake"}
    # the same mission with the modelled mass still lifts off and succeeds
    code, reader = mission_log("outdoor_trees")
    assert code == 0
    assert "the body rose" in step_end(reader, "lift_off")["message"]


def test_expect_lift_off_and_position_are_met_by_the_normal_run(tmp_path):
    code, reader = run(
        tmp_path, with_expect("{lift_off: true, position: [0.0, -0.6, 0.44], tolerance: 0.1}")
    )
    assert code == 0, step_end(reader, "lift_off")


def test_an_expected_position_that_is_not_reached_fails(tmp_path):
    code, reader = run(tmp_path, with_expect("{position: [0.0, 0.6, 0.45], tolerance: 0.05}"))
    assert code == 1
    end = step_end(reader, "lift_off")
    assert (
        end["status"] == "failed"
        and "expected the body at (0.000, 0.600, 0.450) m" in end["message"]
    )


def test_expect_lift_off_names_the_rise(tmp_path):
    text = with_expect("{lift_off: true}")
    code, reader = run(tmp_path, text, "--inject", "model_mismatch@0:mass=3")
    assert code == 1
    message = step_end(reader, "lift_off")["message"]
    assert "expected the body to lift off (rise >= 30 mm), but" in message
    assert RISE_UNDER_1_MM.search(message), message
