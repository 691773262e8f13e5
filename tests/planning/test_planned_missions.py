"""The missions ``plan`` wrote (missions/gantry_2m.yaml, missions/three_trees.yaml,
missions/pillar_hall.yaml): flyable by the check, and one run on the simulator
reaches its targets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cubix_mission.cli import main
from cubix_mission.log import LogReader
from cubix_mission.mission.schema import load_mission
from cubix_mission.preflight import check_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.mark.parametrize("name", ["gantry_2m", "three_trees", "pillar_hall"])
def test_planned_missions_pass_the_check(name):
    mission = load_mission(MISSIONS / f"{name}.yaml")
    assert (MISSIONS / f"{name}.yaml").read_text().startswith("# Planned by `cubix-mission plan`")
    report = check_mission(mission)
    assert report.flyable, report.format()


@pytest.mark.slow
def test_three_trees_runs_to_its_targets(tmp_path):
    """8 wires to three trees and a branch (heights chosen on the trunks' ranges)."""
    log = tmp_path / "three_trees.mcap"
    args = ["run", str(MISSIONS / "three_trees.yaml"), "--log", str(log), "--quiet"]
    assert main([*args, "--reality", "ideal"]) == 0
    reader = LogReader(log)
    steps = {m["name"]: m["status"] for _, m in reader.read_topic("/mission/step")}
    assert set(steps.values()) == {"succeeded"}
    t, last = reader.read_topic("/sim/truth")[-1]
    np.testing.assert_allclose(last["position"], [0.0, 0.0, 0.6], atol=0.01)
