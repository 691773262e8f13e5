"""How values are stored in the run log: compact JSON messages and the metadata record.

- :func:`encode_message`: compact JSON bytes; numpy arrays and scalars are
  converted; NaN and infinities, which JSON cannot hold (Foxglove would drop
  the message), become ``null``. It uses ``orjson`` when that is installed
  (about 10x faster on float-heavy messages, same bytes: both print the
  shortest round-trip form of a float) and the standard library's C encoder
  with ``separators=(",", ":")`` otherwise.
- The MCAP ``Metadata`` record named :data:`METADATA_NAME` holds the run
  metadata. MCAP metadata values are strings, so every non-string value is
  JSON-encoded and its key is listed in the extra key ``json_keys``; the reader
  decodes exactly those. :data:`LOG_FORMAT_VERSION` is stored with it.
"""

from __future__ import annotations

import datetime as _dt
import enum
import json
import operator
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Metadata

try:  # optional accelerator, see the module docstring
    import orjson
except ImportError:  # pragma: no cover - depends on the environment
    orjson = None

from cubix_mission import __version__
from cubix_mission.errors import LogError
from cubix_mission.schemas.validation import loads_json

__all__ = [
    "LOG_FORMAT_VERSION",
    "METADATA_NAME",
    "REQUIRED_METADATA",
    "encode_message",
    "encode_message_stdlib",
    "run_metadata",
    "encode_metadata",
    "decode_metadata",
    "metadata_from_records",
    "log_time_ns",
    "Fragment",
    "JsonTemplate",
    "encoded_floats",
]

#: Version of the log layout (topics, schemas, metadata); readers refuse newer logs.
LOG_FORMAT_VERSION = 1
#: Name of the MCAP metadata record that marks a cubix-mission log.
METADATA_NAME = "cubix_mission"
REQUIRED_METADATA = ("mission_file", "mission_text", "robot", "environment", "seed")
_RESERVED_METADATA = ("log_format_version", "json_keys")


def _plain(value: Any) -> Any:
    """``json`` fallback for numpy arrays and scalars and enums."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, enum.Enum):
        return value.value
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _finite(value: Any) -> Any:
    """Copy of ``value`` with non-finite floats replaced by None (JSON has no NaN)."""
    if isinstance(value, float | np.floating):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    return value


_ENCODER = json.JSONEncoder(
    separators=(",", ":"), allow_nan=False, check_circular=False, default=_plain
)


def encode_message_stdlib(message: Mapping[str, Any]) -> bytes:
    """:func:`encode_message` with the standard library only (the fallback)."""
    try:
        try:
            return _ENCODER.encode(message).encode()
        except ValueError:  # NaN or inf somewhere: rare, take the slow path
            return _ENCODER.encode(_finite(message)).encode()
    except TypeError as e:
        raise LogError(f"message is not JSON-serialisable: {e}") from e


if orjson is not None:
    _OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS

    def encode_message(message: Mapping[str, Any]) -> bytes:
        """Compact JSON bytes of a message; numpy values are converted, NaN/inf become null.

        Raises:
            LogError: a value is not JSON-serialisable.
        """
        try:
            return orjson.dumps(message, default=_plain, option=_OPTIONS)
        except TypeError as e:  # orjson.JSONEncodeError is a TypeError
            raise LogError(f"message is not JSON-serialisable: {e}") from e

else:  # pragma: no cover - depends on the environment
    encode_message = encode_message_stdlib

#: ``orjson.Fragment`` (pre-encoded JSON that :func:`encode_message` writes as it is), or
#: None without orjson (or with one older than fragments): then :class:`JsonTemplate`
#: is not available and callers build plain dicts
Fragment = getattr(orjson, "Fragment", None)
_SLOT = re.compile(rb'"\\u0001(\d+)\\u0001"')


class JsonTemplate:
    """The JSON bytes of messages of one shape, filled in instead of encoded: ``build``'s
    message is encoded once with a sentinel string as each of its ``slots`` values, and
    :meth:`fill` puts each value's own encoding where its sentinel was. The bytes are
    :func:`encode_message`'s of ``build(*values)`` when every slot is a whole JSON value
    (a number, a string, ...), not part of a string.

    Raises:
        LogError: orjson has no fragments, or a slot is not a whole value of the message.
    """

    def __init__(self, build: Callable[..., Any], slots: int) -> None:
        if Fragment is None:
            raise LogError("JsonTemplate needs orjson >= 3.9 (orjson.Fragment)")
        data = encode_message(build(*(f"\x01{k}\x01" for k in range(slots))))
        parts = _SLOT.split(data)
        literals, order = parts[0::2], [int(k) for k in parts[1::2]]
        if sorted(set(order)) != list(range(slots)) or b"\\u0001" in b"".join(literals):
            raise LogError("a JsonTemplate slot must be a whole JSON value of the message")
        self._format = b"%s".join(part.replace(b"%", b"%%") for part in literals)
        self._order = operator.itemgetter(*order) if len(order) > 1 else lambda v: (v[order[0]],)

    def fill(self, values: Sequence[bytes]) -> bytes:
        """The message's JSON with ``values[k]`` (encoded JSON values) in slot ``k``."""
        return self._format % self._order(values)


def encoded_floats(values: Sequence[float]) -> list[bytes]:
    """Each float's JSON as :func:`encode_message` writes it (NaN and infinities: null)."""
    return encode_message(list(values))[1:-1].split(b",") if values else []


def run_metadata(
    *,
    mission_file: str,
    mission_text: str,
    robot: Any,
    environment: Any,
    seed: int | None,
    command_line: list[str] | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """The metadata dict :class:`RunLogger` expects; ``robot``/``environment`` may be objects.

    Objects with a ``to_dict()`` method (:class:`~cubix_mission.robot.Robot`,
    :class:`~cubix_mission.environment.Environment`) are converted to plain data.
    """
    out = {
        "mission_file": str(mission_file),
        "mission_text": mission_text,
        "robot": robot.to_dict() if hasattr(robot, "to_dict") else robot,
        "environment": environment.to_dict() if hasattr(environment, "to_dict") else environment,
        "seed": seed,
    }
    if command_line is not None:
        out["command_line"] = list(command_line)
    out.update(extra)
    return out


def encode_metadata(metadata: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata values are strings: non-strings are JSON, their keys listed in json_keys."""
    missing = [k for k in REQUIRED_METADATA if k not in metadata]
    if missing:
        raise LogError(
            f"run metadata lacks {', '.join(missing)}; required keys: "
            f"{', '.join(REQUIRED_METADATA)} (build it with run_metadata())"
        )
    reserved = [k for k in _RESERVED_METADATA if k in metadata]
    if reserved:
        raise LogError(f"run metadata must not set reserved keys {reserved}")
    full: dict[str, Any] = {
        "software_version": __version__,
        "start_wall_time": _dt.datetime.now(_dt.UTC).isoformat(timespec="microseconds"),
        "command_line": list(sys.argv),
        **metadata,
        "log_format_version": LOG_FORMAT_VERSION,
    }
    out: dict[str, str] = {}
    json_keys = []
    for key, value in full.items():
        if isinstance(value, str):
            out[str(key)] = value
        else:
            out[str(key)] = json.dumps(_finite(value), default=_plain)
            json_keys.append(str(key))
    out["json_keys"] = json.dumps(json_keys)
    return out


def decode_metadata(raw: Mapping[str, str], path: Path) -> dict[str, Any]:
    """The metadata dict of a raw MCAP metadata record (JSON values decoded, depth-limited).

    Raises:
        LogError: a malformed record (no or bad ``json_keys``, a value that is not
            JSON or nested too deeply) or a newer log format.
    """
    where = f"{path}: {METADATA_NAME!r} metadata record"
    if "json_keys" not in raw:
        raise LogError(f"{where} is malformed: it has no json_keys entry")
    json_keys = loads_json(raw["json_keys"], f"{where}, key json_keys,")
    if not isinstance(json_keys, list) or not all(isinstance(k, str) for k in json_keys):
        raise LogError(f"{where} is malformed: json_keys is not a list of strings")
    json_keys = set(json_keys)
    out = {
        k: loads_json(v, f"{where}, key {k!r},") if k in json_keys else v
        for k, v in raw.items()
        if k != "json_keys"
    }
    version = out.get("log_format_version")
    if not isinstance(version, int):
        raise LogError(f"{path}: metadata has no integer log_format_version (got {version!r})")
    if version > LOG_FORMAT_VERSION:
        raise LogError(
            f"{path} has log format version {version}, newer than this cubix-mission "
            f"{__version__} understands (up to {LOG_FORMAT_VERSION}); upgrade cubix-mission"
        )
    return out


def log_time_ns(t: float) -> int:
    """MCAP log time [ns] of run time ``t`` [s], rounded to the nearest nanosecond.

    Raises:
        LogError: ``t`` is negative or NaN.
    """
    if not t >= 0.0:  # also rejects NaN
        raise LogError(f"run time t must be a finite number >= 0 s, got {t!r}")
    return int(t * 1e9 + 0.5)


def metadata_from_records(
    path: Path, records: Iterable[Metadata], library: str, complete: bool = True
) -> dict[str, Any]:
    """The decoded run metadata among MCAP ``Metadata`` records.

    Args:
        path: the file (for messages).
        records: its metadata records.
        library: the writer named in the file header.
        complete: False if the file ends early.

    Raises:
        LogError: no such record (another tool's file, or cut short), or a bad one.
    """
    for record in records:
        if record.name == METADATA_NAME:
            return decode_metadata(record.metadata, path)
    # our logs are written by foxglove-sdk's MCAP writer (cubix-mission's own before)
    if library.startswith(("cubix-mission", "foxglove-sdk")) and not complete:
        raise LogError(
            f"{path} was cut short before the end of its {METADATA_NAME!r} metadata record "
            "(the run died while opening its log); nothing is recoverable"
        )
    raise LogError(
        f"{path} is an MCAP file but not a cubix-mission log: it has no {METADATA_NAME!r} "
        f"metadata record (written by {library or 'an unknown tool'!r})"
    )
