"""Review on hostile logs: seeded mutations of a small real log, and one test per known case.

Every log ends in a clean ``error: ...`` (exit 2) or a correct report, never a
traceback. The expected verdict of a mutated message comes from ``jsonschema``
(an implementation independent of the review's own validator), with the log's
convention that a number may be ``null`` (NaN).
"""

from __future__ import annotations

import copy
import json
import random
from pathlib import Path

import jsonschema
import numpy as np
import orjson
import pytest
from mcap.writer import Writer

from cubix_mission.cli import main
from cubix_mission.log import LogReader, RunLogger, run_metadata
from cubix_mission.schemas import topic_definition
from cubix_mission.schemas.encoding import METADATA_NAME, encode_metadata

# one xdist worker runs the whole module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("hostile_logs")

SEED = 20250314
N_MUTANTS = 60
DEEP = 100_000
MISSION = "name: hostile\nsteps:\n  - move: {name: go, to: {position: [0, 0, 0.5]}, duration: 1}\n"


def _meta() -> dict:
    return run_metadata(
        mission_file="hostile.yaml",
        mission_text=MISSION,
        robot={"name": "test"},
        environment={"pillars": []},
        seed=1,
        mission_name="hostile",
        backend="sim",
    )


def _base_messages() -> list[tuple[str, float, dict]]:
    """A short pose-controlled run: one move step, 20 ticks, one fault, a drone."""
    out: list[tuple[str, float, dict]] = []
    step = {"index": 0, "name": "go", "kind": "move", "message": "", "attempt": 1}
    out.append(("/mission/step", 0.0, {"t": 0.0, **step, "status": "started"}))
    for k in range(20):
        t = k * 0.05
        pos = [0.0, 0.0, 0.5 + 0.001 * k]
        z3, q = [0.0] * 3, [0.0, 0.0, 0.0, 1.0]
        state = {"t": t, "position": pos, "quat_xyzw": q, "rpy": z3, "linear_velocity": z3}
        state |= {"angular_velocity": z3, "wire_lengths": [1.0] * 4, "wire_speeds": [0.0] * 4}
        out.append(("/cubix/state", t, state | {"odometry_ok": True}))
        ref = {"t": t, "position": pos, "rpy": z3, "quat_xyzw": q, "linear_velocity": z3}
        ref |= {"angular_velocity": z3, "linear_acceleration": z3, "angular_acceleration": z3}
        out.append(("/cubix/reference", t, ref | {"step": "go"}))
        ten = {"t": t, "wires": ["a", "b", "c", "d"], "reference": [10.0] * 4}
        ten |= {"final": [10.0] * 4, "min": [5.0] * 4, "max": [100.0] * 4}
        ten |= {"saturated_low": [False] * 4, "saturated_high": [False] * 4}
        out.append(("/cubix/tension", t, ten | {"status": "optimal", "solve_time_us": 20.0}))
        wrench = {k2: [0.0] * 6 for k2 in ("feedback", "gravity", "reference", "achieved")}
        out.append(("/cubix/wrench", t, {"t": t, **wrench, "residual": [0.0] * 6}))
        current = {"t": t, "winches": [0, 1, 2, 3], "current": [0.1] * 4}
        current |= {"clamped": [False] * 4, "modes": ["CURRENT"] * 4, "control_step_us": 50.0}
        out.append(("/cubix/current", t, current))
        truth = {"t": t, "position": pos, "quat_xyzw": q, "linear_velocity": z3}
        truth |= {"angular_velocity": z3, "tensions": [10.0] * 4, "unstretched_lengths": [1] * 4}
        truth |= {"anchors": [{"x": 1.0, "y": 1.0, "z": 2.0}] * 4, "attached": [True] * 4}
        truth |= {"exit_points": [{"x": 0.0, "y": 0.0, "z": 0.5}] * 4, "broken": [False] * 4}
        out.append(("/sim/truth", t, truth | {"payloads": []}))
        drone = {"t": t, "frame": "world", "position": [1.0, 0.0, 1.0], "yaw": 0.0}
        out.append(("/drone/d1/state", t, drone | {"velocity": z3, "battery": 0.9, "flying": True}))
        out.append(("/drone/d1/command", t, {"t": t, "velocity": z3, "yaw_rate": 0.0}))
    fault = {"t": 0.5, "kind": "odometry_lost", "source": "executor", "severity": "warning"}
    out.append(("/mission/fault", 0.5, fault | {"message": "stale", "data": {"age": 0.2}}))
    out.append(("/mission/step", 0.95, {"t": 0.95, **step, "status": "succeeded"}))
    out.sort(key=lambda m: m[1])
    return out


BASE = _base_messages()


def write_base(path: Path) -> Path:
    """The base log, written by the project's RunLogger."""
    with RunLogger(path, metadata=_meta(), validate=True) as log:
        for topic, t, message in BASE:
            log.write(topic, t, message)
    return path


def write_crafted(
    path: Path,
    messages: list[tuple[str, float, dict | bytes]],
    *,
    raw_metadata: dict[str, str] | None = None,
    schemas: dict[str, bytes] | None = None,
) -> Path:
    """A log written with the mcap writer directly: raw message bytes, metadata and schemas."""
    schemas = schemas or {}
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="cubix-mission 0.1.0")
        w.add_metadata(METADATA_NAME, raw_metadata or encode_metadata(_meta()))
        channels: dict[str, int] = {}
        for topic, t, message in messages:
            if topic not in channels:
                d = topic_definition(topic)
                data = schemas.get(topic, json.dumps(d.schema).encode())
                sid = w.register_schema(d.schema_name, "jsonschema", data)
                channels[topic] = w.register_channel(topic, "json", sid)
            data = message if isinstance(message, bytes) else orjson.dumps(message)
            ns = int(t * 1e9 + 0.5)
            w.add_message(channels[topic], ns, data, ns)
        w.finish()
    return path


def review(capsys, path: Path, *extra: str) -> tuple[int, dict | None, str]:
    """(exit code, JSON document or None, stderr); asserts there was no traceback."""
    code = main(["review", str(path), "--json", *extra])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert "internal error" not in err, err
    assert code in (0, 2)
    if code == 2 and not out:
        assert err.startswith("error: "), err
        return code, None, err
    return code, json.loads(out), err


def _nullable(schema):
    """The schema with the log's convention: every number may be null (NaN)."""
    if isinstance(schema, dict):
        out = {k: _nullable(v) for k, v in schema.items()}
        if out.get("type") == "number":
            out["type"] = ["number", "null"]
        return out
    if isinstance(schema, list):
        return [_nullable(v) for v in schema]
    return schema


def oracle_valid(topic: str, message) -> bool:
    """Does the message validate? By jsonschema, plus the review's cross-field rules."""
    schema = _nullable(topic_definition(topic).schema)
    if not jsonschema.Draft202012Validator(schema).is_valid(message):
        return False
    if topic == "/cubix/tension":
        names = ("reference", "final", "min", "max", "saturated_low", "saturated_high")
        return all(len(message[k]) == len(message["wires"]) for k in names)
    if topic == "/sim/truth":
        return len(message["attached"]) == len(message["tensions"])
    return True


# -- seeded mutations ------------------------------------------------------------------------

WRONG = ["text", 7, -1, 1.5, True, None, [], [1, "x"], {}, {"x": None}]


def _leaves(value, path=()):
    yield path
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(value, list):
        for i, v in enumerate(value[:3]):
            yield from _leaves(v, (*path, i))


def _set(message, path, value):
    target = message
    for part in path[:-1]:
        target = target[part]
    if value is _DELETE:
        target.pop(path[-1])  # a dict key or a list index
    else:
        target[path[-1]] = value


_DELETE = object()


def mutate_message(rng: random.Random, message: dict) -> dict | bytes:
    m = copy.deepcopy(message)
    paths = [p for p in _leaves(m) if p]
    path = rng.choice(paths)
    kind = rng.choice(["wrong_type", "null", "missing", "enum", "extra", "deep", "not_json"])
    if kind == "wrong_type":
        _set(m, path, rng.choice(WRONG))
    elif kind == "null":
        _set(m, path, None)
    elif kind == "missing":
        _set(m, path, _DELETE)
    elif kind == "enum" and "status" in m:
        m["status"] = rng.choice(["exploded", "", "SUCCEEDED", "started "])
    elif kind == "enum" and "severity" in m:
        m["severity"] = "doom"
    elif kind == "extra":
        m[rng.choice(["bogus", "t2", ""])] = 1.0
    elif kind == "deep":
        _set(m, path, "@DEEP@")
        return orjson.dumps(m).replace(b'"@DEEP@"', b"[" * DEEP + b"]" * DEEP)
    elif kind == "not_json":
        return orjson.dumps(m)[: rng.randrange(1, 40)]
    else:
        _set(m, path, rng.choice(WRONG))
    return m


def _mutants() -> list[tuple[str, int]]:
    kinds = ["message"] * 36 + ["cut"] * 14 + ["metadata"] * 10
    return [(kind, k) for k, kind in enumerate(kinds[:N_MUTANTS])]


@pytest.fixture(scope="module")
def base_log(tmp_path_factory) -> Path:
    return write_base(tmp_path_factory.mktemp("hostile") / "base.mcap")


def test_base_log_is_valid_and_reviewed(capsys, base_log):
    code, doc, _ = review(capsys, base_log)
    assert code == 0 and doc["validation"]["valid"] is True
    assert doc["outcome"] == "succeeded" and doc["log"]["truncated"] is False


@pytest.mark.parametrize(("kind", "k"), _mutants(), ids=lambda v: str(v))
def test_seeded_hostile_log(capsys, tmp_path, base_log, kind, k):
    rng = random.Random(SEED * 1000 + k)
    path = tmp_path / f"{kind}{k}.mcap"
    if kind == "cut":
        data = base_log.read_bytes()
        path.write_bytes(data[: rng.randrange(1, len(data))])
        code, doc, err = review(capsys, path)
        if code == 2:  # cut inside the header or metadata: nothing to review
            assert doc is None and ("cut short" in err or "not an MCAP file" in err), err
        else:
            assert doc["log"]["truncated"] is True and doc["outcome"] == "truncated"
        return
    if kind == "metadata":
        raw = encode_metadata(_meta())
        key = rng.choice(["robot", "mission_file", "mission_text", "seed", "environment"])
        choice = rng.randrange(4)
        if choice == 0:
            del raw[key]
        elif choice == 1:
            raw[key] = json.dumps(rng.choice(["text", 1.5, [1], {"pillars": [{"name": 3}]}]))
            raw["json_keys"] = json.dumps([*json.loads(raw["json_keys"]), key])
        elif choice == 2:
            raw[key] = "[" * DEEP
            raw["json_keys"] = json.dumps([*json.loads(raw["json_keys"]), key])
        else:
            raw["json_keys"] = rng.choice(["{", "[1]", "null", '"robot"'])
        write_crafted(path, list(BASE), raw_metadata=raw)
        code, doc, err = review(capsys, path)
        assert code == 2  # every metadata mutation above breaks the metadata or its record
        if doc is not None:
            assert doc["outcome"] == "invalid"
            assert doc["validation"]["problems"][0]["topic"] == "metadata"
        return
    messages = list(BASE)
    i = rng.randrange(len(messages))
    topic, t, original = messages[i]
    mutated = mutate_message(rng, original)
    messages[i] = (topic, t, mutated)
    write_crafted(path, messages)
    valid = not isinstance(mutated, bytes) and oracle_valid(topic, mutated)
    code, doc, _ = review(capsys, path)
    if valid:
        assert code == 0 and doc["validation"]["valid"], doc["validation"]
        return
    assert code == 2 and doc["outcome"] == "invalid"
    (problem,) = doc["validation"]["problems"]
    assert (problem["topic"], problem["t"]) == (topic, pytest.approx(t))
    code, doc, _ = review(capsys, path, "--lenient")
    assert code == 0 and doc["outcome"] != "invalid"
    assert doc["validation"]["skipped_messages"] == {topic: 1}
    assert doc["log"]["message_counts"][topic] == sum(m[0] == topic for m in BASE)


# -- one test per case found by the probe ----------------------------------------------------


def _with(topic: str, index: int, **fields) -> list:
    """BASE with the index-th message of ``topic`` changed."""
    out, seen = [], 0
    for tp, t, m in BASE:
        if tp == topic:
            if seen == index:
                m = {**m, **fields}
            seen += 1
        out.append((tp, t, m))
    return out


def _invalid(capsys, path: Path, topic: str, field: str, match: str) -> dict:
    code, doc, err = review(capsys, path)
    assert code == 2 and doc["outcome"] == "invalid", doc
    assert f"error: {path} is invalid" in err
    (p,) = doc["validation"]["problems"]
    assert (p["topic"], p["field"]) == (topic, field)
    assert match in p["message"], p["message"]
    return doc


def test_string_position_is_invalid_not_a_traceback(capsys, tmp_path):
    path = write_crafted(tmp_path / "s.mcap", _with("/cubix/state", 3, position="1,2,3"))
    doc = _invalid(capsys, path, "/cubix/state", "position", "expected array")
    assert doc["validation"]["problems"][0]["t"] == pytest.approx(0.15)
    assert main(["review", str(path)]) == 2
    out = capsys.readouterr().out
    assert "/cubix/state at t=0.150000 s, field position: expected array" in out


def test_null_position_is_invalid_but_null_coordinates_are_nan(capsys, tmp_path):
    path = write_crafted(tmp_path / "n.mcap", _with("/cubix/state", 2, position=None))
    _invalid(capsys, path, "/cubix/state", "position", "expected array, got None")
    posed = ("/cubix/state", "/cubix/reference")
    nan = [(tp, t, {**m, "position": [None] * 3} if tp in posed else m) for tp, t, m in BASE]
    nan = [m for m in nan if m[0] != "/sim/truth"]
    code, doc, _ = review(capsys, write_crafted(tmp_path / "nan.mcap", nan))
    assert code == 0 and doc["validation"]["valid"] and doc["tracking"]["rms"]["x"] is None


def test_100k_deep_array_in_a_message_is_a_clean_problem(capsys, tmp_path):
    messages = list(BASE)
    topic, t, m = messages[5]
    messages[5] = (topic, t, orjson.dumps(m)[:-1] + b',"x":' + b"[" * DEEP + b"]" * DEEP + b"}")
    path = write_crafted(tmp_path / "deep.mcap", messages)
    _invalid(capsys, path, topic, "<message>", "nested more than 64 levels")


def test_100k_deep_metadata_and_schema_are_clean_errors(capsys, tmp_path):
    raw = encode_metadata(_meta())
    raw["robot"] = "[" * DEEP + "]" * DEEP
    code, doc, err = review(capsys, write_crafted(tmp_path / "m.mcap", BASE, raw_metadata=raw))
    assert code == 2 and doc is None and "nested more than 64 levels" in err
    deep = b'{"items":' * 5000 + b"{}" + b"}" * 5000
    path = write_crafted(tmp_path / "s.mcap", BASE, schemas={"/cubix/wrench": deep})
    _invalid(capsys, path, "/cubix/wrench", "<schema>", "nested more than 64 levels")


def test_unknown_step_status_is_not_all_steps_succeeded(capsys, tmp_path):
    path = write_crafted(tmp_path / "e.mcap", _with("/mission/step", 1, status="exploded"))
    doc = _invalid(capsys, path, "/mission/step", "status", "'exploded' is not one of")
    assert "all steps succeeded" not in json.dumps(doc)
    code, doc, _ = review(capsys, path, "--lenient")
    assert code == 0 and doc["validation"]["lenient"] is True
    assert doc["outcome"] == "stopped"  # the step's end was left out: it never finished
    assert doc["validation"]["skipped_messages"] == {"/mission/step": 1}


def test_one_element_position_is_invalid(capsys, tmp_path):
    path = write_crafted(tmp_path / "p.mcap", _with("/cubix/reference", 0, position=[0.5]))
    _invalid(capsys, path, "/cubix/reference", "position", "has 1 items, fewer than the 3")


def test_metadata_without_robot_is_invalid(capsys, tmp_path):
    raw = encode_metadata(_meta())
    del raw["robot"]
    path = write_crafted(tmp_path / "r.mcap", BASE, raw_metadata=raw)
    _invalid(capsys, path, "metadata", "robot", "required field is missing")
    code, doc, err = review(capsys, path, "--lenient")
    assert code == 0 and doc["outcome"] == "succeeded" and "is invalid" in err


def test_log_without_its_last_byte_is_truncated(capsys, tmp_path, base_log):
    cut = tmp_path / "cut1.mcap"
    cut.write_bytes(base_log.read_bytes()[:-1])
    assert LogReader(cut).truncated is True
    code, doc, _ = review(capsys, cut)
    assert code == 0 and doc["log"]["truncated"] is True and doc["outcome"] == "truncated"
    assert "closing records" in doc["log"]["recovery_note"]
    assert doc["log"]["message_counts"] == LogReader(base_log).message_counts()


def test_permissive_schema_in_the_log_does_not_let_bad_messages_through(capsys, tmp_path):
    messages = _with("/cubix/state", 0, position="nowhere")
    schemas = {"/cubix/state": b'{"type": "object"}'}
    path = write_crafted(tmp_path / "p.mcap", messages, schemas=schemas)
    _invalid(capsys, path, "/cubix/state", "position", "cubix-mission's schema")


def test_schema_with_unsupported_keywords_is_refused(capsys, tmp_path):
    schemas = {"/cubix/wrench": b'{"type": "object", "$ref": "http://example.com/s.json"}'}
    path = write_crafted(tmp_path / "r.mcap", BASE, schemas=schemas)
    _invalid(capsys, path, "/cubix/wrench", "<schema>", "unsupported keyword '$ref'")


def test_tension_vectors_shorter_than_the_wires_are_invalid(capsys, tmp_path):
    path = write_crafted(tmp_path / "w.mcap", _with("/cubix/tension", 4, final=[1.0, 2.0]))
    _invalid(capsys, path, "/cubix/tension", "final", "has 2 items, but wires has 4")


def test_validator_agrees_with_jsonschema_on_the_base_messages():
    from cubix_mission.schemas.validation import compile_schema

    for topic, _, message in BASE:
        schema = topic_definition(topic).schema
        assert compile_schema(schema).errors(message) == []
        broken = {**message, "t": "soon"}
        assert compile_schema(schema).errors(broken) and not oracle_valid(topic, broken)
    assert np.isfinite(len(BASE))
