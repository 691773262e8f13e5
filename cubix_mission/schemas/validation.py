"""Checking what a log holds against JSON schemas, safe for hostile files.

The review validates every message it reads against the schema the log itself
carries (the MCAP schema record of its channel). A log may come from anywhere,
so this module avoids what a hostile file could turn against its reader:

- :func:`loads_json` parses JSON with a nesting limit (:data:`MAX_DEPTH`
  levels; a 100,000-deep array is a clean :class:`~cubix_mission.errors.LogError`,
  never a ``RecursionError``);
- :func:`compile_schema` accepts the vocabulary of the project's and
  Foxglove's schemas only (``type``, ``properties``, ``required``,
  ``additionalProperties``, ``items``, ``minItems``, ``maxItems``, ``enum``,
  ``const``, ``minimum``, ``maximum``, ``oneOf`` and annotations). Anything
  else (``$ref``, ``pattern``, ...) is refused: no remote references, no
  regular expressions a schema could use to stall the review.

Semantics are JSON Schema draft 2020-12 with one exception, the log's own
convention (``docs/log-topics.md``): a ``number`` may be ``null``, which is how
the writer stores NaN and infinities. The compiled validators are closures,
about 10x faster than ``jsonschema`` on the project's messages.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

from cubix_mission.errors import ConfigError, LogError
from cubix_mission.schemas.fast_check import (
    _ANNOTATIONS,
    _TYPES,
    _json_equal,
    compile_valid,
    plain_types,
)

try:  # the fast parser (a dependency); the standard library otherwise
    import orjson
except ImportError:  # pragma: no cover - depends on the environment
    orjson = None

__all__ = ["MAX_DEPTH", "Validator", "compile_schema", "loads_json", "json_depth", "field_path"]

#: Deepest nesting of arrays and objects accepted in a message, metadata value or schema.
MAX_DEPTH = 64
Path = tuple[str | int, ...]
Errors = list[tuple[Path, str]]
Check = Callable[[Any, Path, Errors], None]


def _reject_constant(name: str) -> Any:
    raise ConfigError(f"{name} is not JSON")


def json_depth(value: Any) -> int:
    """Nesting depth of plain JSON data (a scalar is 0), computed without recursion."""
    depth, stack = 0, [(value, 1)]
    while stack:
        item, level = stack.pop()
        children = item.values() if isinstance(item, dict) else item
        if isinstance(item, dict | list):
            depth = max(depth, level)
            stack.extend((c, level + 1) for c in children if isinstance(c, dict | list))
    return depth


def loads_json(data: bytes | str, what: str) -> Any:
    """Parse JSON text nested at most :data:`MAX_DEPTH` levels deep.

    Args:
        data: the JSON text.
        what: what it is, for the message (``"message on /cubix/state at t=1.0 s"``).

    Raises:
        LogError: not JSON (also NaN literals), or nested too deeply.
    """
    too_deep = LogError(
        f"{what} is nested more than {MAX_DEPTH} levels deep; no log written by "
        "cubix-mission is, so the file is damaged or hostile"
    )
    try:
        if orjson is not None:
            value = orjson.loads(data)
        else:  # pragma: no cover - depends on the environment
            value = json.loads(data, parse_constant=_reject_constant)
    except RecursionError:  # pragma: no cover - the standard library parser only
        raise too_deep from None
    except (ValueError, TypeError) as e:
        if "depth limit" in str(e):
            raise too_deep from None
        raise LogError(f"{what} is not valid JSON: {e}") from None
    brackets = data.count(b"[" if isinstance(data, bytes) else "[")
    brackets += data.count(b"{" if isinstance(data, bytes) else "{")
    if brackets > MAX_DEPTH and json_depth(value) > MAX_DEPTH:  # count: a cheap upper bound
        raise too_deep
    return value


def field_path(path: Path) -> str:
    """``("detections", 0, "pose")`` -> ``detections[0].pose``; the root is ``<message>``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "<message>"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class Validator:
    """A compiled JSON schema.

    Build it with :func:`compile_schema`; :meth:`errors` lists how a value breaks it.
    """

    def __init__(self, check: Check, valid: Callable[[Any], bool]):
        self._check = check
        self._valid = valid

    def is_valid(self, value: Any) -> bool:
        """Whether ``value`` meets the schema: :meth:`errors` is empty (a check that
        stops at the first violation and builds no paths or messages)."""
        return self._valid(value)

    def errors(self, value: Any) -> list[tuple[str, str]]:
        """``(field path, what is wrong)`` for every violation, in schema order."""
        if self._valid(value):
            return []  # the common case, decided by the fast check
        out: Errors = []
        self._check(value, (), out)
        return [(field_path(p), m) for p, m in out]


def compile_schema(schema: Any, name: str = "schema") -> Validator:
    """Compile a JSON schema in the supported vocabulary (module docstring).

    Raises:
        LogError: ``schema`` is not a schema, nests more than :data:`MAX_DEPTH`
            levels, or uses a keyword outside the supported vocabulary.
    """
    check = _compile(schema, name, "", 0)  # validates the schema itself first
    return Validator(check, compile_valid(schema))


def _fail(name: str, where: str, what: str) -> LogError:
    return LogError(f"{name}: {what} at {where or '<root>'}")


def _compile(schema: Any, name: str, where: str, depth: int) -> Check:
    if depth > MAX_DEPTH:
        raise _fail(name, where, f"nested more than {MAX_DEPTH} levels")
    if schema is True or schema == {}:
        return lambda v, p, out: None
    if schema is False:
        return lambda v, p, out: out.append((p, "no value is allowed here"))
    if not isinstance(schema, dict):
        raise _fail(name, where, f"a schema must be an object or a boolean, got {_short(schema)}")
    unknown = sorted(set(schema) - _ANNOTATIONS - _KEYWORDS.keys())
    if unknown:
        raise _fail(
            name,
            where,
            f"unsupported keyword {unknown[0]!r} (supported: {', '.join(sorted(_KEYWORDS))})",
        )
    checks = [
        _KEYWORDS[k](schema[k], schema, name, f"{where}/{k}", depth) for k in _ORDER if k in schema
    ]
    checks = [c for c in checks if c is not None]
    if not checks:
        return lambda v, p, out: None
    if len(checks) == 1:
        return checks[0]

    def check(value: Any, path: Path, out: Errors) -> None:
        for c in checks:
            n = len(out)
            c(value, path, out)
            if len(out) > n and c is checks[0] and "type" in schema:
                return  # a wrong type: the other keywords would only repeat it

    return check


def _type_check(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check:
    names = [spec] if isinstance(spec, str) else spec
    if not isinstance(names, list) or not names or any(n not in _TYPES for n in names):
        raise _fail(name, where, f"bad type {_short(spec)} (choices: {', '.join(_TYPES)})")
    tests = [_TYPES[n] for n in names]
    label = " or ".join(names)

    def check(value: Any, path: Path, out: Errors) -> None:
        if not any(t(value) for t in tests):
            out.append((path, f"expected {label}, got {_short(value)}"))

    return check


def _properties(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check:
    if not isinstance(spec, dict):
        raise _fail(name, where, "properties must be an object")
    props = {k: _compile(s, name, f"{where}/{k}", depth + 1) for k, s in spec.items()}
    required = schema.get("required", [])
    if not isinstance(required, list) or not all(isinstance(r, str) for r in required):
        raise _fail(name, where, "required must be a list of strings")
    extra = schema.get("additionalProperties", True)
    extra_check = None if extra is True else _compile(extra, name, f"{where}+", depth + 1)

    def check(value: Any, path: Path, out: Errors) -> None:
        if not isinstance(value, dict):
            return
        for key in required:
            if key not in value:
                out.append(((*path, key), "required field is missing"))
        for key, item in value.items():
            sub = props.get(key)
            if sub is not None:
                sub(item, (*path, key), out)
            elif extra is False:
                out.append(((*path, key), "field not in the schema"))
            elif extra_check is not None:
                extra_check(item, (*path, key), out)

    return check


def _required(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check | None:
    if "properties" in schema:
        return None  # checked together with the properties
    return _properties({}, {"required": spec, "additionalProperties": True}, name, where, depth)


def _additional(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check | None:
    if "properties" in schema:
        return None
    return _properties({}, {"additionalProperties": spec}, name, where, depth)


def _items(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check:
    sub = _compile(spec, name, where, depth + 1)
    fast = plain_types(spec)

    def check(value: Any, path: Path, out: Errors) -> None:
        if isinstance(value, list):
            if fast is not None and fast.issuperset(map(type, value)):
                return  # the common case: a vector of numbers
            for k, item in enumerate(value):
                sub(item, (*path, k), out)

    return check


def _count(limit: Any, name: str, where: str) -> int:
    if (
        isinstance(limit, bool)
        or not isinstance(limit, int | float)
        or not math.isfinite(limit)
        or limit < 0
    ):
        raise _fail(name, where, f"expected a count >= 0, got {_short(limit)}")
    return int(limit)


def _min_items(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check:
    n = _count(spec, name, where)

    def check(value: Any, path: Path, out: Errors) -> None:
        if isinstance(value, list) and len(value) < n:
            out.append((path, f"has {len(value)} items, fewer than the {n} required"))

    return check


def _max_items(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check:
    n = _count(spec, name, where)

    def check(value: Any, path: Path, out: Errors) -> None:
        if isinstance(value, list) and len(value) > n:
            out.append((path, f"has {len(value)} items, more than the {n} allowed"))

    return check


def _bound(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check:
    if isinstance(spec, bool) or not isinstance(spec, int | float) or not math.isfinite(spec):
        raise _fail(name, where, f"expected a finite number, got {_short(spec)}")
    low = where.endswith("minimum")

    def check(value: Any, path: Path, out: Errors) -> None:
        if isinstance(value, int | float) and not isinstance(value, bool):
            if low and value < spec:
                out.append((path, f"{_short(value)} is below the minimum {spec}"))
            elif not low and value > spec:
                out.append((path, f"{_short(value)} is above the maximum {spec}"))

    return check


def _enum(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check:
    choices = spec if where.endswith("enum") else [spec]
    if not isinstance(choices, list):
        raise _fail(name, where, "enum must be a list")
    label = ", ".join(_short(c) for c in choices)

    def check(value: Any, path: Path, out: Errors) -> None:
        if not any(_json_equal(value, c) for c in choices):
            out.append((path, f"{_short(value)} is not one of the choices {label}"))

    return check


def _one_of(spec: Any, schema: dict, name: str, where: str, depth: int) -> Check:
    if not isinstance(spec, list) or not spec:
        raise _fail(name, where, "oneOf must be a non-empty list")
    subs = [_compile(s, name, f"{where}/{k}", depth + 1) for k, s in enumerate(spec)]

    def check(value: Any, path: Path, out: Errors) -> None:
        matches = 0
        for sub in subs:
            errs: Errors = []
            sub(value, path, errs)
            matches += not errs
        if matches != 1:
            what = "none" if matches == 0 else f"{matches}"
            out.append((path, f"{_short(value)} matches {what} of the {len(subs)} oneOf choices"))

    return check


_KEYWORDS: dict[str, Callable[..., Check | None]] = {
    "type": _type_check,
    "properties": _properties,
    "required": _required,
    "additionalProperties": _additional,
    "items": _items,
    "minItems": _min_items,
    "maxItems": _max_items,
    "minimum": _bound,
    "maximum": _bound,
    "enum": _enum,
    "const": _enum,
    "oneOf": _one_of,
}
_ORDER = tuple(_KEYWORDS)
