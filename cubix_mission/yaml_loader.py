"""Loading YAML with the line of every value: :func:`load_yaml` and :class:`YamlDocument`.

The composer refuses aliases (and so merge keys and alias bombs) and nesting deeper
than :data:`MAX_DEPTH`; only regular files up to :data:`MAX_FILE_BYTES` are read;
scalars the constructor cannot build are reported at their line and field. Typed
fields are read from the result by :class:`cubix_mission.yamlio.Reader`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from cubix_mission.errors import MissionError
from cubix_mission.regular_file import read_regular_file

__all__ = ["MAX_DEPTH", "MAX_FILE_BYTES", "YamlDocument", "format_path", "load_yaml"]

MAX_FILE_BYTES = 2_000_000
MAX_DEPTH = 40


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
