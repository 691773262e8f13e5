"""Foxglove messages for the run log: the 3D scene, frame transforms, text logs, images.

Pure functions returning plain dicts that match Foxglove's official JSON
schemas field by field (every field present, primitive lists included even when
empty; timestamps ``{sec, nsec}``; colours ``{r, g, b, a}`` in 0..1; poses
``{position: {x, y, z}, orientation: {x, y, z, w}}``), so Foxglove draws them.
All entities are in frame ``world``; their ids are stable across messages, so a
new ``SceneUpdate`` replaces the previous drawing of the same thing.

The environment hardly changes: :func:`static_scene` draws it once for the
topic ``/scene/static`` and :func:`scene_update` (``include_static=False``)
draws only what moves, for ``/scene`` at 10-20 Hz. Foxglove back-fills the
latest message of each topic when seeking, so the static scene stays visible.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Iterable, Mapping, Sequence
from functools import partial
from typing import NamedTuple

import numpy as np

from cubix_mission.environment import Environment
from cubix_mission.errors import LogError
from cubix_mission.robot import Robot
from cubix_mission.schemas.encoding import (
    Fragment,
    JsonTemplate,
    encode_message,
    encoded_floats,
    log_time_ns,
)
from cubix_mission.spatial import quat_xyzw_from_matrix

__all__ = [
    "WireView",
    "DroneView",
    "timestamp",
    "tension_color",
    "scene_update",
    "static_scene",
    "frame_transforms",
    "log_message",
    "compressed_image",
]

LINE_LIST = 2  # foxglove.LineType
LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
_IDENTITY = (0.0, 0.0, 0.0, 1.0)

_BODY = (0.55, 0.62, 0.72, 1.0)
_SLACK = (0.6, 0.6, 0.6, 0.6)  # a wire that is not attached
_ANCHOR = (0.95, 0.75, 0.1, 1.0)
_TREE = (0.45, 0.3, 0.15, 1.0)
_PILLAR = (0.7, 0.7, 0.68, 1.0)
_FRAME = (0.25, 0.25, 0.28, 1.0)
_PLATFORM = (0.5, 0.42, 0.35, 1.0)
_PAYLOAD = (0.2, 0.45, 0.85, 1.0)
_DRONE = (1.0, 0.45, 0.0, 1.0)
_GROUND = (0.35, 0.45, 0.35, 0.25)
_WHITE, _BLACK = (1.0, 1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 1.0)


class WireView(NamedTuple):
    """One wire as drawn: exit point to anchor, coloured by tension.

    Attributes:
        name: wire name.
        exit_in_world: wire exit point on the cube [m, world].
        anchor_in_world: anchor point [m, world].
        tension: wire tension [N].
        f_max: tension drawn fully red [N].
        attached: False draws the wire grey (its end is not tied).
    """

    name: str
    exit_in_world: Sequence[float]
    anchor_in_world: Sequence[float]
    tension: float
    f_max: float
    attached: bool = True


class DroneView(NamedTuple):
    """One drone as drawn: a small box with a heading arrow.

    Attributes:
        name: drone name.
        position_in_world: [m].
        yaw: heading about world z [rad].
    """

    name: str
    position_in_world: Sequence[float]
    yaw: float


def timestamp(t: float) -> dict[str, int]:
    """Foxglove time ``{sec, nsec}`` of run time ``t`` >= 0 [s]."""
    sec, nsec = divmod(log_time_ns(t), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _vec3(v: Sequence[float]) -> dict[str, float]:
    if type(v) is np.ndarray:
        v = v.tolist()  # the same floats, without indexing the array
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quat(q: Sequence[float]) -> dict[str, float]:
    if type(q) is np.ndarray:
        q = q.tolist()
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _color(c: Sequence[float]) -> dict[str, float]:
    return {"r": float(c[0]), "g": float(c[1]), "b": float(c[2]), "a": float(c[3])}


def _pose(position: Sequence[float], quat_xyzw: Sequence[float] = _IDENTITY) -> dict:
    return {"position": _vec3(position), "orientation": _quat(quat_xyzw)}


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def _cube(position, size, color, quat_xyzw=_IDENTITY) -> dict:
    return {"pose": _pose(position, quat_xyzw), "size": _vec3(size), "color": _color(color)}


def _sphere(position, diameter: float, color) -> dict:
    return {"pose": _pose(position), "size": _vec3((diameter,) * 3), "color": _color(color)}


def _lines(points: Iterable[Sequence[float]], color, thickness: float) -> dict:
    return {
        "type": LINE_LIST,
        "pose": _pose((0.0, 0.0, 0.0)),
        "thickness": thickness,
        "scale_invariant": False,
        "points": [_vec3(p) for p in points],
        "color": _color(color),
        "colors": [],
        "indices": [],
    }


def _entity(t: float, entity_id: str, metadata: Mapping[str, str] | None = None, **prims) -> dict:
    """A ``foxglove.SceneEntity`` in ``world`` with every primitive list present."""
    out = {
        "timestamp": timestamp(t),
        "frame_id": "world",
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": k, "value": v} for k, v in (metadata or {}).items()],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts"):
        out[kind] = prims.pop(kind, [])
    out["models"] = prims.pop("models", [])
    if prims:
        raise TypeError(f"unknown primitive kinds {sorted(prims)}")
    return out


def tension_color(tension: float, f_min: float, f_max: float) -> tuple[float, float, float, float]:
    """RGBA of a wire: green at ``f_min`` (and below) -> red at ``f_max`` (and above).

    .. math:: s = \\mathrm{clip}((f - f_{min}) / (f_{max} - f_{min}), 0, 1),\\quad
              (r, g, b) = (s, 1 - s, 0)
    """
    span = f_max - f_min
    s = 1.0 if span <= 0.0 else min(max((tension - f_min) / span, 0.0), 1.0)
    if not math.isfinite(s):
        s = 1.0
    return (s, 1.0 - s, 0.0, 1.0)


def _box_edges(center: Sequence[float], size: Sequence[float]) -> list[np.ndarray]:
    """The 12 edges of an axis-aligned box as 24 points (LINE_LIST)."""
    c, h = np.asarray(center, dtype=float), 0.5 * np.asarray(size, dtype=float)
    corners = [c + h * np.array([sx, sy, sz]) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    points = []
    for i in range(8):
        for bit in (1, 2, 4):  # corner index bits: z=1, y=2, x=4
            j = i | bit
            if j != i:
                points += [corners[i], corners[j]]
    return points


def _tag_cubes(pillar, tag) -> list[dict]:
    """A tag as a white square with the black-border square 1 mm in front of it."""
    x, y = float(pillar.position[0]), float(pillar.position[1])
    hx, hy = 0.5 * float(pillar.size[0]), 0.5 * float(pillar.size[1])
    axis, sign = tag.face[1], 1.0 if tag.face[0] == "+" else -1.0
    out = []
    for depth, scale, color in ((0.001, 1.25, _WHITE), (0.002, 1.0, _BLACK)):
        edge = tag.size * scale
        if axis == "x":
            center = (x + sign * (hx + depth), y + tag.offset, tag.height)
            size = (0.002, edge, edge)
        else:
            center = (x + tag.offset, y + sign * (hy + depth), tag.height)
            size = (edge, 0.002, edge)
        out.append(_cube(center, size, color))
    return out


def _static_entities(t: float, environment: Environment) -> list[dict]:
    ground = environment.ground.height
    out = []
    xy = [np.zeros(2)]
    xy += [np.asarray(o.position[:2], float) for o in (*environment.trees, *environment.pillars)]
    xy += [np.asarray(f.origin[:2], float) for f in environment.frames]
    xy += [np.asarray(p.center[:2], float) for p in environment.platforms]
    extent = 2.0 * (float(np.max(np.abs(xy))) + 2.0)
    out.append(
        _entity(
            t, "ground", cubes=[_cube((0, 0, ground - 0.0005), (extent, extent, 0.001), _GROUND)]
        )
    )
    for frame in environment.frames:
        center = np.asarray(frame.origin, dtype=float) + [0.0, 0.0, 0.5 * float(frame.size[2])]
        anchors = [_sphere(a.position, 0.03, _ANCHOR) for a in frame.anchors]
        lines = [_lines(_box_edges(center, frame.size), _FRAME, 0.02)]
        out.append(_entity(t, f"frame/{frame.name}", lines=lines, spheres=anchors))
    for tree in environment.trees:
        center = (tree.position[0], tree.position[1], ground + 0.5 * tree.height)
        trunk = {
            **_cube(center, (2 * tree.radius, 2 * tree.radius, tree.height), _TREE),
            "bottom_scale": 1.0,
            "top_scale": 1.0,
        }
        anchors = [_sphere(a.position, 0.03, _ANCHOR) for a in tree.anchors]
        out.append(_entity(t, f"tree/{tree.name}", cylinders=[trunk], spheres=anchors))
    for pillar in environment.pillars:
        height = pillar.z_top - pillar.z_bottom
        center = (pillar.position[0], pillar.position[1], pillar.z_bottom + 0.5 * height)
        cubes = [_cube(center, (pillar.size[0], pillar.size[1], height), _PILLAR)]
        for tag in pillar.tags:
            cubes += _tag_cubes(pillar, tag)
        out.append(_entity(t, f"pillar/{pillar.name}", cubes=cubes))
    for platform in environment.platforms:
        height = max(platform.top - ground, 0.01)
        center = (platform.center[0], platform.center[1], platform.top - 0.5 * height)
        cube = _cube(center, (platform.size[0], platform.size[1], height), _PLATFORM)
        out.append(_entity(t, f"platform/{platform.name}", cubes=[cube]))
    return out


def static_scene(t: float, environment: Environment) -> dict:
    """``foxglove.SceneUpdate`` of the environment: ground, frames, trees, pillars with
    their AprilTags, platforms, and the named anchor points of frames and trees."""
    return {"deletions": [], "entities": _static_entities(t, environment)}


def scene_update(
    t: float,
    *,
    robot: Robot,
    transform_body_to_world: np.ndarray,
    wires: Iterable[WireView | tuple],
    environment: Environment,
    payload_poses: Mapping[str, np.ndarray],
    drones: Iterable[DroneView | tuple] = (),
    include_static: bool = True,
    body_quat_xyzw: Sequence[float] | None = None,
    encoded_wires: bool = False,
) -> dict:
    """``foxglove.SceneUpdate`` of the robot, its wires, payloads and drones (and the
    environment unless ``include_static`` is False).

    Args:
        t: run time [s].
        robot: the robot (cube size, ``f_min`` for the tension colours).
        transform_body_to_world: 4x4 body pose.
        wires: :class:`WireView` tuples; each wire is a line exit -> anchor coloured by
            :func:`tension_color`, a sphere at its anchor and its tension as text.
        environment: the environment (payload sizes; static parts).
        payload_poses: payload name -> 4x4 ``transform_payload_to_world``.
        drones: :class:`DroneView` tuples.
        include_static: also draw :func:`static_scene`'s entities.
        body_quat_xyzw: ``quat_xyzw_from_matrix`` of the body rotation when the caller
            has it already (the telemetry shares it with ``/tf``).
        encoded_wires: the wires' entities as pre-encoded JSON (``orjson.Fragment``, when
            orjson has them): the same bytes through :func:`encode_message`, for the log.

    Raises:
        LogError: a payload name not in the environment.

    The wires are built as dict literals on Python floats (or filled into templates), key
    for key as the helpers above build them (``tests/cubix_mission/test_scene_bytes.py``).
    """
    T = np.asarray(transform_body_to_world, dtype=float)
    quat = quat_xyzw_from_matrix(T[:3, :3]) if body_quat_xyzw is None else body_quat_xyzw
    sec, nsec = divmod(log_time_ns(t), 1_000_000_000)
    body = _cube(T[:3, 3], (robot.size,) * 3, _BODY, quat)
    entities = [_entity(t, "cubix/body", cubes=[body])]
    f_min = robot.f_min
    views = [wire if type(wire) is WireView else WireView(*wire) for wire in wires]
    if encoded_wires and Fragment is not None:
        entities += _encoded_wires(sec, nsec, views, f_min)
    else:
        entities += [_wire_entity(w.name, sec, nsec, *_wire_values(w, f_min)) for w in views]
    sizes = {p.name: p.size for p in environment.payloads}
    for name, pose in payload_poses.items():
        if name not in sizes:
            raise LogError(
                f"payload {name!r} is not in the environment (payloads: {', '.join(sizes)})"
            )
        P = np.asarray(pose, dtype=float)
        cube = _cube(P[:3, 3], sizes[name], _PAYLOAD, quat_xyzw_from_matrix(P[:3, :3]))
        entities.append(_entity(t, f"payload/{name}", cubes=[cube]))
    for drone in drones:
        d = DroneView(*drone)
        q = _yaw_quat(d.yaw)
        arrow = {
            "pose": _pose(d.position_in_world, q),
            "shaft_length": 0.12,
            "shaft_diameter": 0.01,
            "head_length": 0.04,
            "head_diameter": 0.03,
            "color": _color(_DRONE),
        }
        cube = _cube(d.position_in_world, (0.1, 0.1, 0.04), _DRONE, q)
        entities.append(_entity(t, f"drone/{d.name}", cubes=[cube], arrows=[arrow]))
    if include_static:
        entities += _static_entities(t, environment)
    return {"deletions": [], "entities": entities}


def _xyz_floats(v: Sequence[float]) -> tuple[float, float, float]:
    if type(v) is np.ndarray:
        v = v.tolist()
    return float(v[0]), float(v[1]), float(v[2])


def _wire_values(w: WireView, f_min: float) -> tuple:
    """The values of a wire's entity that change: its metadata strings, anchor, exit,
    label position, colour and label (the slots of :func:`_wire_entity`)."""
    ex, ey, ez = _xyz_floats(w.exit_in_world)
    ax, ay, az = _xyz_floats(w.anchor_in_world)
    tension = w.tension
    if w.attached:
        r, g, b, a = tension_color(tension, f_min, w.f_max)
        r, g, b, a = float(r), float(g), float(b), float(a)
    else:
        r, g, b, a = _SLACK
    mx, my, mz = 0.5 * (ex + ax), 0.5 * (ey + ay), 0.5 * (ez + az)
    strings = f"{tension:.2f}", str(bool(w.attached))
    return (*strings, ax, ay, az, ex, ey, ez, mx, my, mz, r, g, b, a, f"{w.name} {tension:.0f} N")


# fmt: off
def _wire_entity(name, sec, nsec, tension_s, attached_s, ax, ay, az, ex, ey, ez, mx, my, mz,
                 r, g, b, a, label) -> dict:
    """A wire's entity from its values (:func:`_wire_values`): the line exit -> anchor, a
    sphere at the anchor, the tension as text, as ``_entity``, ``_lines``, ``_sphere``
    and ``_text`` (the original helpers) made it, key for key."""
    def identity():
        return {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}

    return {
        "timestamp": {"sec": sec, "nsec": nsec}, "frame_id": "world", "id": f"wire/{name}",
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
        "metadata": [{"key": "tension_N", "value": tension_s},
                     {"key": "attached", "value": attached_s}],
        "arrows": [], "cubes": [],
        "spheres": [{
            "pose": {"position": {"x": ax, "y": ay, "z": az}, "orientation": identity()},
            "size": {"x": 0.04, "y": 0.04, "z": 0.04},
            "color": {"r": 0.95, "g": 0.75, "b": 0.1, "a": 1.0},  # _ANCHOR
        }],
        "cylinders": [],
        "lines": [{
            "type": LINE_LIST,
            "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": identity()},
            "thickness": 0.008, "scale_invariant": False,
            "points": [{"x": ex, "y": ey, "z": ez}, {"x": ax, "y": ay, "z": az}],
            "color": {"r": r, "g": g, "b": b, "a": a}, "colors": [], "indices": [],
        }],
        "triangles": [],
        "texts": [{
            "pose": {"position": {"x": mx, "y": my, "z": mz}, "orientation": identity()},
            "billboard": True, "font_size": 14.0, "scale_invariant": True,
            "color": {"r": r, "g": g, "b": b, "a": a}, "text": label,
        }],
        "models": [],
    }
# fmt: on


_WIRE_TEMPLATES: dict[str, JsonTemplate] = {}


def _encoded_wires(sec: int, nsec: int, wires: list[WireView], f_min: float) -> list:
    """The wires' entities as JSON fragments, filled into one template per wire name with
    one encoding of all their floats (the bytes of :func:`_wire_entity`'s dicts)."""
    values = [_wire_values(w, f_min) for w in wires]
    floats = encoded_floats([x for v in values for x in v[2:15]])
    stamp = (b"%d" % sec, b"%d" % nsec)
    out = []
    for k, w in enumerate(wires):
        template = _WIRE_TEMPLATES.get(w.name)
        if template is None:
            if len(_WIRE_TEMPLATES) > 4096:
                _WIRE_TEMPLATES.clear()
            template = JsonTemplate(partial(_wire_entity, w.name), 18)
            _WIRE_TEMPLATES[w.name] = template
        v = values[k]
        # the metadata strings are digits, a sign, a point, nan, inf, True or False
        head = (*stamp, b'"%s"' % v[0].encode(), b'"%s"' % v[1].encode())
        label = encode_message(v[15])
        out.append(Fragment(template.fill((*head, *floats[13 * k : 13 * k + 13], label))))
    return out


def frame_transforms(
    t: float,
    transform_body_to_world: np.ndarray,
    others: Mapping[str, np.ndarray] | None = None,
    body_quat_xyzw: Sequence[float] | None = None,
) -> dict:
    """``foxglove.FrameTransforms``: frame ``body`` (and ``others``) as children of ``world``.

    A Foxglove transform from parent to child holds the child's pose in the parent,
    i.e. ``transform_body_to_world`` here.

    Args:
        t: run time [s].
        transform_body_to_world: 4x4 body pose.
        others: more child frames of ``world``: name -> 4x4 ``transform_<name>_to_world``.
        body_quat_xyzw: ``quat_xyzw_from_matrix`` of the body rotation, when known.
    """
    frames = {"body": transform_body_to_world, **(others or {})}
    sec, nsec = divmod(log_time_ns(t), 1_000_000_000)
    transforms = []
    for child, T in frames.items():
        T = np.asarray(T, dtype=float)
        known = child == "body" and body_quat_xyzw is not None
        q = body_quat_xyzw if known else quat_xyzw_from_matrix(T[:3, :3])
        stamp = {"sec": sec, "nsec": nsec}
        transforms.append({"timestamp": stamp, "parent_frame_id": "world", "child_frame_id": child,
                           "translation": _vec3(T[:3, 3]), "rotation": _quat(q)})  # fmt: skip
    return {"transforms": transforms}


def log_message(
    t: float,
    level: str | int,
    text: str,
    name: str = "cubix_mission",
    file: str = "",
    line: int = 0,
) -> dict:
    """``foxglove.Log``.

    Args:
        level: ``debug``, ``info``, ``warning``, ``error``, ``fatal`` or Foxglove's number 0-5.

    Raises:
        LogError: unknown level.
    """
    if isinstance(level, str):
        number = LOG_LEVELS.get(level.lower())
    else:
        number = int(level) if int(level) in LOG_LEVELS.values() else None
    if number is None:
        raise LogError(f"log level {level!r} unknown (choices: {', '.join(LOG_LEVELS)} or 0-5)")
    return {
        "timestamp": timestamp(t),
        "level": number,
        "message": str(text),
        "name": name,
        "file": file,
        "line": int(line),
    }


def compressed_image(
    t: float, data: bytes, image_format: str = "jpeg", frame_id: str = "camera"
) -> dict:
    """``foxglove.CompressedImage`` (``data`` base64-encoded as the JSON schema requires).

    Args:
        data: the encoded image bytes.
        image_format: ``jpeg``, ``png``, ``webp`` or ``avif``.
        frame_id: the camera's optical frame.
    """
    return {
        "timestamp": timestamp(t),
        "frame_id": frame_id,
        "data": base64.b64encode(data).decode("ascii"),
        "format": image_format,
    }
