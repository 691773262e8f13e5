"""MCAP run logs: :class:`RunLogger` writes one file per run, :class:`LogReader` reads it back.

Messages are JSON (``message_encoding="json"``) with JSON schemas
(``schema_encoding="jsonschema"``); the topics and their schemas are the
contract of :mod:`cubix_mission.schemas` and ``docs/log-topics.md``. Log time
and publish time of a message are its run time ``t`` in nanoseconds.

The file is written by foxglove-sdk's MCAP writer (Rust, ``mcap`` crate): framing,
indexes and compression cost about 5 us per message against 10.5 us for the
pure-Python ``mcap`` writer (measured on a ``frame_8wire`` log, 18,884 messages of
950 bytes, docs/performance.md); chunks are zstd level 1, which here is also
smaller than level 3. The ``mcap`` package reads the logs (:mod:`.log_reader`).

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
import io
import json
import os
import re
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from foxglove import Channel, Context, Schema, open_mcap
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from cubix_mission.errors import LogError
from cubix_mission.log_reader import ChannelInfo, LogReader
from cubix_mission.schemas import TopicDefinition, schema_problem, topic_definition
from cubix_mission.schemas.encoding import (
    LOG_FORMAT_VERSION,
    METADATA_NAME,
    encode_message,
    encode_metadata,
    log_time_ns,
    run_metadata,
)

__all__ = [
    "LOG_FORMAT_VERSION",
    "METADATA_NAME",
    "RunLogger",
    "LogReader",
    "ChannelInfo",
    "Decimator",
    "default_log_path",
    "run_metadata",
    "encode_message",
]

_COMPRESSION = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}
#: zstd level of the chunks: level 1 compresses a run's JSON a little better than the
#: default 3 and in about half the time (docs/performance.md)
_ZSTD_LEVEL = 1


class _FileSink(io.RawIOBase):
    """The log file as the Rust writer sees it: the first error of a write is kept, so
    :class:`RunLogger` can raise it (the writer itself only reports it to its log)."""

    def __init__(self, stream):
        super().__init__()
        self.stream = stream
        self.error: OSError | None = None

    def write(self, data) -> int:
        try:
            return self.stream.write(data)
        except OSError as e:
            self.error = self.error or e
            raise

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.stream.seek(offset, whence)

    def tell(self) -> int:
        return self.stream.tell()

    def flush(self) -> None:
        try:
            self.stream.flush()
        except OSError as e:
            self.error = self.error or e
            raise

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True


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
        self._sink: _FileSink | None = None
        self._writer = None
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
        compression = _COMPRESSION[self.compression]
        options = MCAPWriteOptions(
            compression=compression,
            compression_level=_ZSTD_LEVEL if compression is MCAPCompression.Zstd else 0,
            compression_threads=0,  # compress in the writing thread: no helper threads
            chunk_size=self.chunk_size,
            profile="",
        )
        self._sink = _FileSink(self._stream)
        self._context = Context()  # this log's channels only (not the live view's)
        try:
            self._writer = open_mcap(self._sink, context=self._context, writer_options=options)
            self._writer.write_metadata(METADATA_NAME, encoded)
        except RuntimeError as e:
            self._stream.close()
            raise LogError(f"cannot write log {self.path}: {self._sink.error or e}") from e
        self._channels: dict[str, Channel] = {}
        self._logs: dict[str, Callable[[bytes, int, None], None]] = {}
        self._definitions: dict[str, TopicDefinition] = {}
        self._flush_at_once: set[str] = set()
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
                try:
                    self._writer.close()
                except RuntimeError as e:
                    raise LogError(f"cannot finish log {self.path}: {self._sink.error or e}") from e
                os.fsync(self._stream.fileno())
            finally:
                for channel in self._channels.values():
                    channel.close()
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
        self.write_encoded(topic, t, encode_message(message))

    def write_encoded(self, topic: str, t: float, data: bytes) -> None:
        """Log a message already encoded by :func:`encode_message` on ``topic`` at run time
        ``t`` [s] (one encoding shared with another sink: :class:`cubix_mission.live.LiveLogger`).

        Raises:
            LogError: as :meth:`write`.
        """
        ns = log_time_ns(t)
        with self._lock:
            self._check_writable()
            log = self._logs.get(topic) or self._register(topic)
            if self.validate:
                self._check(topic, t, data)
            log(data, ns, None)
            self._apply_flush_policy(t, topic in self._flush_at_once)

    def _check_writable(self) -> None:
        """Raise :class:`LogError` when the log is not open or its file failed (under
        the lock)."""
        if self._writer is None:
            raise LogError(f"log {self.path} is not open (use open() or a with block)")
        if self._sink.error is not None:
            raise LogError(f"cannot write log {self.path}: {self._sink.error}")

    def write_many(self, t: float, messages: Iterable[tuple[str, Mapping[str, Any]]]) -> None:
        """Log several messages at run time ``t`` [s], in order: the same file content as
        one :meth:`write` each, with one lock, one clock reading and one check of the flush
        policy for all of them (the telemetry's control topics, 100 times a second).

        A :meth:`write` replaced in a subclass or on the class (a test's hook) is called
        for each message instead, so it sees every message.

        Raises:
            LogError: as :meth:`write` (the messages before the bad one are written).
        """
        if type(self).write is not _PLAIN_WRITE:
            for topic, message in messages:
                self.write(topic, t, message)
            return
        ns = log_time_ns(t)
        with self._lock:
            self._check_writable()
            logs, at_once, encode = self._logs, False, encode_message
            for topic, message in messages:
                data = encode(message)
                log = logs.get(topic) or self._register(topic)
                if self.validate:
                    self._check(topic, t, data)
                log(data, ns, None)
                at_once = at_once or topic in self._flush_at_once
            self._apply_flush_policy(t, at_once)

    def _apply_flush_policy(self, t: float, at_once: bool) -> None:
        """Close the open chunk when it holds ``flush_period`` of run or wall time, or
        ``at_once``; start a background fsync at most once per ``flush_period`` of wall
        time (called with the lock held, after a write)."""
        now = time.monotonic()
        if (
            t - self._flush_t >= self.flush_period
            or now - self._flush_wall >= self.flush_period
            or at_once
        ):
            self._flush_t, self._flush_wall = t, now
            self._flush_writer()
            job = self._fsync_job
            if now - self._fsync_wall >= self.flush_period and (job is None or job.done()):
                self._fsync_wall = now  # in the background: write never waits for the disk
                self._fsync_job = self._fsyncer.submit(os.fsync, self._stream.fileno())

    def flush(self) -> None:
        """Hand everything written so far to the file and sync it."""
        with self._lock:
            if self._writer is not None:
                self._sync()

    def _flush_writer(self) -> None:
        """Close the open chunk and hand it to the file (LogError when the file refuses)."""
        try:
            self._writer.flush()
        except RuntimeError as e:
            raise LogError(f"cannot write log {self.path}: {self._sink.error or e}") from e
        if self._sink.error is not None:
            raise LogError(f"cannot write log {self.path}: {self._sink.error}")

    def _sync(self) -> None:
        self._flush_writer()
        os.fsync(self._stream.fileno())

    def _register(self, topic: str) -> Callable[[bytes, int, None], None]:
        """Create the channel of ``topic``; returns its ``log(data, log_time, sink_id)``."""
        definition = self._extra.get(topic) or topic_definition(topic)
        if definition is None:
            raise LogError(
                f"unknown log topic {topic!r}: not a project topic (docs/log-topics.md); "
                "register it first with register_topic(topic, schema_name, schema)"
            )
        data = json.dumps(definition.schema, separators=(",", ":")).encode()
        schema = Schema(name=definition.schema_name, encoding="jsonschema", data=data)
        channel = Channel(topic, schema=schema, message_encoding="json", context=self._context)
        self._channels[topic] = channel
        # the Rust channel's log, without the Python wrapper's per-call type checks
        # (``Channel.log`` of bytes calls exactly this: same record, same log time)
        self._logs[topic] = channel.base.log
        if definition.flush_at_once:
            self._flush_at_once.add(topic)
        self._definitions[topic] = definition
        return self._logs[topic]

    def _check(self, topic: str, t: float, data: bytes) -> None:
        definition = self._definitions[topic]
        problem = schema_problem(definition, json.loads(data))
        if problem is not None:
            raise LogError(f"{topic} at t={t}: {problem}")


#: :meth:`RunLogger.write` as defined here (``write_many`` defers to any other)
_PLAIN_WRITE = RunLogger.write
