"""The fast half of :mod:`cubix_mission.schemas.validation`: a compiled schema as a
plain ``bool`` check that stops at the first violation and builds no field paths or
messages. :class:`~cubix_mission.schemas.validation.Validator` runs it first and the
reporting check only for a value it refuses, so a valid message (nearly all of a
log) costs a fraction of the full check (the figures: docs/reviewing-runs.md). Its
rules are the reporting check's, keyword by keyword
(``tests/cubix_mission/test_fast_check.py`` holds them to it); schemas reach it
already checked by the reporting compiler, so it does not check them again.

Also the primitives both halves share: the JSON types, JSON equality, the annotations.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

__all__ = ["compile_valid", "plain_types"]

_ANNOTATIONS = frozenset(
    {
        "$schema",
        "$id",
        "$comment",
        "title",
        "description",
        "default",
        "examples",
        "deprecated",
        "readOnly",
        "writeOnly",
        "contentEncoding",
        "contentMediaType",
        "format",  # an annotation in draft 2020-12 unless a vocabulary asserts it
    }
)
_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
    # the log stores NaN and infinities as null (the validation module's docstring)
    "number": lambda v: v is None or (isinstance(v, int | float) and not isinstance(v, bool)),
    "integer": lambda v: (
        isinstance(v, int) and not isinstance(v, bool) or isinstance(v, float) and v.is_integer()
    ),
}


def _json_equal(a: Any, b: Any) -> bool:
    """JSON equality: booleans are not numbers, 1 == 1.0, containers element-wise."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_json_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_json_equal(a[k], b[k]) for k in a)
    if isinstance(a, int | float) and isinstance(b, int | float):
        return a == b
    return type(a) is type(b) and a == b


Valid = Callable[[Any], bool]


def _always(value: Any) -> bool:
    return True


def _never(value: Any) -> bool:
    return False


#: Python types of parsed JSON that pass each type by their type alone (other values
#: take the type's test: an int subclass, a float for "integer")
_TYPE_SETS = {
    "object": {dict},
    "array": {list},
    "string": {str},
    "boolean": {bool},
    "null": {type(None)},
    "number": {int, float, type(None)},
    "integer": {int},
}


def compile_valid(schema: Any) -> Valid:
    if schema is True or schema == {}:
        return _always
    if schema is False:
        return _never
    checks = [_VALID[k](schema[k], schema) for k in _VALID if k in schema]
    checks = [c for c in checks if c is not None]
    if not checks:
        return _always
    if len(checks) == 1:
        return checks[0]
    if len(checks) == 2:
        first, second = checks
        general = lambda v: first(v) and second(v)  # noqa: E731
    else:
        general = lambda v: all(c(v) for c in checks)  # noqa: E731
    if schema.get("type") == "array" and set(schema) - _ANNOTATIONS <= _ARRAY_KEYWORDS:
        return _vector_valid(schema, general)
    return general


#: the keywords of a vector field (``{"type": "array", "items": ..., "minItems": n, ...}``)
_ARRAY_KEYWORDS = frozenset({"type", "items", "minItems", "maxItems"})


def _vector_valid(schema: dict, general: Valid) -> Valid:
    """A list against a vector schema in one call: its length, then its items by their
    types (a list of numbers, the usual case) or each item's check; any other value
    takes the keywords' checks one by one."""
    low = int(schema.get("minItems", 0))
    high = int(schema["maxItems"]) if "maxItems" in schema else math.inf
    items = schema.get("items", True)
    sub, types = compile_valid(items), plain_types(items)

    def valid(value: Any) -> bool:
        if type(value) is not list:
            return general(value)
        if not low <= len(value) <= high:
            return False
        if types is not None and types.issuperset(map(type, value)):
            return True
        return all(map(sub, value))

    return valid


def _type_set(names: Any) -> frozenset:
    """The Python types that pass ``type: names`` by their type alone."""
    names = [names] if isinstance(names, str) else names
    return frozenset().union(*(_TYPE_SETS[n] for n in names))


def plain_types(schema: Any) -> frozenset | None:
    """The types a schema of a ``type`` alone passes by type (None: another schema;
    also the reporting check's shortcut for a vector of numbers)."""
    if (
        not isinstance(schema, dict)
        or "type" not in schema
        or set(schema) - _ANNOTATIONS - {"type"}
    ):
        return None
    return _type_set(schema["type"])


def _type_valid(spec: Any, schema: dict) -> Valid:
    fast = _type_set(spec)
    tests = [_TYPES[n] for n in ([spec] if isinstance(spec, str) else spec)]
    return lambda v: type(v) in fast or any(t(v) for t in tests)


def _properties_valid(spec: dict, schema: dict) -> Valid:
    props = {k: compile_valid(s) for k, s in spec.items()}
    # fields a value's type alone passes skip their check (most fields of a message)
    by_type = {k: t for k, t in ((k, plain_types(s)) for k, s in spec.items()) if t is not None}
    required = schema.get("required", [])
    extra = schema.get("additionalProperties", True)
    extra_valid = None if extra is True or extra is False else compile_valid(extra)

    def valid(value: Any) -> bool:
        if not isinstance(value, dict):
            return True
        for key in required:
            if key not in value:
                return False
        for key, item in value.items():
            types = by_type.get(key)
            if types is not None and type(item) in types:
                continue
            sub = props.get(key)
            if sub is not None:
                if not sub(item):
                    return False
            elif extra is False or extra_valid is not None and not extra_valid(item):
                return False
        return True

    return valid


def _required_valid(spec: Any, schema: dict) -> Valid | None:
    if "properties" in schema:
        return None
    return _properties_valid({}, {"required": spec, "additionalProperties": True})


def _additional_valid(spec: Any, schema: dict) -> Valid | None:
    if "properties" in schema:
        return None
    return _properties_valid({}, {"additionalProperties": spec})


def _items_valid(spec: Any, schema: dict) -> Valid:
    sub, fast = compile_valid(spec), plain_types(spec)

    def valid(value: Any) -> bool:
        if not isinstance(value, list):
            return True
        if fast is not None and fast.issuperset(map(type, value)):
            return True
        return all(map(sub, value))

    return valid


def _min_items_valid(spec: Any, schema: dict) -> Valid:
    n = int(spec)
    return lambda v: not isinstance(v, list) or len(v) >= n


def _max_items_valid(spec: Any, schema: dict) -> Valid:
    n = int(spec)
    return lambda v: not isinstance(v, list) or len(v) <= n


def _minimum_valid(spec: Any, schema: dict) -> Valid:  # (NaN is within any bound)
    return lambda v: not (isinstance(v, int | float) and not isinstance(v, bool) and v < spec)


def _maximum_valid(spec: Any, schema: dict) -> Valid:
    return lambda v: not (isinstance(v, int | float) and not isinstance(v, bool) and v > spec)


def _enum_valid(spec: Any, schema: dict) -> Valid:
    return lambda v: any(_json_equal(v, c) for c in spec)


def _const_valid(spec: Any, schema: dict) -> Valid:
    return lambda v: _json_equal(v, spec)


def _one_of_valid(spec: Any, schema: dict) -> Valid:
    subs = [compile_valid(s) for s in spec]
    return lambda v: sum(1 for sub in subs if sub(v)) == 1


_VALID: dict[str, Callable[[Any, dict], Valid | None]] = {
    "type": _type_valid,
    "properties": _properties_valid,
    "required": _required_valid,
    "additionalProperties": _additional_valid,
    "items": _items_valid,
    "minItems": _min_items_valid,
    "maxItems": _max_items_valid,
    "minimum": _minimum_valid,
    "maximum": _maximum_valid,
    "enum": _enum_valid,
    "const": _const_valid,
    "oneOf": _one_of_valid,
}
