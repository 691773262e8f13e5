"""YAML loading that remembers where every value came from.

Robot descriptions and missions are read through :func:`load_yaml` (in
:mod:`cubix_mission.yaml_loader`, re-exported here), which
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
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from cubix_mission.errors import MissionError
from cubix_mission.regular_file import read_regular_file
from cubix_mission.yaml_loader import (
    MAX_DEPTH,
    MAX_FILE_BYTES,
    YamlDocument,
    format_path,
    load_yaml,
)

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "Problem",
    "ProblemList",
    "YamlDocument",
    "load_yaml",
    "read_regular_file",
    "Reader",
    "format_path",
]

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
