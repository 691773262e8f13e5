"""MCAP run logs: :class:`RunLogger` writes one file per run, :class:`LogReader` reads it back.

Messages are JSON (``message_encoding="json"``) with JSON schemas
(``schema_encoding="jsonschema"``); the topics and their schemas are the
contract of :mod:`cubix_mission.schemas` and ``docs/log-topics.md``. Log time
and publish time of a message are its run time ``t`` in nanoseconds.

Crash safety: MCAP buffers messages in an open chunk that is lost if the process
dies. :class:`RunLogger` closes the chunk and hands it to the operating system
at least every ``flush_period`` seconds of run time *or* wall time, and at once
for ``/mission/step`` and ``/mission/fault``; a background thread calls
``os.fsync`` at most once per ``flush_period`` of wall time (against power
cuts). A ``kill -9`` therefore loses at most the last ``flush_period`` of
messages (measured in ``tests/cubix_mission/test_log.py``); :class:`LogReader`
recovers the rest of a file that has no footer.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import threading
import time
from collections.abc import Iterable, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from cubix_mission import __version__
from cubix_mission.errors import LogError
from cubix_mission.schemas import TopicDefinition, schema_problem, topic_definition
from cubix_mission.schemas.encoding import (
    LOG_FORMAT_VERSION,
    METADATA_NAME,
    encode_message,
    encode_metadata,
    log_time_ns,
    metadata_from_records,
    run_metadata,
)

__all__ = [
    "LOG_FORMAT_VERSION",
    "METADATA_NAME",
    "RunLogger",
    "LogReader",
    "Decimator",
    "default_log_path",
    "run_metadata",
    "encode_message",
]

_MAGIC = b"\x89MCAP0\r\n"
_COMPRESSION = {c.name.lower(): c for c in CompressionType}


def default_log_path(
    mission_name: str, directory: str | Path = "runs", *, now: _dt.datetime | None = None
) -> Path:
    """``<directory>/<mission>-<UTC YYYYmmddTHHMMSSZ>.mcap``, with ``-1``, ``-2``... if taken.

    Args:
        mission_name: mission name or mission file path (its stem is used).
        directory: where logs go (created by :meth:`RunLogger.open`, not here).
        now: the time stamp to use (default: now, UTC).
    """
    stem = Path(mission_name).name
    stem = re.sub(r"\.ya?ml$", "", stem)
    stem = re.sub(r"[^A-Za-z0-9_.\-]", "_", stem) or "run"
    now = now or _dt.datetime.now(_dt.UTC)
    stamp = now.astimezone(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path(directory) / f"{stem}-{stamp}"
    path, n = Path(f"{base}.mcap"), 0
    while path.exists():
        n += 1
        path = Path(f"{base}-{n}.mcap")
    return path


class Decimator:
    """Say when a topic is due at ``rate_hz``, so a caller skips building messages otherwise.

    ``due(t)`` is True for the first call and then once per period ``1 / rate_hz``
    of run time, keeping an even spacing when the caller's rate is a multiple.
    """

    def __init__(self, rate_hz: float):
        if not rate_hz > 0.0:
            raise LogError(f"Decimator rate_hz must be > 0 Hz, got {rate_hz!r}")
        self.period = 1.0 / rate_hz
        self._next = -np.inf

    def due(self, t: float) -> bool:
        """True if a message at run time ``t`` [s] should be logged."""
        if t < self._next - 1e-6 * self.period:
            return False
        self._next = max(self._next + self.period, t + self.period * (1.0 - 1e-6))
        return True


class RunLogger:
    """Writes one run's MCAP file.

    Not safe to share between processes; thread-safe (one lock per write).

    Args:
        path: file to create; it must not exist (logs are never overwritten).
        metadata: run metadata (see :func:`run_metadata`); nested values are
            stored as JSON strings.
        flush_period: the longest run time or wall time [s] a written message
            stays in memory before it reaches the file.
        chunk_size: MCAP chunk size limit [bytes].
        compression: ``"zstd"``, ``"lz4"`` or ``"none"``.
        validate: check every message against its JSON schema (slow; for tests).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: Mapping[str, Any],
        flush_period: float = 0.5,
        chunk_size: int = 512 * 1024,
        compression: str = "zstd",
        validate: bool = False,
    ):
        if not flush_period > 0.0:
            raise LogError(f"flush_period must be > 0 s, got {flush_period!r}")
        if compression not in _COMPRESSION:
            raise LogError(f"compression {compression!r} unknown (choices: zstd, lz4, none)")
        self.path = Path(path)
        self.metadata = dict(metadata)
        self.flush_period = float(flush_period)
        self.chunk_size = int(chunk_size)
        self.compression = compression
        self.validate = validate
        self._extra: dict[str, TopicDefinition] = {}
        self._lock = threading.Lock()
        self._stream = None
        self._writer: Writer | None = None
        self._closed = False

    # -- lifecycle ---------------------------------------------------------------------------

    def open(self) -> RunLogger:
        """Create the file, write the header and the metadata record (flushed and synced).

        Raises:
            LogError: the file exists, cannot be created, or the metadata is incomplete.
        """
        if self._writer is not None or self._closed:
            raise LogError(f"RunLogger for {self.path} was already opened")
        encoded = encode_metadata(self.metadata)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.path, "xb")  # noqa: SIM115 - closed in close()
        except FileExistsError as e:
            raise LogError(
                f"refusing to overwrite existing log {self.path}; pick a new path "
                "(default_log_path() adds a -1, -2 suffix)"
            ) from e
        except OSError as e:
            raise LogError(f"cannot create log {self.path}: {e}") from e
        self._writer = Writer(
            self._stream, chunk_size=self.chunk_size, compression=_COMPRESSION[self.compression]
        )
        self._writer.start(profile="", library=f"cubix-mission {__version__}")
        self._writer.add_metadata(METADATA_NAME, encoded)
        self._channels: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._definitions: dict[str, TopicDefinition] = {}
        self._flush_at_once: set[int] = set()
        self._flush_t = 0.0
        self._flush_wall = self._fsync_wall = time.monotonic()
        self._sync()
        self._fsyncer = ThreadPoolExecutor(1, thread_name_prefix="RunLogger-fsync")
        self._fsync_job: Future | None = None
        return self

    def close(self) -> None:
        """Write the summary and index and close the file. Safe to call twice."""
        with self._lock:
            if self._writer is None:
                self._closed = True
                return
            try:
                self._fsyncer.shutdown(wait=True)  # the file must outlive a running fsync
                self._writer.finish()
                self._sync()
            finally:
                self._stream.close()
                self._writer = None
                self._closed = True

    def __enter__(self) -> RunLogger:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writing -----------------------------------------------------------------------------

    def register_topic(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> None:
        """Allow a topic that is not in the project's topic definitions.

        Raises:
            LogError: the topic is a project topic or the schema is not an object schema.
        """
        if topic_definition(topic) is not None:
            raise LogError(f"topic {topic!r} is a project topic; its schema cannot be replaced")
        if not isinstance(schema, Mapping) or schema.get("type") != "object":
            raise LogError(f'schema for {topic!r} must be a JSON schema with "type": "object"')
        self._extra[topic] = TopicDefinition(topic, schema_name, dict(schema))

    def write(self, topic: str, t: float, message: Mapping[str, Any]) -> None:
        """Log ``message`` on ``topic`` at run time ``t`` [s].

        Raises:
            LogError: unknown topic, logger not open, bad ``t``, unserialisable message,
                or (with ``validate``) a message that does not match its schema.
        """
        ns = log_time_ns(t)
        data = encode_message(message)
        with self._lock:
            if self._writer is None:
                raise LogError(f"log {self.path} is not open (use open() or a with block)")
            channel = self._channels.get(topic)
            if channel is None:
                channel = self._register(topic)
            if self.validate:
                self._check(topic, t, message)
            seq = self._sequence[channel] = self._sequence[channel] + 1
            self._writer.add_message(channel, ns, data, ns, seq)
            now = time.monotonic()
            if (
                t - self._flush_t >= self.flush_period
                or now - self._flush_wall >= self.flush_period
                or channel in self._flush_at_once
            ):
                self._flush_t, self._flush_wall = t, now
                self._writer.flush()
                job = self._fsync_job
                if now - self._fsync_wall >= self.flush_period and (job is None or job.done()):
                    self._fsync_wall = now  # in the background: write never waits for the disk
                    self._fsync_job = self._fsyncer.submit(os.fsync, self._stream.fileno())

    def flush(self) -> None:
        """Hand everything written so far to the file and sync it."""
        with self._lock:
            if self._writer is not None:
                self._sync()

    def _sync(self) -> None:
        self._writer.flush()
        os.fsync(self._stream.fileno())

    def _register(self, topic: str) -> int:
        definition = self._extra.get(topic) or topic_definition(topic)
        if definition is None:
            raise LogError(
                f"unknown log topic {topic!r}: not a project topic (docs/log-topics.md); "
                "register it first with register_topic(topic, schema_name, schema)"
            )
        schema_id = self._schema_ids.get(definition.schema_name)
        if schema_id is None:
            data = json.dumps(definition.schema, separators=(",", ":")).encode()
            schema_id = self._writer.register_schema(definition.schema_name, "jsonschema", data)
            self._schema_ids[definition.schema_name] = schema_id
        channel = self._writer.register_channel(topic, "json", schema_id)
        self._channels[topic] = channel
        self._sequence[channel] = 0
        if definition.flush_at_once:
            self._flush_at_once.add(channel)
        self._definitions[topic] = definition
        return channel

    def _check(self, topic: str, t: float, message: Mapping[str, Any]) -> None:
        definition = self._definitions[topic]
        problem = schema_problem(definition, json.loads(encode_message(message)))
        if problem is not None:
            raise LogError(f"{topic} at t={t}: {problem}")


# -- reading -----------------------------------------------------------------------------------


@dataclass
class _Index:
    """What :class:`LogReader` learns when it opens a file."""

    metadata: dict[str, Any]
    topics: dict[str, int]  # topic -> message count
    truncated: bool
    last_time: float | None
    recovery_note: str = ""
    # Only for files without a usable summary: (log_time, topic, data), in log-time order.
    recovered: list[tuple[int, str, bytes]] = field(default_factory=list)


def _read_indexed(path: Path, f: Any) -> _Index | None:
    """Index of a complete file through its summary, or None if it has none."""
    f.seek(-len(_MAGIC), os.SEEK_END)
    if f.read(len(_MAGIC)) != _MAGIC:
        return None
    try:
        reader = SeekingReader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None
        records = list(reader.iter_metadata())
        library = reader.get_header().library
    except Exception:  # a torn footer fails in many ways; fall back to the stream reader
        return None
    stats = summary.statistics
    topics: dict[str, int] = {}
    for channel in summary.channels.values():
        count = stats.channel_message_counts.get(channel.id, 0)
        topics[channel.topic] = topics.get(channel.topic, 0) + count
    last = stats.message_end_time * 1e-9 if stats.message_count else None
    meta = metadata_from_records(path, records, library)
    return _Index(meta, topics, truncated=False, last_time=last)


def _read_stream(path: Path, f: Any) -> _Index:
    """Recover everything readable, record by record, from a file without summary."""
    f.seek(0)
    channels: dict[int, Channel] = {}
    records: list[Metadata] = []
    messages: list[tuple[int, str, bytes]] = []
    library, note, complete = "", "", False

    def take(record: Any) -> None:
        if isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message) and record.channel_id in channels:
            messages.append((record.log_time, channels[record.channel_id].topic, record.data))

    try:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                for inner in breakup_chunk(record, validate_crc=True):
                    take(inner)
            elif isinstance(record, Header):
                library = record.library
            elif isinstance(record, Metadata):
                records.append(record)
            elif isinstance(record, Footer):
                complete = True
            else:
                take(record)
    except Exception as e:  # the torn tail of a killed run fails in any decoder
        note = f"stopped at an unreadable record: {type(e).__name__} {e}".strip()
    meta = metadata_from_records(path, records, library, complete)
    messages.sort(key=lambda m: m[0])
    topics: dict[str, int] = {c.topic: 0 for c in channels.values()}
    for _, topic, _ in messages:
        topics[topic] += 1
    last = messages[-1][0] * 1e-9 if messages else None
    return _Index(meta, topics, not complete, last, note, messages)


class LogReader:
    """Reads a run log written by :class:`RunLogger`, also after a crash.

    The file is opened on first use (or by :meth:`open`); every method may raise
    :class:`~cubix_mission.errors.LogError` for a missing file, a file that is
    not MCAP, an MCAP file of another tool, or a newer log format.

    Attributes:
        path: the log file.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._index: _Index | None = None

    def open(self) -> LogReader:
        """Check the file and read its metadata and index (done once)."""
        if self._index is not None:
            return self
        if not self.path.is_file():
            what = "is a directory, not a log file" if self.path.is_dir() else "not found"
            raise LogError(f"log file {self.path} {what}")
        try:
            with open(self.path, "rb") as f:
                head = f.read(len(_MAGIC))
                if head != _MAGIC:
                    raise LogError(
                        f"{self.path} is not an MCAP file (starts with {head!r}, expected the "
                        "MCAP magic); run logs are the .mcap files written by cubix-mission run"
                    )
                self._index = _read_indexed(self.path, f) or _read_stream(self.path, f)
        except OSError as e:
            raise LogError(f"cannot read log {self.path}: {e}") from e
        return self

    @property
    def _idx(self) -> _Index:
        return self.open()._index  # type: ignore[return-value]

    @property
    def truncated(self) -> bool:
        """True if the file has no footer (the run was killed); its messages were recovered."""
        return self._idx.truncated

    @property
    def last_time(self) -> float | None:
        """Run time of the last readable message [s], None if there is none."""
        return self._idx.last_time

    @property
    def recovery_note(self) -> str:
        """Why the recovery of a truncated file stopped where it did (empty if complete)."""
        return self._idx.recovery_note

    def metadata(self) -> dict[str, Any]:
        """The run metadata with nested values decoded (see :func:`run_metadata`)."""
        return dict(self._idx.metadata)

    def topics(self) -> list[str]:
        """Topic names in the file, sorted."""
        return sorted(self._idx.topics)

    def message_counts(self) -> dict[str, int]:
        """Number of (readable) messages per topic."""
        return dict(self._idx.topics)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, float, dict]]:
        """Messages as ``(topic, t, message)`` in log-time order (file order for ties).

        Args:
            topics: only these topics (default: all).
        """
        idx = self._idx
        wanted = None if topics is None else set([topics] if isinstance(topics, str) else topics)
        if idx.truncated or idx.recovered:
            for ns, topic, data in idx.recovered:
                if wanted is None or topic in wanted:
                    yield topic, ns * 1e-9, self._decode(topic, ns, data)
            return
        with open(self.path, "rb") as f:
            reader = SeekingReader(f)
            for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=True):
                ns = message.log_time
                yield channel.topic, ns * 1e-9, self._decode(channel.topic, ns, message.data)

    def read_topic(self, topic: str) -> list[tuple[float, dict]]:
        """All messages of one topic as ``(t, message)``.

        A project topic that the run did not write gives an empty list.

        Raises:
            LogError: the topic is neither in the file nor a project topic (a typo).
        """
        if topic not in self._idx.topics:
            if topic_definition(topic) is not None:
                return []
            raise LogError(
                f"topic {topic!r} is not in {self.path} and is not a project topic "
                f"(topics in the file: {', '.join(self.topics()) or 'none'})"
            )
        return [(t, m) for _, t, m in self.messages([topic])]

    def _decode(self, topic: str, ns: int, data: bytes) -> dict:
        try:
            return json.loads(data)
        except ValueError as e:
            raise LogError(
                f"{self.path}: message on {topic} at t={ns * 1e-9:.9f} s is not valid JSON: {e}"
            ) from e
