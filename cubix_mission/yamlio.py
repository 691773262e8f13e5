"""YAML loading that remembers where every value came from.

Robot descriptions and missions are read through :func:`load_yaml`, which
returns plain Python data plus the line of each field path, and through
:class:`Reader`, which pulls typed, range-checked fields out of that data and
collects *every* problem as a :class:`Problem` naming file, line and field path
(``steps[3].move.duration``). Unknown keys are problems, never silently ignored.

Safety: aliases and merge keys are refused (no alias bombs), nesting depth and
file size are bounded, and non-finite numbers are refused where a number is
expected.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cubix_mission.errors import MissionError

__all__ = ["Problem", "ProblemList", "YamlDocument", "load_yaml", "Reader", "format_path"]

MAX_FILE_BYTES = 2_000_000
MAX_DEPTH = 40


@dataclass(frozen=True)
class Problem:
    """One diagnostic: where (file, line, field path) and what."""

    file: str
    line: int | None
    path: str
    message: str

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line else self.file
        return f"{where}: {self.path or '<document>'}: {self.message}"


@dataclass
class ProblemList:
    """Collects problems; :meth:`raise_if_any` turns them into one exception."""

    items: list[Problem] = field(default_factory=list)

    def add(self, problem: Problem) -> None:
        self.items.append(problem)

    def __bool__(self) -> bool:
        return bool(self.items)

    def raise_if_any(self, exc_type: type[Exception] = MissionError) -> None:
        if self.items:
            text = "\n".join(str(p) for p in self.items)
            err = exc_type(f"{len(self.items)} problem(s):\n{text}")
            err.problems = list(self.items)  # type: ignore[attr-defined]
            raise err


def format_path(parts: Sequence[str | int]) -> str:
    """``("steps", 3, "move", "duration")`` -> ``steps[3].move.duration``."""
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + p
    return out


class _NoAliasLoader(yaml.SafeLoader):
    """Safe loader that refuses aliases (and so merge keys and alias bombs)."""

    def compose_node(self, parent, index):  # type: ignore[override]
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.MarkedYAMLError(
                "while composing", None, "aliases (*name) are not allowed", event.start_mark
            )
        return super().compose_node(parent, index)


@dataclass
class YamlDocument:
    """Parsed YAML: the data and the 1-based line of each field path."""

    data: Any
    lines: dict[tuple, int]
    file: str

    def line_of(self, path: tuple) -> int | None:
        """Line of ``path``, or of its nearest ancestor that has one."""
        while True:
            if path in self.lines:
                return self.lines[path]
            if not path:
                return None
            path = path[:-1]


def _construct(node: yaml.Node, path: tuple, lines: dict, depth: int, loader) -> Any:
    if depth > MAX_DEPTH:
        raise yaml.MarkedYAMLError(
            None, None, f"nesting deeper than {MAX_DEPTH} levels", node.start_mark
        )
    lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise yaml.MarkedYAMLError(
                    None, None, "mapping keys must be plain scalars", key_node.start_mark
                )
            key = loader.construct_object(key_node, deep=True)
            if not isinstance(key, str):
                key = str(key)
            if key in out:
                raise yaml.MarkedYAMLError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            out[key] = _construct(value_node, (*path, key), lines, depth + 1, loader)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [
            _construct(item, (*path, i), lines, depth + 1, loader)
            for i, item in enumerate(node.value)
        ]
    return loader.construct_object(node, deep=True)


def load_yaml(
    source: str | Path, *, text: str | None = None, exc_type: type[Exception] = MissionError
) -> YamlDocument:
    """Parse a YAML file (or ``text`` labelled ``source``) keeping line numbers.

    Raises:
        exc_type: on a missing/oversized file or a YAML syntax error, with
            ``file:line: message``.
    """
    name = str(source)
    if text is None:
        p = Path(source)
        try:
            size = p.stat().st_size
        except OSError as e:
            raise exc_type(f"{name}: cannot read file: {e.strerror or e}") from e
        if size > MAX_FILE_BYTES:
            raise exc_type(f"{name}: file is {size} bytes, larger than {MAX_FILE_BYTES}")
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise exc_type(f"{name}: cannot read file as UTF-8 text: {e}") from e
    elif len(text) > MAX_FILE_BYTES:
        raise exc_type(f"{name}: text is larger than {MAX_FILE_BYTES} bytes")
    lines: dict[tuple, int] = {}
    try:
        loader = _NoAliasLoader(text)
        try:
            node = loader.get_single_node()
            data = None if node is None else _construct(node, (), lines, 0, loader)
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line = f":{mark.line + 1}" if mark is not None else ""
        raise exc_type(f"{name}{line}: YAML error: {e.problem or e.context}") from e
    except yaml.YAMLError as e:
        raise exc_type(f"{name}: YAML error: {e}") from e
    except RecursionError as e:
        raise exc_type(f"{name}: YAML nesting too deep") from e
    return YamlDocument(data=data, lines=lines, file=name)


_MISSING = object()


class Reader:
    """Typed view of one mapping of a :class:`YamlDocument`, collecting problems.

    ``Reader(doc, problems).get("mass", float, positive=True)`` returns the value
    or ``None`` after recording a problem; call :meth:`finish` to report keys that
    were present but never read (unknown keys).
    """

    def __init__(
        self,
        doc: YamlDocument,
        problems: ProblemList,
        path: tuple = (),
        data: Any = _MISSING,
    ) -> None:
        self.doc = doc
        self.problems = problems
        self.path = path
        self.data = doc.data if data is _MISSING else data
        self._seen: set[str] = set()
        if not isinstance(self.data, dict):
            self.error(f"expected a mapping, got {_kind(self.data)}")
            self.data = {}

    # -- diagnostics -------------------------------------------------------
    def error(self, message: str, key: str | int | None = None) -> None:
        path = self.path if key is None else (*self.path, key)
        self.problems.add(
            Problem(self.doc.file, self.doc.line_of(path), format_path(path), message)
        )

    def has(self, key: str) -> bool:
        return key in self.data

    def finish(self) -> None:
        """Record every key that was not read as unknown."""
        known = sorted(self._seen)
        for key in self.data:
            if key not in self._seen:
                hint = f"; known keys here: {', '.join(known)}" if known else ""
                self.error(f"unknown key {key!r}{hint}", key)

    # -- typed getters -----------------------------------------------------
    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self._seen.add(key)
        if key not in self.data:
            if default is _MISSING:
                self.error(f"missing required field {key!r}")
                return None
            return default
        return self.data[key]

    def section(self, key: str, required: bool = True) -> Reader | None:
        self._seen.add(key)
        if key not in self.data:
            if required:
                self.error(f"missing required section {key!r}")
            return None
        return Reader(self.doc, self.problems, (*self.path, key), self.data[key])

    def items(self, key: str, required: bool = True) -> list[tuple[tuple, Any]]:
        """The elements of a list field as ``(path, value)`` pairs."""
        value = self.raw(key, _MISSING if required else [])
        if value is None:
            return []
        if not isinstance(value, list):
            self.error(f"expected a list, got {_kind(value)}", key)
            return []
        return [((*self.path, key, i), v) for i, v in enumerate(value)]

    def sub(self, path: tuple, data: Any) -> Reader:
        return Reader(self.doc, self.problems, path, data)

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        integer: bool = False,
        unit: str = "",
    ) -> Any:
        value = self.raw(key, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        return self.check_number(
            value, key, lo=lo, hi=hi, lo_open=lo_open, integer=integer, unit=unit
        )

    def check_number(self, value, key, *, lo=None, hi=None, lo_open=False, integer=False, unit=""):
        u = f" {unit}" if unit else ""
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.error(f"expected a number{u}, got {_kind(value)} {value!r}", key)
            return None
        if integer and not isinstance(value, int):
            self.error(f"expected a whole number, got {value!r}", key)
            return None
        if not math.isfinite(value):
            self.error(f"expected a finite number{u}, got {value!r}", key)
            return None
        if lo is not None and (value <= lo if lo_open else value < lo):
            op = ">" if lo_open else ">="
            self.error(f"must be {op} {lo}{u}, got {value!r}", key)
            return None
        if hi is not None and value > hi:
            self.error(f"must be <= {hi}{u}, got {value!r}", key)
            return None
        return int(value) if integer else float(value)

    def vector(self, key: str, size: int, default: Any = _MISSING, *, unit: str = "") -> Any:
        value = self.raw(key, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        return self.check_vector(value, key, size, unit=unit)

    def check_vector(self, value, key, size, *, unit=""):
        u = f" [{unit}]" if unit else ""
        if not isinstance(value, list) or len(value) != size:
            self.error(f"expected a list of {size} numbers{u}, got {value!r}", key)
            return None
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                self.error(f"expected {size} finite numbers{u}, got {value!r}", key)
                return None
            out.append(float(v))
        return out

    def string(self, key: str, default: Any = _MISSING, *, choices: Iterable[str] | None = None):
        value = self.raw(key, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        if not isinstance(value, str):
            self.error(f"expected a string, got {_kind(value)} {value!r}", key)
            return None
        if choices is not None:
            choices = list(choices)
            if value not in choices:
                self.error(f"must be one of {', '.join(choices)}; got {value!r}", key)
                return None
        return value

    def boolean(self, key: str, default: Any = _MISSING):
        value = self.raw(key, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        if not isinstance(value, bool):
            self.error(f"expected true or false, got {value!r}", key)
            return None
        return value

    def custom(self, key: str, convert: Callable[[Any], Any], default: Any = _MISSING):
        """Apply ``convert`` (which raises ``ValueError`` with a message) to a field."""
        value = self.raw(key, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        try:
            return convert(value)
        except (ValueError, TypeError) as e:
            self.error(str(e), key)
            return None


def _kind(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    return {dict: "a mapping", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), type(value).__name__
    )
