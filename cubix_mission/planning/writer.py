"""Write a planned mission: the user's file with the chosen wires.

The mission's data (its YAML as plain data, without the planner-only ``task:``
section) is copied; ``wires`` is replaced by the chosen layout (``w<winch>`` to
the candidate's anchor name); a height chosen on a tree's range becomes a fixed
anchor of that tree (``<range>_w<winch>`` at the height, facing the same side),
the range itself stays for a later re-plan; a wire keeps the name the input
gave that winch (else ``w<winch>``); if no step ties the wires, an
``attach_anchor`` and a ``tension_up`` step are put first. A wire on a pillar's
edge (a drone wraps it) is written as ``anchor: <pillar>`` with a simulated drone
that carries it, starting on the ground half a metre from the robot toward the
pillar, and a ``deploy_anchor`` step (the candidate's height, the wrap direction
that holds the wire at that edge) before the ``tension_up``; the deploys run in
one ``parallel`` group when they wrap distinct pillars far enough apart
(:func:`_apart`), else one after the other. The result is a complete mission
``check`` and ``run`` accept.
"""

from __future__ import annotations

import copy

import numpy as np
import yaml

from cubix_mission.planning.candidates import (
    WRAP_CLEARANCE,
    WRAP_CROSSING_DEG,
    WRAP_TURNS,
    deploy_direction,
)
from cubix_mission.spatial import matrix_from_rpy

__all__ = ["write_mission", "dump_yaml", "ties_wires", "TENSION_UP"]

#: how far from the robot's start a written drone starts [m]
DRONE_START_DISTANCE = 0.5
#: least distance between two written drones' starts [m]
DRONE_SPACING = 0.35
#: room beyond the deploy step's own rule before two wraps are flown at once [m]
PARALLEL_MARGIN = 0.1

#: a mission's ``max_duration`` when it gives none [s] (mission schema)
DEFAULT_MAX_DURATION = 600.0

#: the tension a written ``tension_up`` takes up the slack to [N]
TENSION_UP = 10.0


class _NoAliases(yaml.SafeDumper):
    """Mission files refuse YAML aliases: write shared values out each time."""

    def ignore_aliases(self, data) -> bool:
        return True


def dump_yaml(data) -> str:
    """``data`` as block YAML with short lists inline, keys in order, no aliases."""
    return yaml.dump(data, Dumper=_NoAliases, sort_keys=False, default_flow_style=None, width=96)


def ties_wires(steps) -> bool:
    """Does any of ``steps`` (plain data) tie wires (attach or deploy)?"""
    return _ties_wires(steps)


def _ties_wires(steps) -> bool:
    for step in steps or ():
        if not isinstance(step, dict):
            continue
        for kind, params in step.items():
            if kind in ("attach_anchor", "deploy_anchor"):
                return True
            if kind == "parallel" and isinstance(params, dict) and _ties_wires(params.get("steps")):
                return True
    return False


def write_mission(mission, data: dict, wires, margin: float) -> str:
    """The planned mission as YAML text (module docstring)."""
    out = copy.deepcopy(data)
    out.pop("task", None)
    trees = {t.get("name"): t for t in out.get("environment", {}).get("trees", []) or []}
    names = {
        w.get("winch"): w["name"]
        for w in out.get("wires") or []
        if isinstance(w, dict) and isinstance(w.get("name"), str)
    }
    entries, deploys = [], []
    for wire in wires:
        c = wire.candidate
        if c.deploy is not None:
            wname = names.get(wire.winch, f"w{wire.winch}")
            entries.append({"name": wname, "winch": wire.winch, "anchor": c.deploy[0]})
            deploys.append((wname, wire.winch, c))
            continue
        name = c.name
        if c.range is not None:
            tree, range_name, _, _, toward = c.range
            name = f"{range_name}_w{wire.winch}"[:64]
            trees[tree].setdefault("anchors", []).append(
                {
                    "name": name,
                    "height": round(float(c.position[2]), 4),
                    "toward": [round(float(x), 4) for x in toward],
                }
            )
            name = f"{tree}.{name}"
        entry = {"name": names[wire.winch]} if wire.winch in names else {}
        entries.append({**entry, "winch": wire.winch, "anchor": name})
    out["wires"] = entries
    if not _ties_wires(out.get("steps")):
        tie = [{"attach_anchor": {"name": "tie_wires", "wires": "all"}}]
        out["steps"] = [
            *(tie if len(deploys) < len(entries) else []),
            *_deploy_steps(mission, out, deploys),
            {"tension_up": {"name": "take_up_slack", "wires": "all", "tension": TENSION_UP}},
            *(out.get("steps") or []),
        ]
    header = (
        f"# Planned by `cubix-mission plan` from {mission.source}: {len(wires)} wires, worst\n"
        f"# capacity margin {margin:.1f} N over the task's poses (docs/planning.md).\n"
    )
    return header + dump_yaml(out)


def _drone_spot(centre, heading: float, taken) -> np.ndarray:
    """Where a drone starts: on a circle of :data:`DRONE_START_DISTANCE` round the
    robot, as near ``heading`` [rad] as keeps :data:`DRONE_SPACING` from ``taken``."""
    for k in range(24):
        turn = np.radians(15.0) * ((k + 1) // 2) * (1 if k % 2 else -1)
        xy = centre + DRONE_START_DISTANCE * np.array([np.cos(heading + turn),
                                                       np.sin(heading + turn)])  # fmt: skip
        if all(np.linalg.norm(xy - t) >= DRONE_SPACING for t in taken):
            return xy
    return centre + (DRONE_START_DISTANCE + DRONE_SPACING * len(taken)) * np.array(
        [np.cos(heading), np.sin(heading)]
    )


def _deploy_steps(mission, out: dict, deploys) -> list[dict]:
    """A drone per deployed wire (added to ``out['drones']``) and its deploy step."""
    pillars = {p.name: p for p in mission.environment.pillars}
    R = matrix_from_rpy(mission.start.rpy)
    start = np.asarray(mission.start.position, float)
    drones, steps = out.setdefault("drones", []), []
    for wire, winch, c in deploys:
        pillar = pillars[c.deploy[0]]
        exit_w = R @ mission.robot.exit_points_in_body[winch] + start
        direction = deploy_direction(pillar, exit_w, c.position)
        toward = np.asarray(pillar.position, float) - start[:2]
        heading = float(np.arctan2(toward[1], toward[0]))
        xy = _drone_spot(start[:2], heading, [np.array(d["start"]["position"][:2]) for d in drones])
        drone = f"d_{wire}"[:64]
        drones.append(
            {
                "name": drone,
                "link": {"type": "sim"},
                "start": {
                    "position": [round(float(xy[0]), 3), round(float(xy[1]), 3), 0.0],
                    "yaw_deg": round(float(np.degrees(heading)), 1),
                },
                "carries": wire,
            }
        )
        steps.append(
            {
                "deploy_anchor": {
                    "name": f"deploy_{wire}"[:64],
                    "drone": drone,
                    "wire": wire,
                    "height": round(float(c.deploy[2]), 3),
                    "turns": WRAP_TURNS,
                    "crossing_deg": WRAP_CROSSING_DEG,
                    "direction": "ccw" if direction == 1 else "cw",
                }
            }
        )
    if not drones:
        out.pop("drones")
    elif "max_duration" not in out:  # each deploy may take up to its 240 s timeout
        out["max_duration"] = max(DEFAULT_MAX_DURATION, 240.0 * len(deploys) + 300.0)
    used = [pillars[c.deploy[0]] for _, _, c in deploys]
    if len(steps) > 1 and _apart(used):
        return [{"parallel": {"name": "deploy_wires", "steps": steps}}]
    return steps


def _apart(pillars) -> bool:
    """Can drones wrap these pillars at once? Distinct pillars, each pair's sections
    farther apart than both flights' clearance, both drones and
    :data:`PARALLEL_MARGIN` (the deploy step refuses closer ones in a group)."""
    from cubix_mission.mission.steps.deploy_anchor import DRONE_RADIUS

    need = 2 * (WRAP_CLEARANCE + DRONE_RADIUS) + PARALLEL_MARGIN
    for k, a in enumerate(pillars):
        for b in pillars[k + 1 :]:
            d = np.abs(np.asarray(a.position, float) - np.asarray(b.position, float))
            gap = d - 0.5 * (np.asarray(a.size, float) + np.asarray(b.size, float))
            if a.name == b.name or float(np.linalg.norm(np.maximum(gap, 0.0))) < need:
                return False
    return True
