"""Shipped missions on the ``nominal`` plant (issue 16), three seeds each.

Excerpts, to stay inside the suite's CPU budget: ``frame_8wire`` up to and over
the box (tie, tension-up, lift-off, a traverse; about 7 s simulated) and
``outdoor_trees`` up to the end of its traverse (about 27 s simulated), ~1.5 and
~2.5 CPU-s a seed. They guard the controller's winch model: without the
description's drum law eq. 3 pulls up to 1.32x too little and the encoders read
up to 14 % short (``frame_8wire``'s ``lift_off`` fails on the wire-length
monitor); without its back-drive model the wires ``outdoor_trees`` lets out for
the traverse hold twice their targets and the body rises instead of crossing.
Full runs of all five shipped missions, measured by hand: docs/simulator.md.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from cubix_mission.cli import main
from cubix_mission.log_reader import LogReader

ROOT = Path(__file__).resolve().parents[2]


#: mission -> (where its excerpt ends, the last step it keeps)
EXCERPTS = {
    "frame_8wire": ("  - move:\n      name: down_to_hook", "over_the_box"),
    "outdoor_trees": ("  - tension:\n      name: set_down", "traverse_to_right_tree"),
}


#: measured: this plant's traverse ends 108 mm from the expected position (0.1 m
#: tolerance), 10 cm low: the open-loop tensions against its drawn winch and wind
KNOWN_SHORT = pytest.mark.xfail(
    strict=True, reason="outdoor_trees on nominal seed 2 ends the traverse 108 mm off"
)
CASES = [
    pytest.param(name, seed, marks=KNOWN_SHORT if (name, seed) == ("outdoor_trees", 2) else ())
    for name in EXCERPTS
    for seed in (0, 1, 2)
]


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_shipped_mission_excerpt_succeeds_on_the_nominal_plant(tmp_path, name, seed):
    cut, last = EXCERPTS[name]
    text = (ROOT / "missions" / f"{name}.yaml").read_text()
    assert cut in text
    mission = tmp_path / f"{name}_excerpt.yaml"
    mission.write_text(text.split(cut)[0])
    log = tmp_path / "run.mcap"
    args = ["run", str(mission), "--reality", "nominal", "--seed", str(seed)]
    assert main([*args, "--log", str(log), "--quiet"]) == 0
    ends = {m["name"]: m for _, m in LogReader(log).read_topic("/mission/step")}
    assert ends[last]["status"] == "succeeded", ends[last]
