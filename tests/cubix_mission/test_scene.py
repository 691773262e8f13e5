"""Foxglove messages: conformance with the official schemas, field by field, and geometry."""

from __future__ import annotations

import base64
import copy

import jsonschema
import numpy as np
import pytest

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
from cubix_mission.errors import LogError
from cubix_mission.robot import load_robot
from cubix_mission.scene import (
    DroneView,
    WireView,
    compressed_image,
    frame_transforms,
    log_message,
    scene_update,
    static_scene,
    tension_color,
    timestamp,
)
from cubix_mission.schemas import foxglove_schema
from cubix_mission.spatial import matrix_from_quat_xyzw, matrix_from_rpy, transform_from

ROBOT = load_robot()
ENV = Environment(
    ground=Ground(height=0.1),
    frames=(
        Frame(
            "cage",
            np.array([0.0, 0.0, 0.1]),
            np.array([1.0, 1.2, 1.5]),
            (AnchorPoint("c0", np.array([0.5, 0.6, 1.6])),),
        ),
    ),
    trees=(
        Tree(
            "oak", np.array([2.0, -1.0]), 0.2, 6.0, (AnchorPoint("high", np.array([2, -1, 2.0])),)
        ),
    ),
    pillars=(
        Pillar(
            "p1",
            np.array([-3.0, 1.0]),
            np.array([0.35, 0.70]),
            2.0,
            3.5,
            (AprilTagPlacement(5, "+x", 0.12, 2.6, 0.1), AprilTagPlacement(6, "-y", 0.12, 2.8)),
        ),
    ),
    platforms=(Platform("table", np.array([0.3, 0.2, 0.8]), np.array([0.6, 0.4])),),
    payloads=(Payload("box", np.array([0.0, 0.0, 0.2]), np.array([0.2, 0.3, 0.25]), 1.0),),
)


def _strict(schema):
    """The schema with every property required and no other property allowed, recursively.

    Foxglove draws a JSON message only if it has every field of its schema; the
    official schemas leave many fields optional (e.g. ``sec``/``nsec``), so check harder.
    """
    schema = copy.deepcopy(schema)

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "object" and "properties" in node:
                node["required"] = list(node["properties"])
                node["additionalProperties"] = False
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(schema)
    return schema


def _errors(message, name):
    official = foxglove_schema(name)
    out = []
    for schema in (official, _strict(official)):
        validator = jsonschema.Draft202012Validator(schema)
        out += [f"{list(e.absolute_path)}: {e.message}" for e in validator.iter_errors(message)]
    return out


def _pose(rpy=(0.1, -0.2, 0.7), position=(0.1, 0.2, 0.9)):
    return transform_from(matrix_from_rpy(np.array(rpy)), np.array(position))


def _wires(T, tensions=None):
    anchors = np.array([[sx, sy, 2.0] for sx in (-1, 1) for sy in (-1, 1)] * 2)
    exits = (T[:3, :3] @ ROBOT.exit_points_in_body.T).T + T[:3, 3]
    tensions = np.linspace(ROBOT.f_min, ROBOT.f_max, 8) if tensions is None else tensions
    attached = [True] * 7 + [False]
    return [
        WireView(f"w{i}", exits[i], anchors[i], float(tensions[i]), ROBOT.f_max, attached[i])
        for i in range(8)
    ]


def _scene(T=None, include_static=True, t=1.25):
    T = _pose() if T is None else T
    return scene_update(
        t,
        robot=ROBOT,
        transform_body_to_world=T,
        wires=_wires(T),
        environment=ENV,
        payload_poses={"box": _pose((0, 0, 0.3), (0.0, 0.0, 0.6))},
        drones=[DroneView("d1", [1.0, 1.0, 2.5], 0.4)],
        include_static=include_static,
    )


def _entity(msg, entity_id):
    (out,) = [e for e in msg["entities"] if e["id"] == entity_id]
    return out


def _xyz(d):
    return np.array([d["x"], d["y"], d["z"]])


def _rotation(q):
    return matrix_from_quat_xyzw([q["x"], q["y"], q["z"], q["w"]])


# -- conformance -------------------------------------------------------------------------------


def test_scene_update_matches_the_official_schema_field_by_field():
    assert _errors(_scene(), "foxglove.SceneUpdate") == []
    assert _errors(_scene(include_static=False), "foxglove.SceneUpdate") == []
    assert _errors(static_scene(0.0, ENV), "foxglove.SceneUpdate") == []
    assert _errors(static_scene(0.0, Environment()), "foxglove.SceneUpdate") == []


def test_other_foxglove_messages_match_their_schemas():
    others = {"camera": _pose((0.0, 0.5, 0.0), (0.1, 0, 0))}
    assert _errors(frame_transforms(2.0, _pose(), others), "foxglove.FrameTransforms") == []
    for level in ("debug", "info", "warning", "error", "fatal", 0, 4):
        assert _errors(log_message(0.5, level, "text"), "foxglove.Log") == []
    image = compressed_image(0.5, b"\xff\xd8jpeg-bytes", "jpeg", "d1/camera")
    assert _errors(image, "foxglove.CompressedImage") == []


def test_strict_check_catches_a_missing_primitive_list_and_bad_timestamps():
    msg = _scene(include_static=False)
    del msg["entities"][0]["models"]
    assert any("'models' is a required property" in e for e in _errors(msg, "foxglove.SceneUpdate"))
    msg = _scene(include_static=False)
    msg["entities"][0]["timestamp"] = {"sec": 1}
    assert _errors(msg, "foxglove.SceneUpdate")
    msg = log_message(0.0, "info", "x")
    msg["level"] = 9
    assert _errors(msg, "foxglove.Log")


# -- content -----------------------------------------------------------------------------------


def test_timestamps():
    assert timestamp(1.5) == {"sec": 1, "nsec": 500_000_000}
    assert timestamp(2.9999999999) == {"sec": 3, "nsec": 0}
    assert timestamp(0.0) == {"sec": 0, "nsec": 0}
    with pytest.raises(LogError, match="t must be a finite number >= 0 s"):
        timestamp(-1.0)


def test_body_cube_has_the_body_pose_and_size():
    T = _pose()
    cube = _entity(_scene(T), "cubix/body")["cubes"][0]
    assert np.allclose(_xyz(cube["pose"]["position"]), T[:3, 3])
    assert np.allclose(_rotation(cube["pose"]["orientation"]), T[:3, :3], atol=1e-12)
    assert np.allclose(_xyz(cube["size"]), ROBOT.size)


def test_wires_run_from_exit_to_anchor_coloured_by_tension():
    T = _pose()
    msg = _scene(T)
    wires = _wires(T)
    for w in wires:
        entity = _entity(msg, f"wire/{w.name}")
        line = entity["lines"][0]
        assert line["type"] == 2 and len(line["points"]) == 2
        assert np.allclose(_xyz(line["points"][0]), w.exit_in_world)
        assert np.allclose(_xyz(line["points"][1]), w.anchor_in_world)
        assert np.allclose(_xyz(entity["spheres"][0]["pose"]["position"]), w.anchor_in_world)
        assert {"key": "tension_N", "value": f"{w.tension:.2f}"} in entity["metadata"]
    first, last = _entity(msg, "wire/w0"), _entity(msg, "wire/w7")
    assert first["lines"][0]["color"] == {"r": 0.0, "g": 1.0, "b": 0.0, "a": 1.0}
    assert last["lines"][0]["color"]["r"] == last["lines"][0]["color"]["g"]  # detached: grey
    assert tension_color(ROBOT.f_max, ROBOT.f_min, ROBOT.f_max) == (1.0, 0.0, 0.0, 1.0)
    mid = 0.5 * (ROBOT.f_min + ROBOT.f_max)
    assert tension_color(mid, ROBOT.f_min, ROBOT.f_max) == pytest.approx((0.5, 0.5, 0.0, 1.0))
    assert tension_color(0.0, ROBOT.f_min, ROBOT.f_max) == (0.0, 1.0, 0.0, 1.0)
    assert tension_color(1e4, ROBOT.f_min, ROBOT.f_max) == (1.0, 0.0, 0.0, 1.0)


def test_entity_ids_are_unique_and_stable():
    a, b = _scene(_pose(), t=1.0), _scene(_pose((0.3, 0.1, -1.0), (0.5, 0.0, 1.0)), t=2.0)
    ids_a, ids_b = [e["id"] for e in a["entities"]], [e["id"] for e in b["entities"]]
    assert ids_a == ids_b and len(set(ids_a)) == len(ids_a)
    assert {"cubix/body", "payload/box", "drone/d1", "tree/oak", "pillar/p1"} <= set(ids_a)
    assert all(e["frame_id"] == "world" for e in a["entities"])
    assert all(e["timestamp"] == {"sec": 2, "nsec": 0} for e in b["entities"])
    static_ids = {e["id"] for e in static_scene(0.0, ENV)["entities"]}
    dynamic_ids = {e["id"] for e in _scene(include_static=False)["entities"]}
    assert static_ids | dynamic_ids == set(ids_a) and not static_ids & dynamic_ids


def test_environment_geometry():
    msg = static_scene(0.0, ENV)
    edges = _entity(msg, "frame/cage")["lines"][0]["points"]
    assert len(edges) == 24
    for p, q in zip(edges[::2], edges[1::2], strict=True):
        d = np.abs(_xyz(q) - _xyz(p))
        assert np.count_nonzero(d > 1e-12) == 1  # along one axis
        assert np.max(d) == pytest.approx(ENV.frames[0].size[np.argmax(d)])
    zs = [_xyz(p)[2] for p in edges]
    assert min(zs) == pytest.approx(0.1) and max(zs) == pytest.approx(1.6)

    trunk = _entity(msg, "tree/oak")["cylinders"][0]
    bottom = trunk["pose"]["position"]["z"] - 0.5 * trunk["size"]["z"]
    assert bottom == pytest.approx(ENV.ground.height) and trunk["size"]["x"] == pytest.approx(0.4)

    pillar, white, black, *_ = _entity(msg, "pillar/p1")["cubes"]
    x_face = -3.0 + 0.175
    assert _xyz(pillar["size"]) == pytest.approx([0.35, 0.70, 1.5])
    assert white["pose"]["position"]["x"] > x_face and black["pose"]["position"]["x"] > x_face
    assert black["pose"]["position"]["x"] - x_face < 0.005
    assert _xyz(black["pose"]["position"])[1:] == pytest.approx([1.1, 2.6])
    assert black["size"]["y"] == pytest.approx(0.12) and black["color"]["r"] == 0.0

    ground = _entity(msg, "ground")["cubes"][0]
    assert ground["pose"]["position"]["z"] == pytest.approx(ENV.ground.height, abs=1e-3)
    assert min(ground["size"]["x"], ground["size"]["y"]) / 2 > 3.0 + 0.35  # covers the pillar

    table = _entity(msg, "platform/table")["cubes"][0]
    top = table["pose"]["position"]["z"] + 0.5 * table["size"]["z"]
    assert top == pytest.approx(0.8)


def test_payloads_and_drones():
    P = _pose((0, 0, 0.3), (0.0, 0.0, 0.6))
    msg = _scene()
    box = _entity(msg, "payload/box")["cubes"][0]
    assert np.allclose(_xyz(box["pose"]["position"]), P[:3, 3])
    assert np.allclose(_rotation(box["pose"]["orientation"]), P[:3, :3])
    assert _xyz(box["size"]) == pytest.approx([0.2, 0.3, 0.25])
    arrow = _entity(msg, "drone/d1")["arrows"][0]
    heading = _rotation(arrow["pose"]["orientation"]) @ [1.0, 0.0, 0.0]
    assert heading == pytest.approx([np.cos(0.4), np.sin(0.4), 0.0])
    with pytest.raises(LogError, match="payload 'crate' is not in the environment"):
        scene_update(
            0.0,
            robot=ROBOT,
            transform_body_to_world=np.eye(4),
            wires=[],
            environment=ENV,
            payload_poses={"crate": np.eye(4)},
        )


def test_frame_transforms_give_child_poses_in_world():
    T, C = _pose(), _pose((0.0, 0.5, 0.0), (0.1, 0, 0))
    msg = frame_transforms(3.0, T, {"camera": C})
    for tf, expected in zip(msg["transforms"], (T, C), strict=True):
        assert tf["parent_frame_id"] == "world"
        assert np.allclose(_xyz(tf["translation"]), expected[:3, 3])
        assert np.allclose(_rotation(tf["rotation"]), expected[:3, :3])
    assert [tf["child_frame_id"] for tf in msg["transforms"]] == ["body", "camera"]


def test_log_message_and_image():
    assert log_message(1.0, "WARNING", "w")["level"] == 3
    assert log_message(1.0, 5, "f")["level"] == 5
    with pytest.raises(LogError, match="log level 'loud' unknown"):
        log_message(1.0, "loud", "x")
    with pytest.raises(LogError, match="log level 7 unknown"):
        log_message(1.0, 7, "x")
    raw = bytes(range(256))
    assert base64.b64decode(compressed_image(0.0, raw)["data"]) == raw
