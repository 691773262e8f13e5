"""The dynamic scene (``/scene``, ``/tf``) is built for speed, with dict literals on Python
floats: the log must hold the bytes the plain builders gave. ``_reference_*`` below are
those builders (the helpers of :mod:`cubix_mission.scene` as they were), compared byte
for byte after :func:`encode_message` on wires attached and slack, tensions in and out
of range and not finite, list and array inputs, signed zeros, payloads and drones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cubix_mission.environment import Environment, Payload
from cubix_mission.robot import load_robot
from cubix_mission.scene import DroneView, WireView, frame_transforms, scene_update
from cubix_mission.schemas.encoding import encode_message
from cubix_mission.spatial import matrix_from_rpy, quat_xyzw_from_matrix, transform_from

ROBOT = load_robot()
ENV = Environment(payloads=(Payload("box", np.zeros(3), np.array([0.2, 0.3, 0.25]), 1.0),))
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


def _ts(t):
    sec, nsec = divmod(int(t * 1e9 + 0.5), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _vec3(v):
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quat(q):
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _color(c):
    return {"r": float(c[0]), "g": float(c[1]), "b": float(c[2]), "a": float(c[3])}


def _pose(position, quat_xyzw=_IDENTITY):
    return {"position": _vec3(position), "orientation": _quat(quat_xyzw)}


def _cube(position, size, color, quat_xyzw=_IDENTITY):
    return {"pose": _pose(position, quat_xyzw), "size": _vec3(size), "color": _color(color)}


def _entity(t, entity_id, metadata=None, **prims):
    out = {
        "timestamp": _ts(t),
        "frame_id": "world",
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": k, "value": v} for k, v in (metadata or {}).items()],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts"):
        out[kind] = prims.pop(kind, [])
    out["models"] = prims.pop("models", [])
    return out


def _tension_color(tension, f_min, f_max):
    span = f_max - f_min
    s = 1.0 if span <= 0.0 else min(max((tension - f_min) / span, 0.0), 1.0)
    if not math.isfinite(s):
        s = 1.0
    return (s, 1.0 - s, 0.0, 1.0)


def _reference_scene(t, robot, T, wires, payload_poses, drones):
    quat = quat_xyzw_from_matrix(T[:3, :3])
    body = _cube(T[:3, 3], (robot.size,) * 3, (0.55, 0.62, 0.72, 1.0), quat)
    entities = [_entity(t, "cubix/body", cubes=[body])]
    for wire in wires:
        w = WireView(*wire)
        exit_, anchor = np.asarray(w.exit_in_world, float), np.asarray(w.anchor_in_world, float)
        color = _tension_color(w.tension, robot.f_min, w.f_max) if w.attached else (0.6,) * 4
        lines = {
            "type": 2,
            "pose": _pose((0.0, 0.0, 0.0)),
            "thickness": 0.008,
            "scale_invariant": False,
            "points": [_vec3(p) for p in (exit_, anchor)],
            "color": _color(color),
            "colors": [],
            "indices": [],
        }
        sphere = {
            "pose": _pose(anchor),
            "size": _vec3((0.04,) * 3),
            "color": _color((0.95, 0.75, 0.1, 1.0)),
        }
        text = {
            "pose": _pose(0.5 * (exit_ + anchor)),
            "billboard": True,
            "font_size": 14.0,
            "scale_invariant": True,
            "color": _color(color),
            "text": f"{w.name} {w.tension:.0f} N",
        }
        metadata = {"tension_N": f"{w.tension:.2f}", "attached": str(bool(w.attached))}
        entities.append(
            _entity(t, f"wire/{w.name}", metadata, lines=[lines], spheres=[sphere], texts=[text])
        )
    for name, P in payload_poses.items():
        cube = _cube(
            P[:3, 3], (0.2, 0.3, 0.25), (0.2, 0.45, 0.85, 1.0), quat_xyzw_from_matrix(P[:3, :3])
        )
        entities.append(_entity(t, f"payload/{name}", cubes=[cube]))
    for d in drones:
        q = (0.0, 0.0, math.sin(0.5 * d.yaw), math.cos(0.5 * d.yaw))
        arrow = {
            "pose": _pose(d.position_in_world, q),
            "shaft_length": 0.12,
            "shaft_diameter": 0.01,
            "head_length": 0.04,
            "head_diameter": 0.03,
            "color": _color((1.0, 0.45, 0.0, 1.0)),
        }
        cube = _cube(d.position_in_world, (0.1, 0.1, 0.04), (1.0, 0.45, 0.0, 1.0), q)
        entities.append(_entity(t, f"drone/{d.name}", cubes=[cube], arrows=[arrow]))
    return {"deletions": [], "entities": entities}


def _reference_tf(t, T, others):
    stamp = _ts(t)
    return {
        "transforms": [
            {
                "timestamp": stamp,
                "parent_frame_id": "world",
                "child_frame_id": child,
                "translation": _vec3(F[:3, 3]),
                "rotation": _quat(quat_xyzw_from_matrix(F[:3, :3])),
            }
            for child, F in {"body": T, **others}.items()
        ]
    }


def _wires(T, as_lists: bool):
    exits = (ROBOT.exit_points_in_body @ T[:3, :3].T + T[:3, 3]).tolist()
    anchors = [[sx, sy, 2.0] for sx in (-1.5, 1.5) for sy in (-1.0, -0.0)] * 2
    anchors[5] = [0, 1, 3]  # integers
    tensions = [ROBOT.f_min - 3.0, ROBOT.f_min, 37.25, 0.5, ROBOT.f_max, 1e4, math.nan, -0.0]
    attached = [True, True, True, False, True, True, True, False]
    return [
        WireView(
            f"w{i}" if i != 7 else 'w"7\\é',
            exits[i] if as_lists else np.array(exits[i]),
            anchors[i] if as_lists else np.asarray(anchors[i], dtype=float),
            tensions[i],
            ROBOT.f_max,
            attached[i],
        )
        for i in range(8)
    ]


@pytest.mark.parametrize(
    ("t", "rpy", "position", "as_lists"),
    [
        (1.25, (0.1, -0.2, 0.7), (0.1, 0.2, 0.9), True),
        (30.007, (0.0, 0.0, 0.0), (-0.0, 0.0, 0.6), False),
        (0.0, (3.1, 0.01, -2.9), (1e-9, -2.5, 1e3), True),
    ],
)
def test_the_dynamic_scene_and_tf_have_the_plain_builders_bytes(t, rpy, position, as_lists):
    T = transform_from(matrix_from_rpy(np.array(rpy)), np.array(position))
    P = transform_from(matrix_from_rpy(np.array([0.0, 0.0, 0.4])), np.array([0.3, -0.2, 0.1]))
    drones = [DroneView("d1", [1.0, 1.0, 2.5], 0.4), ("d2", np.array([-1.0, 0.5, 0.0]), -0.0)]
    wires = _wires(T, as_lists)
    expected = _reference_scene(t, ROBOT, T, wires, {"box": P}, [DroneView(*d) for d in drones])
    kw = dict(robot=ROBOT, transform_body_to_world=T, environment=ENV, payload_poses={"box": P})
    got = scene_update(t, wires=wires, drones=drones, include_static=False, **kw)
    assert encode_message(got) == encode_message(expected)
    quat = quat_xyzw_from_matrix(T[:3, :3])
    got = scene_update(
        t, wires=wires, drones=drones, include_static=False, body_quat_xyzw=quat, **kw
    )
    assert encode_message(got) == encode_message(expected)
    got = scene_update(
        t, wires=wires, drones=drones, include_static=False, encoded_wires=True, **kw
    )
    assert encode_message(got) == encode_message(expected)  # the log's: JSON fragments
    tuples = [tuple(w) for w in wires]  # plain tuples are WireViews too
    got = scene_update(t, wires=tuples, drones=drones, include_static=False, **kw)
    assert encode_message(got) == encode_message(expected)

    camera = {"d1/camera": P}
    expected = encode_message(_reference_tf(t, T, camera))
    assert encode_message(frame_transforms(t, T, camera)) == expected
    assert encode_message(frame_transforms(t, T, camera, body_quat_xyzw=quat)) == expected
    assert encode_message(frame_transforms(t, T, camera, body_quat_xyzw=quat.tolist())) == expected
