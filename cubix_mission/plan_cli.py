"""``cubix-mission plan MISSION [--write OUT.yaml] [--json] [--plots DIR] [--wires N]``.

Chooses which winch goes to which candidate anchor of the mission's environment
(and where on a height range) to maximise the worst capacity margin along the
mission's moves and its optional ``task:`` box (:mod:`cubix_mission.planning`),
prints the layout, the margin, the limiting pose and wires and the search time,
and re-checks the planned mission with the preflight. ``--write`` writes that
mission, ``--plots`` draws capacity-margin maps (PNG and SVG).

The input's own ``wires`` are replaced (their count is the default ``--wires``,
their names are kept per winch, so steps naming them stay valid where the plan
uses the same winches). ``--time-limit`` bounds the search (20 s). Exit codes: 0
a flyable layout was found, 1 none is (the reasons are printed), 2 bad input
(malformed file or options).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cubix_mission.errors import CubixError, MissionError

__all__ = ["add_plan_parser", "run_plan"]


def add_plan_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "plan",
        help="choose the wire layout for a mission's task (exit 0 flyable, 1 none, 2 bad input)",
        description="Plan which winch goes to which candidate anchor (docs/planning.md).",
    )
    p.add_argument("mission", type=Path, help="mission YAML file (its environment and moves)")
    p.add_argument("--write", type=Path, metavar="OUT.yaml", help="write the planned mission")
    p.add_argument("--json", action="store_true", help="the result as one JSON object")
    p.add_argument("--plots", type=Path, metavar="DIR", help="capacity-margin maps (PNG, SVG)")
    p.add_argument("--wires", type=int, metavar="N", help="wires to use (6..winches)")
    p.add_argument("--samples", type=int, default=12, help="poses sampled per move (12)")
    p.add_argument(
        "--max-nodes", type=int, default=0, help="branch-and-bound node budget (0: none)"
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=20.0,
        help="search time budget [s] (20); 0: search exhaustively however long it takes",
    )
    return p


def _load(path: Path):
    """The mission (its wires replaced by none), its data, and the ``task:`` box."""
    from cubix_mission.mission.schema import parse_mission
    from cubix_mission.planning.task import parse_task
    from cubix_mission.yamlio import ProblemList, Reader, load_yaml

    doc = load_yaml(path, exc_type=MissionError)
    if not isinstance(doc.data, dict):
        raise MissionError(f"{path}: a mission file is a mapping of sections")
    problems = ProblemList()
    box = parse_task(Reader(doc, problems))
    problems.raise_if_any(MissionError)
    data = {k: v for k, v in doc.data.items() if k != "task"}
    given = data.get("wires")
    try:  # as written: steps may name its wires
        doc.data = dict(data)
        mission = parse_mission(doc, doc.text, base_dir=path.parent)
    except MissionError:  # wires still to plan (none, or tied to ranges)
        doc.data = {**data, "wires": []}
        mission = parse_mission(doc, doc.text, base_dir=path.parent)
    return mission, data, box, len(given) if isinstance(given, list) and given else None


def run_plan(args) -> int:
    from cubix_mission.planning.planner import plan_mission

    try:
        mission, data, box, given = _load(args.mission)
        n = args.wires if args.wires is not None else given or mission.robot.num_winches
        if not 1 <= n <= mission.robot.num_winches or args.samples < 2:
            raise CubixError(
                f"--wires {n} is outside 1..{mission.robot.num_winches} (the robot's winches)"
                if args.samples >= 2
                else f"--samples {args.samples} must be at least 2"
            )
        result = plan_mission(
            mission, data, n, box, args.samples, args.max_nodes, time_limit=args.time_limit or None
        )
    except MissionError as e:
        return _bad_input(args, f"mission file is invalid\n{e}")
    except CubixError as e:
        return _bad_input(args, str(e))
    if result.text is not None and args.write is not None:
        args.write.write_text(result.text)
    figures = []
    if args.plots is not None and result.wires:
        from cubix_mission.planning.plots import margin_maps

        figures = margin_maps(mission, result, args.plots)
    if args.json:
        print(json.dumps(_json(args, mission, result, figures)))
    else:
        _print(args, mission, result, figures)
    return 0 if result.flyable else 1


def _bad_input(args, message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    if args.json:
        print(json.dumps({"mission_file": str(args.mission), "valid": False, "error": message}))
    return 2


def _json(args, mission, result, figures) -> dict:
    return {
        "mission_file": str(args.mission),
        "valid": True,
        "mission": mission.name,
        "flyable": result.flyable,
        "wires": [
            {
                "winch": w.winch,
                "anchor": w.candidate.name,
                "position": w.candidate.position.tolist(),
                "deployed_round": None if w.candidate.deploy is None else w.candidate.deploy[0],
            }
            for w in result.wires
        ],
        "margin": result.margin if result.wires else None,
        "limiting": result.limiting or None,
        "proven_optimal": result.proven,
        "search_seconds": round(result.seconds, 3),
        "nodes": result.nodes,
        "candidates": result.candidates,
        "problems": result.problems,
        "notes": result.notes,
        "preflight": None if result.report is None else result.report.format(),
        "written": None if args.write is None or result.text is None else str(args.write),
        "figures": [str(f) for f in figures],
    }


def _print(args, mission, result, figures) -> None:
    print(f"plan for {mission.name} ({args.mission}): {result.candidates} candidate anchors")
    for w in result.wires:
        pos = ", ".join(f"{x:.3f}" for x in w.candidate.position)
        how = "" if w.candidate.deploy is None else f", a drone wraps {w.candidate.deploy[0]}"
        print(f"  winch {w.winch} -> {w.candidate.name} ({pos}) m{how}")
    if result.wires:
        how = (
            "exhaustive: the optimum over all assignments"
            if result.proven
            else "heuristic + budgeted branch and bound: not proven optimal"
        )
        print(f"worst capacity margin {result.margin:.1f} N ({how}, {result.nodes} nodes)")
        print(f"limited at {result.limiting}")
    print(f"search time {result.seconds:.2f} s")
    for n in result.notes:
        print(f"note: {n}")
    if result.report is not None:
        print(result.report.format())
    if not result.flyable:
        print("no flyable layout:" if not result.wires else "not flyable:")
        for p in result.problems:
            print(f"  - {p}")
    if args.write is not None and result.text is not None:
        print(f"wrote {args.write}")
    for f in figures:
        print(f"figure {f}")
