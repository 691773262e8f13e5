"""The ``steps:`` of a mission file: the step list, the fields every step has
(``name``, ``on_failure``, ``retries``, ``timeout``) and one parser per step kind.

A parser takes the step body's :class:`~cubix_mission.yamlio.Reader` and the
context built by :func:`parse_steps` (wire names, environment, tension range,
drones) and returns ``(params or None, default timeout [s], child steps)``;
the drone step kinds come from :mod:`cubix_mission.mission.drone_schema`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cubix_mission.environment import Environment
from cubix_mission.mission.drone_schema import DRONE_PARSERS
from cubix_mission.mission.limits import MAX_DURATION, MAX_STEP_NAME_LENGTH, WORLD_EXTENT
from cubix_mission.mission.model import STEP_KINDS, ControlSpec, OnFailure, PoseSpec, StepSpec
from cubix_mission.yamlio import Reader, format_path

__all__ = ["parse_steps", "STEP_PARSERS"]

_COMMON = ("name", "timeout", "on_failure", "retries")


def parse_steps(
    r: Reader, wire_names, env: Environment, robot, control: ControlSpec, wires=(), drones=()
) -> tuple:
    f_min = control.f_min if control.f_min is not None else (robot.f_min if robot else 5.0)
    f_max = control.f_max if control.f_max is not None else (robot.f_max if robot else 180.0)
    ctx = {
        "wires": wire_names,
        "env": env,
        "f_min": f_min,
        "f_max": f_max,
        "drones": [d.name for d in drones],
        "wire_pillars": {w.name: w.pillar for w in wires if w.pillar is not None},
        "carriers": {d.carries: d.name for d in drones if d.carries is not None},
    }
    return tuple(_step_list(r, "steps", ctx, required=True))


def _step_list(r: Reader, key: str, ctx: dict, required: bool) -> list[StepSpec]:
    out = []
    items = r.items(key, required=required)
    if required and not items and r.has(key):
        r.error("a mission needs at least one step", key)
    for i, (path, data) in enumerate(items):
        step = _step(r, path, data, i, ctx)
        if step is not None:
            out.append(step)
    return out


def _step(r: Reader, path: tuple, data: Any, index: int, ctx: dict) -> StepSpec | None:
    holder = r.sub(path, data)
    if not isinstance(data, dict):
        return None
    kinds = [k for k in data if k in STEP_KINDS]
    others = [k for k in data if k not in STEP_KINDS]
    if len(kinds) != 1 or others:
        if others:
            holder.error(
                f"unknown step kind {others[0]!r}; a step is one of: {', '.join(STEP_KINDS)}",
                others[0],
            )
        elif not kinds:
            holder.error(f"empty step; a step is one of: {', '.join(STEP_KINDS)}")
        else:
            holder.error(f"a step has exactly one kind, got {', '.join(kinds)}")
        return None
    kind = kinds[0]
    body = data[kind] if data[kind] is not None else {}
    p = r.sub((*path, kind), body)
    name = p.string("name", f"{kind}_{index}")
    if name is not None and not 0 < len(name) <= MAX_STEP_NAME_LENGTH:
        p.error(
            f"step name must be 1 to {MAX_STEP_NAME_LENGTH} characters, got {len(name)}", "name"
        )
        name = None
    on_failure = p.string("on_failure", "abort", choices=[o.value for o in OnFailure])
    retries = p.number("retries", 1 if on_failure == "retry" else 0, lo=0, hi=20, integer=True)
    params, default_timeout, children = STEP_PARSERS[kind](p, ctx)
    timeout = p.number("timeout", default_timeout, lo=0.0, lo_open=True, hi=MAX_DURATION, unit="s")
    p.finish()
    if params is None or None in (name, on_failure, retries, timeout):
        return None
    return StepSpec(
        index=index,
        kind=kind,
        name=name,
        params=params,
        timeout=timeout,
        on_failure=OnFailure(on_failure),
        retries=retries,
        path=format_path(path),
        line=r.doc.line_of(path),
        children=tuple(children),
    )


def _wire_list(p: Reader, ctx: dict, key: str = "wires") -> list[str] | None:
    value = p.raw(key, "all")
    if value == "all":
        return list(ctx["wires"])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or not value:
        p.error(f"expected 'all' or a non-empty list of wire names, got {value!r}", key)
        return None
    for v in value:
        if v not in ctx["wires"]:
            p.error(f"unknown wire {v!r}; wires: {', '.join(ctx['wires'])}", key)
            return None
    return list(value)


def _pose(p: Reader, key: str, required: bool = True) -> PoseSpec | None:
    s = p.section(key, required=required)
    if s is None:
        return None
    pos = s.vector("position", 3, unit="m", limit=WORLD_EXTENT)
    rpy = s.vector("rpy_deg", 3, [0.0, 0.0, 0.0], unit="deg", limit=180.0)
    s.finish()
    if pos is None or rpy is None:
        return None
    return PoseSpec(np.array(pos), np.radians(rpy))


def _p_attach_anchor(p: Reader, ctx):
    deployed = ctx.get("wire_pillars", {})
    if p.raw("wires", "all") == "all":
        wires = [w for w in ctx["wires"] if w not in deployed]
    else:
        wires = _wire_list(p, ctx)
        for w in wires or []:
            if w in deployed:
                p.error(
                    f"wire {w} is deployed round pillar {deployed[w]} by a drone: use "
                    f"deploy_anchor, not attach_anchor",
                    "wires",
                )
                wires = None
                break
    slack = p.number("slack", 0.02, lo=0.0, hi=1.0, unit="m")
    return (None if None in (wires, slack) else {"wires": wires, "slack": slack}), 10.0, []


def _p_tension_up(p: Reader, ctx):
    wires = _wire_list(p, ctx)
    tension = p.number("tension", 10.0, lo=ctx["f_min"], hi=ctx["f_max"], unit="N")
    settle_speed = p.number("settle_speed", 0.003, lo=0.0, lo_open=True, hi=1.0, unit="m/s")
    settle_time = p.number("settle_time", 0.5, lo=0.0, lo_open=True, hi=600.0, unit="s")
    max_reel_in = p.number("max_reel_in", 1.0, lo=0.0, lo_open=True, hi=10.0, unit="m")
    damping = p.number("damping", 100.0, lo=0.0, hi=1000.0, unit="N s/m")
    params = {
        "wires": wires,
        "tension": tension,
        "settle_speed": settle_speed,
        "settle_time": settle_time,
        "max_reel_in": max_reel_in,
        "damping": damping,
    }
    return (None if None in params.values() else params), 30.0, []


def _p_move(p: Reader, ctx):
    to = _pose(p, "to")
    duration = p.number("duration", lo=0.0, lo_open=True, hi=3600.0, unit="s")
    vias = []
    for vpath, vdata in p.items("via", required=False):
        v = p.sub(vpath, vdata)
        pos = v.vector("position", 3, unit="m", limit=WORLD_EXTENT)
        rpy = v.vector("rpy_deg", 3, [0.0, 0.0, 0.0], unit="deg", limit=180.0)
        v.finish()
        if pos is None or rpy is None:
            return None, 1.0, []
        vias.append(PoseSpec(np.array(pos), np.radians(rpy)))
    settle = p.number("settle", 0.5, lo=0.0, hi=600.0, unit="s")
    tol = p.number("tolerance", 0.02, lo=0.0, lo_open=True, hi=10.0, unit="m")
    tol_deg = p.number("tolerance_deg", 3.0, lo=0.0, lo_open=True, hi=180.0, unit="deg")
    params = {
        "to": to,
        "duration": duration,
        "via": vias,
        "settle": settle,
        "tolerance": tol,
        "tolerance_angle": None if tol_deg is None else np.radians(tol_deg),
    }
    if None in (to, duration, settle, tol, tol_deg):
        return None, 1.0, []
    return params, duration + settle + 10.0, []


def _p_tension(p: Reader, ctx):
    targets = p.raw("targets")
    out = {}
    if targets is not None:
        if not isinstance(targets, dict) or not targets:
            p.error(f"expected a mapping of wire name -> tension [N], got {targets!r}", "targets")
            targets = None
        else:
            t = p.sub((*p.path, "targets"), targets)
            for wname in targets:
                if wname not in ctx["wires"]:
                    t.error(f"unknown wire {wname!r}; wires: {', '.join(ctx['wires'])}", wname)
                    continue
                v = t.number(wname, lo=ctx["f_min"], hi=ctx["f_max"], unit="N")
                if v is None:
                    continue
                out[wname] = v
    ramp = p.number("ramp", 2.0, lo=0.0, hi=3600.0, unit="s")
    hold = p.number("hold", 0.0, lo=0.0, hi=3600.0, unit="s")
    expect = _expect(p)
    if targets is None or len(out) != len(targets) or None in (ramp, hold, expect):
        return None, 1.0, []
    params = {"targets": out, "ramp": ramp, "hold": hold, "expect": expect}
    return params, ramp + hold + 10.0, []


def _expect(p: Reader) -> dict | None:
    """``expect: {lift_off: bool, position: [x, y, z] m, tolerance: m}`` of a
    ``tension`` step: what the body must have done by the end of ramp + hold."""
    e = p.section("expect", required=False)
    if e is None:
        return {}
    lift_off = e.boolean("lift_off", None)
    position = e.vector("position", 3, None, unit="m", limit=WORLD_EXTENT)
    tolerance = e.number("tolerance", 0.05, lo=0.0, lo_open=True, hi=10.0, unit="m")
    e.finish()
    if e.has("tolerance") and position is None and e.data.get("position") is None:
        e.error("tolerance [m] needs a position [m] to compare with", "tolerance")
        return None
    if not e.data:
        e.error("expected lift_off and/or position (with tolerance)")
        return None
    if tolerance is None or (e.has("position") and position is None):
        return None
    out: dict = {}
    if lift_off is not None:
        out["lift_off"] = lift_off
    if position is not None:
        out["position"] = np.array(position)
        out["tolerance"] = tolerance
    return out


def _p_hold(p: Reader, ctx):
    duration = p.number("duration", lo=0.0, hi=3600.0, unit="s")
    return (None if duration is None else {"duration": duration}), (duration or 0) + 10.0, []


def _p_attach_payload(p: Reader, ctx):
    name = p.string("payload")
    names = [x.name for x in ctx["env"].payloads]
    if name is not None and name not in names:
        p.error(f"unknown payload {name!r}; payloads: {', '.join(names) or 'none'}", "payload")
        name = None
    max_distance = p.number("max_distance", 0.03, lo=0.0, lo_open=True, hi=1.0, unit="m")
    return (
        (None if None in (name, max_distance) else {"payload": name, "max_distance": max_distance}),
        10.0,
        [],
    )


def _p_release_payload(p: Reader, ctx):
    return {}, 10.0, []


def _p_parallel(p: Reader, ctx):
    children = _step_list(p, "steps", ctx, required=True)
    if not children:
        return None, 1.0, []
    return {}, max(c.timeout for c in children) + 1.0, children


STEP_PARSERS = {
    "attach_anchor": _p_attach_anchor,
    "tension_up": _p_tension_up,
    "move": _p_move,
    "tension": _p_tension,
    "hold": _p_hold,
    "attach_payload": _p_attach_payload,
    "release_payload": _p_release_payload,
    "parallel": _p_parallel,
    **DRONE_PARSERS,
}
