"""Shipped missions on the ``nominal`` plant (issue 16), three seeds each.

An excerpt, to stay inside the suite's CPU budget: ``frame_8wire`` up to and over
the box (tie, tension-up, lift-off, a traverse; about 7 s simulated, ~1.5 CPU-s a
seed). What it guards is the controller's model of the layered drum: on the
nominal plant without the description's drum law, eq. 3 pulls up to 1.32x too
little, the encoders read up to 14 % short and ``lift_off`` fails (the wire-length
monitor sees a wire reeled in further than its anchor is away). Full runs, seed 0,
measured by hand (docs/simulator.md): ``frame_8wire`` and ``flying_anchors``
succeed on the nominal plant, ``outdoor_trees`` does not (the back-driven gear's
hysteresis), so ``run`` keeps ``ideal`` as its default.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from cubix_mission.cli import main
from cubix_mission.log_reader import LogReader

ROOT = Path(__file__).resolve().parents[2]


def excerpt(tmp_path: Path) -> Path:
    text = (ROOT / "missions" / "frame_8wire.yaml").read_text()
    mission = tmp_path / "frame_excerpt.yaml"
    mission.write_text(text.split("  - move:\n      name: down_to_hook")[0])
    return mission


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_frame_8wire_lifts_and_moves_on_the_nominal_plant(tmp_path, seed):
    log = tmp_path / "run.mcap"
    args = ["run", str(excerpt(tmp_path)), "--reality", "nominal", "--seed", str(seed)]
    assert main([*args, "--log", str(log), "--quiet"]) == 0
    ends = {m["name"]: m for _, m in LogReader(log).read_topic("/mission/step")}
    assert ends["over_the_box"]["status"] == "succeeded", ends["over_the_box"]
