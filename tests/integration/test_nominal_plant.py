"""Shipped missions on the ``nominal`` plant (issue 16), ``run``'s default plant.

What runs, to stay inside the suite's CPU budget (14.7 CPU-s in all, measured with
``time python -m pytest -n 0 -q`` on this file; the xfail version ran 6 excerpts, ~12):

- ``outdoor_trees`` whole, seeds 0, 1, 2 (~3 CPU-s a seed): the direct-tension
  mission, the most sensitive to a plant the controller does not know (open-loop
  tensions hang the body decimetres lower where the wires are shallow);
- ``frame_8wire`` up to and over the box, seeds 0, 1, 2 (tie, tension-up, lift-off,
  a traverse; ~1.5 CPU-s a seed): pose control with the controller's winch model;
- ``gantry_2m`` seed 1 and ``three_trees`` seed 2, whole (~2 CPU-s each): the other
  two short pose-control missions, one seed each, so every cheap shipped mission
  runs on the default plant;
- ``outdoor_trees`` up to its traverse on the ``ideal`` plant with a body 5 % heavier
  than described: the lift-off weighs it and the traverse reaches its target.

They guard the controller's model of the plant: without the description's drum law
eq. 3 pulls up to 1.32x too little and the encoders read up to 14 % short
(``frame_8wire``'s ``lift_off`` fails on the wire-length monitor); without its
back-drive model the wires ``outdoor_trees`` lets out for the traverse hold twice
their targets and the body rises instead of crossing; without the weighing the
traverse of the heavier body ends 154 mm from its target (tolerance 0.1 m) and on
``nominal`` seed 2 (a body 3.8 % heavier than described) 108 mm. The shipped runs
also check that the log's metadata names the plant (so they fail if ``run``'s
default is not ``nominal``), the heavier body's that ``review`` prints it.
``flying_anchors`` (44-50 CPU-s a run) and ``pillar_hall`` (35) on seeds 0-2, and
the other seeds of ``gantry_2m`` and ``three_trees``, are measured by hand:
docs/simulator.md.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from cubix_mission.cli import main
from cubix_mission.dynamics import GRAVITY
from cubix_mission.log_reader import LogReader
from cubix_mission.robot import load_robot

ROOT = Path(__file__).resolve().parents[2]

#: mission -> (where its excerpt ends, the last step it keeps); None: the whole mission
EXCERPTS = {
    "frame_8wire": ("  - move:\n      name: down_to_hook", "over_the_box"),
    "outdoor_trees": None,
    "gantry_2m": None,
    "three_trees": None,
}
#: three seeds where the plant matters most, one each (spread) for the other two
SEEDS = {"frame_8wire": (0, 1, 2), "outdoor_trees": (0, 1, 2), "gantry_2m": (1,)}
SEEDS["three_trees"] = (2,)
CASES = [(name, seed) for name in EXCERPTS for seed in SEEDS[name]]


def _run(tmp_path, text, *args):
    mission = tmp_path / "mission.yaml"
    mission.write_text(text)
    log = tmp_path / "run.mcap"
    code = main(["run", str(mission), "--log", str(log), "--quiet", *args])
    return code, {m["name"]: m for _, m in LogReader(log).read_topic("/mission/step")}


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_shipped_mission_succeeds_on_the_nominal_plant(tmp_path, name, seed):
    text = (ROOT / "missions" / f"{name}.yaml").read_text()
    assert "reality:" not in text  # so the run takes run's default plant
    if EXCERPTS[name] is not None:
        cut, last = EXCERPTS[name]
        assert cut in text
        text = text.split(cut)[0]
    code, ends = _run(tmp_path, text, "--seed", str(seed))  # the default: nominal
    assert code == 0, [m["message"] for m in ends.values() if m["status"] == "failed"]
    assert {m["status"] for m in ends.values()} == {"succeeded"}
    reality = LogReader(tmp_path / "run.mcap").metadata()["reality"]  # the log says so
    assert reality == {"preset": "nominal", "source": "preset", "seed": None, "overrides": {}}


def test_a_heavier_body_is_weighed_at_lift_off_and_traverses_to_its_target(tmp_path, capsys):
    """The ideal plant but a body 5 % heavier than described: ``lift_off`` (every target
    rising) weighs it to within 1.5 % and ``traverse_to_right_tree``'s ``to:`` targets
    hold the weighed body, so it ends within its 0.1 m (measured 50 mm; 154 mm with the
    described mass)."""
    text = (ROOT / "missions" / "outdoor_trees.yaml").read_text()
    text = text.split("  - tension:\n      name: set_down")[0]
    text = text.replace("seed: 0\n", "seed: 0\nreality: {preset: ideal, mass_scale: 1.05}\n")
    code, ends = _run(tmp_path, text)
    weighed = re.search(r"weighed the body hanging: ([0-9.]+) N", ends["lift_off"]["message"])
    assert weighed, ends["lift_off"]["message"]
    true_weight = 1.05 * load_robot("cubix").mass * GRAVITY
    assert float(weighed.group(1)) == pytest.approx(true_weight, rel=0.015)
    assert code == 0, ends["traverse_to_right_tree"]["message"]
    capsys.readouterr()
    assert main(["review", str(tmp_path / "run.mcap")]) == 0  # review names the plant
    assert ", seed 0, plant ideal (+1 field), " in capsys.readouterr().out
