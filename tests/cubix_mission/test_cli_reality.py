"""``run``'s plant (issue 16): ``--reality``, else the mission's ``reality:``, else
``nominal`` on the simulator; another backend is its own plant and gets no default."""

from __future__ import annotations

from types import SimpleNamespace

from cubix_mission import cli
from cubix_mission.mission.reality_schema import RealitySpec


def _args(*extra):
    return cli.build_parser().parse_args(["run", "m.yaml", *extra])


def test_run_simulates_the_nominal_plant_unless_told_otherwise():
    bare = SimpleNamespace(reality=None)
    assert cli._reality(_args(), bare, "sim").preset == "nominal"
    assert cli._reality(_args(), bare, "hardware") is None
    harsh = RealitySpec("harsh")
    assert cli._reality(_args(), SimpleNamespace(reality=harsh), "sim") is harsh
    assert cli._reality(_args("--reality", "ideal"), SimpleNamespace(reality=harsh)).preset == (
        "ideal"
    )


def test_run_help_names_the_default_plant():
    run = cli.build_parser()._subparsers._group_actions[0].choices["run"]
    (action,) = [a for a in run._actions if "--reality" in a.option_strings]
    assert "else nominal" in action.help
