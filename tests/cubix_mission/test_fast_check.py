"""The validator's fast check (cubix_mission.schemas.fast_check) against its reporting
check: for every schema the logs use and for one of each keyword, over values drawn
from the schema and then broken (types swapped, fields dropped or added, numbers out of
bounds or NaN, lists cut or grown), the fast check accepts exactly the values the
reporting check finds no error in."""

from __future__ import annotations

import math
import random
from typing import Any

import pytest

from cubix_mission.schemas import project_topics, topic_definition
from cubix_mission.schemas.validation import compile_schema

SCHEMAS = {
    topic: topic_definition(topic.replace("<name>", "d1")).schema for topic in project_topics()
}
KEYWORDS = {
    "oneOf": {"oneOf": [{"type": "integer"}, {"type": "number", "minimum": 0.5}]},
    "enum": {"enum": [1, "a", [True, None], {"k": 2.0}]},
    "const": {"const": {"x": [1, 2]}},
    "bounds": {"type": "number", "minimum": -1.0, "maximum": 2},
    "items": {"type": "array", "items": {"type": "string"}, "minItems": 1, "maxItems": 3},
    "extra schema": {
        "type": "object",
        "properties": {"a": {"type": "integer"}},
        "required": ["a"],
        "additionalProperties": {"type": "boolean"},
    },
    "closed": {"properties": {"a": True, "b": False}, "additionalProperties": False},
    "required alone": {"required": ["x", "y"]},
    "additional alone": {"additionalProperties": {"type": "null"}},
    "types": {"type": ["integer", "null", "array"]},
    "booleans": {"type": "object", "properties": {"yes": True, "no": False}},
}
SCALARS = [0, 1, -3, 2.0, 0.25, -1e9, math.nan, math.inf, None, True, False, "", "s", [], {}]


def draw(schema: Any, rng: random.Random, depth: int = 0) -> Any:
    """A value shaped by ``schema`` (often valid, not always: oneOf, enums, bounds)."""
    if not isinstance(schema, dict) or depth > 8:
        return rng.choice(SCALARS)
    if "const" in schema:
        return schema["const"]
    if "enum" in schema:
        return rng.choice(schema["enum"])
    if "oneOf" in schema:
        return draw(rng.choice(schema["oneOf"]), rng, depth + 1)
    kind = schema.get("type")
    kind = rng.choice(kind) if isinstance(kind, list) else kind
    if kind == "object" or "properties" in schema or "additionalProperties" in schema:
        props = schema.get("properties", {})
        out = {k: draw(s, rng, depth + 1) for k, s in props.items()}
        if not props:  # a few keys the other keywords judge
            out.update((f"k{i}", rng.choice([None, *SCALARS])) for i in range(rng.randint(0, 2)))
        return out
    if kind == "array":
        low = schema.get("minItems", 0)
        n = rng.randint(low, min(schema.get("maxItems", low + 4), low + 4))
        return [draw(schema.get("items", {}), rng, depth + 1) for _ in range(n)]
    if kind == "number":
        low, high = schema.get("minimum", -10.0), schema.get("maximum", 10.0)
        return rng.uniform(low, high)
    if kind == "integer":
        return rng.randint(int(schema.get("minimum", -5)), int(schema.get("maximum", 5)))
    if kind == "string":
        return rng.choice(["a", "ok", ""])
    if kind == "boolean":
        return rng.random() < 0.5
    if kind == "null":
        return None
    return rng.choice(SCALARS)


def mutate(value: Any, rng: random.Random) -> Any:
    """``value`` with one thing changed somewhere inside it."""
    if isinstance(value, dict) and value and rng.random() < 0.7:
        key = rng.choice(list(value))
        out = dict(value)
        roll = rng.random()
        if roll < 0.2:
            del out[key]
        elif roll < 0.3:
            out["unexpected"] = rng.choice(SCALARS)
        else:
            out[key] = mutate(out[key], rng)
        return out
    if isinstance(value, list) and value and rng.random() < 0.7:
        out = list(value)
        roll = rng.random()
        if roll < 0.2:
            out.pop()
        elif roll < 0.4:
            out.append(rng.choice(out + SCALARS))
        else:
            k = rng.randrange(len(out))
            out[k] = mutate(out[k], rng)
        return out
    if isinstance(value, int | float) and not isinstance(value, bool) and rng.random() < 0.5:
        whole = float(int(value)) if math.isfinite(value) else 3.0
        return rng.choice([value * -1e6, value + 1e9, math.nan, None, whole])
    return rng.choice(SCALARS)


@pytest.mark.parametrize("name", sorted(SCHEMAS) + sorted(KEYWORDS))
def test_the_fast_check_accepts_what_the_reporting_check_does(name):
    schema = SCHEMAS.get(name) or KEYWORDS[name]
    validator = compile_schema(schema, name)
    rng = random.Random(name)
    verdicts = {True: 0, False: 0}
    for _ in range(300):
        value = draw(schema, rng)
        for _ in range(rng.randint(0, 3)):
            value = mutate(value, rng)
        full: list = []
        validator._check(value, (), full)  # the reporting check alone
        fast = validator.is_valid(value)
        assert fast == (not full), (value, full)
        assert (validator.errors(value) == []) == fast
        verdicts[fast] += 1
    assert verdicts[True] > 20 and verdicts[False] > 20  # both kinds of value were tried
