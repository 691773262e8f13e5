"""YAML loading that remembers where every value came from.

Robot descriptions and missions are read through :func:`load_yaml`, which
returns plain Python data plus the line of each field path, and through
:class:`Reader`, which pulls typed, range-checked fields out of that data and
collects *every* problem as a :class:`Problem` naming file, line and field path
(``steps[3].move.duration``). Unknown keys are problems, never silently ignored.

Safety: only regular files are read (a FIFO, a device such as ``/dev/zero`` or a
directory is refused before it is opened for reading, so nothing hangs or fills
memory), file size is bounded, aliases and merge keys are refused (no alias
bombs), nesting depth is bounded, integers too long to convert are refused at
their line, and every number must be finite and within its field's range (or
:data:`MAX_MAGNITUDE` where a field states no range).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cubix_mission.errors import MissionError
from cubix_mission.regular_file import read_regular_file

__all__ = [
    "Problem",
    "ProblemList",
    "YamlDocument",
    "load_yaml",
    "read_regular_file",
    "Reader",
    "format_path",
]

MAX_FILE_BYTES = 2_000_000
MAX_DEPTH = 40
#: bound of a number whose field states no range of its own: far beyond anything
#: physical, far below where float arithmetic overflows
MAX_MAGNITUDE = 1e9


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


class _NoAliasComposer(yaml.composer.Composer):
    """A composer that refuses aliases (and so merge keys and alias bombs) and
    nesting deeper than :data:`MAX_DEPTH`, at the line where it happens: the
    composer recurses once per level, and libyaml only bounds nesting from 0.2.6
    on, so without this bound a deep file ends in a RecursionError with no line."""

    _depth = 0

    def compose_node(self, parent, index):  # type: ignore[override]
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise yaml.MarkedYAMLError(
                "while composing", None, "aliases (*name) are not allowed", event.start_mark
            )
        if self._depth > MAX_DEPTH:
            raise yaml.MarkedYAMLError(
                "while composing", None, f"nesting deeper than {MAX_DEPTH} levels", event.start_mark
            )
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _NoAliasLoader(_NoAliasComposer, yaml.SafeLoader):
    """Safe loader that refuses aliases, all in Python (without libyaml)."""


try:
    from yaml._yaml import CParser as _CParser
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    _CParser = None

if _CParser is not None:

    class _FastNoAliasLoader(
        _NoAliasComposer, _CParser, yaml.constructor.SafeConstructor, yaml.resolver.Resolver
    ):
        """:class:`_NoAliasLoader` with libyaml's scanner and parser (3.5x faster on a
        mission file, the same nodes and lines): the composition stays in Python, so
        the alias and depth refusals hold whichever libyaml is installed."""

        def __init__(self, stream):
            _CParser.__init__(self, stream)
            yaml.constructor.SafeConstructor.__init__(self)
            yaml.resolver.Resolver.__init__(self)
            _NoAliasComposer.__init__(self)

    _LOADER = _FastNoAliasLoader
else:  # pragma: no cover
    _LOADER = _NoAliasLoader


@dataclass
class YamlDocument:
    """Parsed YAML: the data and the 1-based line of each field path."""

    data: Any
    lines: dict[tuple, int]
    file: str
    text: str = ""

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
            key = _scalar(key_node, loader, path)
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
    return _scalar(node, loader, path)


class _ValueError(Exception):
    """A scalar the YAML constructor cannot build, with its field path and line."""

    def __init__(self, path: tuple, line: int, message: str) -> None:
        super().__init__(message)
        self.path, self.line, self.message = path, line, message


def _scalar(node: yaml.Node, loader, path: tuple) -> Any:
    """A scalar's value; a value the constructor cannot build (an integer of more
    than 4300 digits, a date like 2024-13-45) is reported at its line and field."""
    try:
        return loader.construct_object(node, deep=True)
    except (ValueError, OverflowError) as e:
        text = str(getattr(node, "value", ""))
        shown = text if len(text) <= 40 else f"{text[:20]}... ({len(text)} characters)"
        why = (
            f"an integer of {len(text)} digits is too long to read (no field takes one)"
            if "integer string conversion" in str(e)
            else str(e)
        )
        raise _ValueError(path, node.start_mark.line + 1, f"cannot read {shown!r}: {why}") from e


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
        data = read_regular_file(source, MAX_FILE_BYTES, exc_type)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as e:
            raise exc_type(f"{name}: cannot read file as UTF-8 text: {e}") from e
    elif len(text) > MAX_FILE_BYTES:
        raise exc_type(f"{name}: text is larger than {MAX_FILE_BYTES} bytes")
    lines: dict[tuple, int] = {}
    try:
        loader = _LOADER(text)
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
    except _ValueError as e:
        raise exc_type(f"{name}:{e.line}: {format_path(e.path) or '<document>'}: {e}") from e
    except RecursionError as e:
        raise exc_type(f"{name}: YAML nesting too deep") from e
    return YamlDocument(data=data, lines=lines, file=name, text=text)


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
        """The value of ``key``; ``key: null`` counts as "not given" only where the
        field's default is None (optional), otherwise it is a problem at its line."""
        self._seen.add(key)
        if key not in self.data:
            if default is _MISSING:
                self.error(f"missing required field {key!r}")
                return None
            return default
        value = self.data[key]
        if value is None and default is not None:
            self.error("expected a value, got nothing (null)", key)
        return value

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
        """``value`` as a float (an int with ``integer``) within ``[lo, hi]`` [unit]
        (``(lo, hi]`` with ``lo_open``); an unstated bound is +-:data:`MAX_MAGNITUDE`."""
        u = f" {unit}" if unit else ""  # "must be <= 3600 s"
        what = f" [{unit}]" if unit else ""  # "expected a number [s]", as vectors say
        if isinstance(value, bool) or not isinstance(value, int | float):
            got = f"{_kind(value)} {_show(value)}{_hint(value)}"
            self.error(f"expected a number{what}, got {got}", key)
            return None
        if integer and not isinstance(value, int):
            self.error(f"expected a whole number, got {_show(value)}", key)
            return None
        if isinstance(value, float) and not math.isfinite(value):
            self.error(f"expected a finite number{what}, got {value!r}", key)
            return None
        lo_bound = -MAX_MAGNITUDE if lo is None else lo
        hi_bound = MAX_MAGNITUDE if hi is None else hi
        # compare as given (a 400-digit int does not convert to float, but compares)
        if value <= lo_bound if (lo_open and lo is not None) else value < lo_bound:
            op = ">" if lo_open and lo is not None else ">="
            self.error(f"must be {op} {_show(lo_bound)}{u}, got {_show(value)}", key)
            return None
        if value > hi_bound:
            self.error(f"must be <= {_show(hi_bound)}{u}, got {_show(value)}", key)
            return None
        return int(value) if integer else float(value)

    def vector(
        self,
        key: str,
        size: int,
        default: Any = _MISSING,
        *,
        unit: str = "",
        limit: float = MAX_MAGNITUDE,
        positive: bool = False,
    ) -> Any:
        """A list of ``size`` finite numbers, each within +-``limit`` [unit] (and
        > 0 with ``positive``)."""
        value = self.raw(key, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        return self.check_vector(value, key, size, unit=unit, limit=limit, positive=positive)

    def check_vector(self, value, key, size, *, unit="", limit=MAX_MAGNITUDE, positive=False):
        u = f" [{unit}]" if unit else ""
        if not isinstance(value, list) or len(value) != size:
            self.error(f"expected a list of {size} numbers{u}, got {_show(value)}", key)
            return None
        out = []
        for v in value:
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or (isinstance(v, float) and not math.isfinite(v))
            ):
                self.error(f"expected {size} finite numbers{u}, got {_show(value)}{_hint(v)}", key)
                return None
            if not -limit <= v <= limit:
                self.error(
                    f"each component must be within +-{_show(limit)}{u}, got {_show(value)}",
                    key,
                )
                return None
            if positive and v <= 0:
                self.error(f"each component must be > 0{u}, got {_show(value)}", key)
                return None
            out.append(float(v))
        return out

    def name(self, key: str, what: str, default: Any = _MISSING, *, max_length: int = 64):
        """A name used in file names and log topics: 1 to ``max_length`` letters,
        digits, ``_`` or ``-``."""
        value = self.string(key, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        if not value or not set(value) <= NAME_CHARACTERS:
            self.error(f"{what} must be letters, digits, '_' or '-', got {_show(value)}", key)
            return None
        if len(value) > max_length:
            self.error(
                f"{what} must be at most {max_length} characters (it names files and log "
                f"topics), got {len(value)}",
                key,
            )
            return None
        return value

    def string(self, key: str, default: Any = _MISSING, *, choices: Iterable[str] | None = None):
        value = self.raw(key, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        if not isinstance(value, str):
            self.error(f"expected a string, got {_kind(value)} {_show(value)}", key)
            return None
        if choices is not None:
            choices = list(choices)
            if value not in choices:
                self.error(f"must be one of {', '.join(choices)}; got {_show(value)}", key)
                return None
        return value

    def boolean(self, key: str, default: Any = _MISSING):
        value = self.raw(key, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        if not isinstance(value, bool):
            self.error(f"expected true or false, got {_show(value)}", key)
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


#: characters of a name (mission, environment item, drone)
NAME_CHARACTERS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")


def _show(value: Any) -> str:
    """``repr`` of a value for a message, shortened (a 400-digit integer, a long string)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        if value.bit_length() < 14000:  # str() refuses beyond 4300 digits
            return f"an integer of {len(str(abs(value)))} digits"
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    if isinstance(value, float) and value.is_integer() and abs(value) >= 1e6:
        return f"{value:g}"
    text = repr(value)
    return text if len(text) <= 80 else f"{text[:60]}... ({len(text)} characters)"


def _hint(value: Any) -> str:
    """Why a number-like string is a string: YAML 1.1 reads ``1e308`` as text."""
    if not isinstance(value, str):
        return ""
    try:
        number = float(value)
    except ValueError:
        return ""
    if "e" not in value.lower():
        return ""
    return f" (YAML reads an exponent without a '.' and a sign as text: write {number:.1e})"


def _kind(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    return {dict: "a mapping", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), type(value).__name__
    )
