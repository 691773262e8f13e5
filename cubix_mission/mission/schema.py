"""Mission files: YAML -> :class:`~cubix_mission.mission.model.Mission`.

Every problem (YAML syntax, unknown key, wrong type, out-of-range value,
reference to an undefined wire, anchor or payload, inconsistent geometry) is
collected and reported at once, each as ``file:line: field.path: message``.
The format is documented field by field in ``docs/missions.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cubix_mission.control import PidGains
from cubix_mission.environment import (
    AnchorPoint,
    AprilTagPlacement,
    Environment,
    Frame,
    Ground,
    Payload,
    Pillar,
    Platform,
    Tree,
)
from cubix_mission.errors import ConfigError, MissionError
from cubix_mission.layouts import corner_name
from cubix_mission.mission.drone_schema import (
    DRONE_PARSERS,
    parse_drones,
    resolve_deployed_anchors,
)
from cubix_mission.mission.model import (
    STEP_KINDS,
    ControlSpec,
    LogSpec,
    Mission,
    OnFailure,
    PoseSpec,
    StepSpec,
    WireSpec,
)
from cubix_mission.robot import Robot, load_robot
from cubix_mission.yamlio import ProblemList, Reader, format_path, load_yaml

__all__ = ["load_mission", "parse_mission"]

NAME_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission file.

    Raises:
        MissionError: with every problem found, each naming file, line and field.
    """
    doc = load_yaml(path, exc_type=MissionError)
    text = Path(path).read_text(encoding="utf-8")
    return parse_mission(doc, text, base_dir=Path(path).parent)


def parse_mission(doc, text: str, base_dir: Path = Path(".")) -> Mission:
    problems = ProblemList()
    r = Reader(doc, problems)
    name = r.string("name")
    if name is not None and (not name or not set(name) <= NAME_OK):
        r.error(f"mission name must be letters, digits, '_' or '-', got {name!r}", "name")
    description = r.string("description", "")
    backend = r.string("backend", "sim")
    seed = r.number("seed", 0, lo=0, hi=2**63 - 1, integer=True)
    max_duration = r.number("max_duration", 600.0, lo=0.0, lo_open=True, hi=86400.0, unit="s")

    robot = _robot(r, base_dir)
    control = _control(r)
    log = _log(r)
    size = robot.size if robot is not None else 0.26
    start = _start(r, size)
    environment = _environment(r, robot, start)
    wires, declared = _wires(r, robot, environment)
    drones = parse_drones(r, wires, environment)
    steps = _steps(r, declared, environment, robot, control, wires, drones)
    wires = resolve_deployed_anchors(r, wires, steps, robot, start, environment)
    faults = _faults(r, declared)
    r.finish()
    problems.raise_if_any(MissionError)
    return Mission(
        name=name,
        description=description,
        source=doc.file,
        text=text,
        robot=robot,
        environment=environment,
        wires=wires,
        start=start,
        steps=steps,
        backend=backend,
        seed=seed,
        control=control,
        log=log,
        max_duration=max_duration,
        faults=faults,
        drones=drones,
    )


# -- sections ------------------------------------------------------------------


def _robot(r: Reader, base_dir: Path) -> Robot | None:
    value = r.string("robot", "cubix")
    if value is None:
        return None
    target: str | Path = value
    if value.endswith((".yaml", ".yml")):
        target = base_dir / value
    try:
        return load_robot(target)
    except ConfigError as e:
        r.error(f"robot description {value!r} is invalid: {e}", "robot")
        return None


def _control(r: Reader) -> ControlSpec:
    c = r.section("control", required=False)
    if c is None:
        return ControlSpec()
    rate = c.number("rate_hz", 1000.0, lo=10.0, hi=10000.0, unit="Hz")
    f_min = c.number("f_min", None, lo=0.0, unit="N")
    f_max = c.number("f_max", None, lo=0.0, lo_open=True, unit="N")
    if f_min is not None and f_max is not None and f_min >= f_max:
        c.error(f"f_min ({f_min} N) must be below f_max ({f_max} N)", "f_min")
    feedforward = c.boolean("feedforward", True)
    solver = c.string("tension_solver", "active_set", choices=["active_set", "osqp", "quadprog"])
    damping = c.number("tension_damping", 0.0, lo=0.0, hi=1000.0, unit="N s/m")
    payout = c.number("payout_tension", 0.15, lo=0.0, hi=5.0, unit="N")
    gains = PidGains()
    g = c.section("gains", required=False)
    if g is not None:
        values = {k: g.number(k, getattr(gains, k), lo=0.0) for k in PidGains.__dataclass_fields__}
        g.finish()
        if all(v is not None for v in values.values()):
            gains = PidGains(**values)
    c.finish()
    return ControlSpec(
        rate or 1000.0,
        gains,
        f_min,
        f_max,
        bool(feedforward),
        solver or "osqp",
        damping or 0.0,
        0.15 if payout is None else payout,
    )


def _log(r: Reader) -> LogSpec:
    s = r.section("log", required=False)
    if s is None:
        return LogSpec()
    state = s.number("state_rate_hz", 100.0, lo=1.0, hi=10000.0, unit="Hz")
    scene = s.number("scene_rate_hz", 10.0, lo=0.1, hi=100.0, unit="Hz")
    s.finish()
    return LogSpec(state or 100.0, scene or 10.0)


def _start(r: Reader, size: float) -> PoseSpec:
    s = r.section("start", required=False)
    default_pos = [0.0, 0.0, size / 2]
    if s is None:
        return PoseSpec(np.array(default_pos), np.zeros(3))
    pos = s.vector("position", 3, default_pos, unit="m")
    rpy = s.vector("rpy_deg", 3, [0.0, 0.0, 0.0], unit="deg")
    s.finish()
    return PoseSpec(np.array(pos or default_pos), np.radians(rpy or [0.0, 0.0, 0.0]))


def _named_items(r: Reader, key: str, seen: set[str]):
    for path, data in r.items(key, required=False):
        item = r.sub(path, data)
        name = item.string("name")
        if name is not None:
            if not name or not set(name) <= NAME_OK:
                item.error(f"name must be letters, digits, '_' or '-', got {name!r}", "name")
            elif name in seen:
                item.error(f"name {name!r} is used twice in the environment", "name")
            seen.add(name)
        yield item, name


def _environment(r: Reader, robot: Robot | None, start: PoseSpec) -> Environment:
    e = r.section("environment", required=False)
    if e is None:
        return Environment()
    g = e.section("ground", required=False)
    ground = Ground()
    if g is not None:
        ground = Ground(
            height=g.number("height", 0.0, unit="m") or 0.0,
            friction=g.number("friction", 0.6, lo=0.0, hi=5.0) or 0.6,
        )
        g.finish()
    seen: set[str] = set()
    frames, trees, pillars, platforms, payloads = [], [], [], [], []
    for f, name in _named_items(e, "frames", seen):
        origin = f.vector("origin", 3, [0.0, 0.0, 0.0], unit="m")
        size = f.vector("size", 3, unit="m")
        f.finish()
        if size is not None and min(size) <= 0:
            f.error(f"frame size must be positive, got {size}", "size")
            size = None
        if name and origin is not None and size is not None:
            hx, hy, hz = 0.5 * size[0], 0.5 * size[1], size[2]
            anchors = []
            for k in range(8):
                ix, iy, iz = k & 1, (k >> 1) & 1, (k >> 2) & 1
                p = np.array(origin) + [hx if ix else -hx, hy if iy else -hy, hz if iz else 0.0]
                anchors.append(AnchorPoint(corner_name(k), p))
            frames.append(Frame(name, np.array(origin), np.array(size), tuple(anchors)))
    for t, name in _named_items(e, "trees", seen):
        pos = t.vector("position", 2, unit="m")
        radius = t.number("radius", 0.15, lo=0.01, hi=3.0, unit="m")
        height = t.number("height", 5.0, lo=0.1, unit="m")
        anchors = []
        for apath, adata in t.items("anchors"):
            a = t.sub(apath, adata)
            aname = a.string("name")
            aheight = a.number("height", lo=0.0, unit="m")
            toward = a.vector("toward", 2, list(start.position[:2]), unit="m")
            a.finish()
            if None in (aname, aheight, pos, radius, toward, height):
                continue
            if aheight > height:
                a.error(
                    f"anchor height {aheight} m is above the tree's height {height} m", "height"
                )
                continue
            d = np.array(toward) - np.array(pos)
            n = np.linalg.norm(d)
            d = d / n if n > 1e-9 else np.array([1.0, 0.0])
            p = np.array([pos[0] + radius * d[0], pos[1] + radius * d[1], aheight])
            anchors.append(AnchorPoint(aname, p))
        t.finish()
        if name and pos is not None and radius is not None and height is not None:
            trees.append(Tree(name, np.array(pos), radius, height, tuple(anchors)))
    for p, name in _named_items(e, "platforms", seen):
        center = p.vector("center", 3, unit="m")
        size = p.vector("size", 2, unit="m")
        p.finish()
        if name and center is not None and size is not None:
            platforms.append(Platform(name, np.array(center), np.array(size)))
    for p, name in _named_items(e, "payloads", seen):
        pos = p.vector("position", 3, unit="m")
        size = p.vector("size", 3, [0.15, 0.15, 0.15], unit="m")
        mass = p.number("mass", lo=0.0, lo_open=True, hi=50.0, unit="kg")
        default_hook = [
            0.0,
            0.0,
            -((robot.size if robot else 0.26) / 2 + (size[2] if size else 0.15) / 2 + 0.025),
        ]
        hook = p.vector("hook_offset_in_body", 3, default_hook, unit="m")
        p.finish()
        if name and None not in (pos, size, mass, hook):
            payloads.append(Payload(name, np.array(pos), np.array(size), mass, np.array(hook)))
    for p, name in _named_items(e, "pillars", seen):
        pos = p.vector("position", 2, unit="m")
        size = p.vector("size", 2, [0.35, 0.70], unit="m")
        z_bottom = p.number("z_bottom", 0.0, unit="m")
        z_top = p.number("z_top", unit="m")
        tags = []
        for tpath, tdata in p.items("tags", required=False):
            tr = p.sub(tpath, tdata)
            tag_id = tr.number("id", lo=0, hi=586, integer=True)
            face = tr.string("face", choices=["+x", "-x", "+y", "-y"])
            tsize = tr.number("size", 0.16, lo=0.01, hi=2.0, unit="m")
            theight = tr.number("height", unit="m")
            offset = tr.number("offset", 0.0, unit="m")
            tr.finish()
            if None not in (tag_id, face, tsize, theight, offset):
                tags.append(AprilTagPlacement(tag_id, face, tsize, theight, offset))
        p.finish()
        if z_bottom is not None and z_top is not None and z_top <= z_bottom:
            p.error(f"z_top ({z_top} m) must be above z_bottom ({z_bottom} m)", "z_top")
        elif name and None not in (pos, size, z_bottom, z_top):
            pillars.append(
                Pillar(name, np.array(pos), np.array(size), z_bottom, z_top, tuple(tags))
            )
    ceiling = e.number("ceiling", None, unit="m")
    e.finish()
    return Environment(
        ground,
        tuple(frames),
        tuple(trees),
        tuple(pillars),
        tuple(platforms),
        tuple(payloads),
        ceiling,
    )


def _wires(r: Reader, robot: Robot | None, env: Environment):
    """The wire layout, and every declared wire name (also of wires with errors, so
    steps naming them are not reported a second time)."""
    anchors = env.anchor_points()
    out: list[WireSpec] = []
    names: set[str] = set()
    winches: set[int] = set()
    n_winch = robot.num_winches if robot is not None else 8
    for path, data in r.items("wires"):
        w = r.sub(path, data)
        winch = w.number("winch", lo=0, hi=n_winch - 1, integer=True)
        name = w.string("name", f"w{winch}" if winch is not None else "w?")
        anchor = w.string("anchor", None)
        position = w.vector("anchor_position", 3, None, unit="m")
        w.finish()
        if isinstance(w.data.get("name"), str):
            names.add(w.data["name"])
        if winch is None or name is None:
            continue
        if winch in winches:
            w.error(f"winch {winch} is used by two wires", "winch")
        if name in [x.name for x in out]:
            w.error(f"wire name {name!r} is used twice", "name")
        winches.add(winch)
        names.add(name)
        if (anchor is None) == (position is None):
            w.error("give exactly one of 'anchor' (a named point) or 'anchor_position' [m]")
            continue
        pillars = {p.name for p in env.pillars}
        if anchor is not None and anchor in pillars and anchor not in anchors:
            # deployed round this pillar by a drone; the anchor point comes from the plan
            out.append(WireSpec(name, winch, anchor, np.full(3, np.nan), pillar=anchor))
            continue
        if anchor is not None:
            if anchor not in anchors:
                choices = ", ".join(sorted(anchors)) or "none defined"
                w.error(
                    f"unknown anchor {anchor!r}; defined anchors: {choices}"
                    + (
                        f"; pillars (deployed by a drone): {', '.join(sorted(pillars))}"
                        if pillars
                        else ""
                    ),
                    "anchor",
                )
                continue
            position = anchors[anchor]
        out.append(WireSpec(name, winch, anchor, np.asarray(position, dtype=float)))
    return tuple(out), sorted(names, key=lambda n: n)


def _faults(r: Reader, wire_names) -> tuple:
    from cubix_mission.faults import FaultSpec, check_fault

    drones = r.data.get("drones")
    drone_names = (
        [d.get("name") for d in drones if isinstance(d, dict)] if isinstance(drones, list) else []
    )
    out = []
    for path, data in r.items("faults", required=False):
        f = r.sub(path, data)
        if not isinstance(data, dict):
            continue
        kind = f.string("kind")
        time = f.number("time", lo=0.0, unit="s")
        params = {k: f.raw(k) for k in data if k not in ("kind", "time")}
        if kind is None or time is None:
            continue
        try:
            out.append(
                FaultSpec(
                    kind, time, check_fault(kind, time, params, list(wire_names), drone_names)
                )
            )
        except ValueError as e:
            f.error(str(e))
    return tuple(out)


_COMMON = ("name", "timeout", "on_failure", "retries")


def _steps(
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
    on_failure = p.string("on_failure", "abort", choices=[o.value for o in OnFailure])
    retries = p.number("retries", 1 if on_failure == "retry" else 0, lo=0, hi=20, integer=True)
    params, default_timeout, children = _PARSERS[kind](p, ctx)
    timeout = p.number("timeout", default_timeout, lo=0.0, lo_open=True, hi=86400.0, unit="s")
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
    pos = s.vector("position", 3, unit="m")
    rpy = s.vector("rpy_deg", 3, [0.0, 0.0, 0.0], unit="deg")
    s.finish()
    if pos is None or rpy is None:
        return None
    if any(abs(a) > 180 for a in rpy):
        s.error(f"rpy_deg angles must be within [-180, 180], got {rpy}", "rpy_deg")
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
    settle_speed = p.number("settle_speed", 0.003, lo=0.0, lo_open=True, unit="m/s")
    settle_time = p.number("settle_time", 0.5, lo=0.0, lo_open=True, unit="s")
    max_reel_in = p.number("max_reel_in", 1.0, lo=0.0, lo_open=True, unit="m")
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
        pos = v.vector("position", 3, unit="m")
        rpy = v.vector("rpy_deg", 3, [0.0, 0.0, 0.0], unit="deg")
        v.finish()
        if pos is None or rpy is None:
            return None, 1.0, []
        vias.append(PoseSpec(np.array(pos), np.radians(rpy)))
    settle = p.number("settle", 0.5, lo=0.0, unit="s")
    tol = p.number("tolerance", 0.02, lo=0.0, lo_open=True, unit="m")
    tol_deg = p.number("tolerance_deg", 3.0, lo=0.0, lo_open=True, unit="deg")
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
    if targets is None or len(out) != len(targets) or ramp is None or hold is None:
        return None, 1.0, []
    return {"targets": out, "ramp": ramp, "hold": hold}, ramp + hold + 10.0, []


def _p_hold(p: Reader, ctx):
    duration = p.number("duration", lo=0.0, hi=3600.0, unit="s")
    return (None if duration is None else {"duration": duration}), (duration or 0) + 10.0, []


def _p_attach_payload(p: Reader, ctx):
    name = p.string("payload")
    names = [x.name for x in ctx["env"].payloads]
    if name is not None and name not in names:
        p.error(f"unknown payload {name!r}; payloads: {', '.join(names) or 'none'}", "payload")
        name = None
    max_distance = p.number("max_distance", 0.03, lo=0.0, lo_open=True, unit="m")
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


_PARSERS = {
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
