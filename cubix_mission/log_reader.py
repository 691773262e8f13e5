"""Reading run logs back: :class:`LogReader`, also for files cut short by a crash.

A complete log is read through its summary and index (``SeekingReader``); a
file that does not end with a whole footer and closing magic (a killed run,
or a file cut by even one byte) is read record by record and everything
readable is recovered (``LogReader.truncated``). :mod:`cubix_mission.log`
re-exports :class:`LogReader`; the writer is :class:`cubix_mission.log.RunLogger`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from cubix_mission.errors import LogError
from cubix_mission.schemas import topic_definition
from cubix_mission.schemas.encoding import metadata_from_records
from cubix_mission.schemas.validation import loads_json

__all__ = ["LogReader", "ChannelInfo", "MCAP_MAGIC"]

#: The 8 bytes an MCAP file starts and ends with.
MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class ChannelInfo:
    """One MCAP channel of a log and the schema record it names, as stored in the file.

    Attributes:
        id: channel id.
        topic: topic name.
        message_encoding: ``"json"`` for every channel cubix-mission writes.
        schema_name: name of the schema record ("" if the channel names none).
        schema_encoding: ``"jsonschema"`` for every channel cubix-mission writes.
        schema_data: the schema record's bytes, None if the file lacks the record.
    """

    id: int
    topic: str
    message_encoding: str
    schema_name: str = ""
    schema_encoding: str = ""
    schema_data: bytes | None = None


def _channel_info(channel: Channel, schemas: Mapping[int, Schema]) -> ChannelInfo:
    schema = schemas.get(channel.schema_id)
    if schema is None:
        return ChannelInfo(channel.id, channel.topic, channel.message_encoding)
    return ChannelInfo(
        channel.id,
        channel.topic,
        channel.message_encoding,
        schema.name,
        schema.encoding,
        bytes(schema.data),
    )


@dataclass
class _Index:
    """What :class:`LogReader` learns when it opens a file."""

    metadata: dict[str, Any]
    topics: dict[str, int]  # topic -> message count
    truncated: bool
    last_time: float | None
    recovery_note: str = ""
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    # Only for files without a usable summary: (log_time, channel id, data), in log-time order.
    recovered: list[tuple[int, int, bytes]] = field(default_factory=list)


def _read_indexed(path: Path, f: Any) -> _Index | None:
    """Index of a complete file through its summary, or None if it has none."""
    f.seek(-len(MCAP_MAGIC), os.SEEK_END)
    if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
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
    channels = {c.id: _channel_info(c, summary.schemas) for c in summary.channels.values()}
    return _Index(meta, topics, truncated=False, last_time=last, channels=channels)


def _read_stream(path: Path, f: Any) -> _Index:
    """Recover everything readable, record by record, from a file without summary."""
    f.seek(0)
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    records: list[Metadata] = []
    messages: list[tuple[int, int, bytes]] = []
    library, note, footer = "", "", False

    def take(record: Any) -> None:
        if isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Message) and record.channel_id in channels:
            messages.append((record.log_time, record.channel_id, record.data))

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
                footer = True
            else:
                take(record)
    except Exception as e:  # the torn tail of a killed run fails in any decoder
        note = f"stopped at an unreadable record: {type(e).__name__} {e}".strip()
    # Complete means: the footer *and* the closing magic were read, and nothing failed
    # on the way; a file cut by a single byte loses part of its closing magic.
    complete = footer and not note
    if footer and note:
        note = f"the file ends inside its closing records ({note})"
    meta = metadata_from_records(path, records, library, complete)
    messages.sort(key=lambda m: m[0])
    info = {i: _channel_info(c, schemas) for i, c in channels.items()}
    topics: dict[str, int] = {c.topic: 0 for c in channels.values()}
    for _, channel_id, _ in messages:
        topics[info[channel_id].topic] += 1
    last = messages[-1][0] * 1e-9 if messages else None
    return _Index(meta, topics, not complete, last, note, info, messages)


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
                head = f.read(len(MCAP_MAGIC))
                if head != MCAP_MAGIC:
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
        """True if the file does not end with a whole footer and closing magic (the run was
        killed, or the file was cut, even by one byte); its messages were recovered."""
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

    def channels(self) -> dict[int, ChannelInfo]:
        """Channel id -> the channel and its schema record as stored in the file."""
        return dict(self._idx.channels)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, float, dict]]:
        """Messages as ``(topic, t, message)`` in log-time order (file order for ties).

        Args:
            topics: only these topics (default: all).

        Raises:
            LogError: a damaged record, or a message that is not JSON or nested too deeply.
        """
        for channel, ns, data in self.raw_messages(topics):
            yield channel.topic, ns * 1e-9, self.decode(channel.topic, ns, data)

    def raw_messages(
        self, topics: Iterable[str] | None = None
    ) -> Iterator[tuple[ChannelInfo, int, bytes]]:
        """Undecoded messages as ``(channel, log time [ns], data)`` in log-time order.

        Raises:
            LogError: a record of the file cannot be read (a damaged chunk).
        """
        idx = self._idx
        wanted = None if topics is None else set([topics] if isinstance(topics, str) else topics)
        if idx.truncated or idx.recovered:
            for ns, channel_id, data in idx.recovered:
                channel = idx.channels[channel_id]
                if wanted is None or channel.topic in wanted:
                    yield channel, ns, data
            return
        with open(self.path, "rb") as f:
            reader = SeekingReader(f)
            items = reader.iter_messages(topics=wanted, log_time_order=True)
            while True:
                try:
                    _, channel, message = next(items)
                except StopIteration:
                    return
                except Exception as e:  # a damaged chunk fails in the decompressor or the CRC
                    raise LogError(
                        f"{self.path}: a record of the log cannot be read "
                        f"({type(e).__name__}: {e}); the file is damaged"
                    ) from e
                info = idx.channels.get(channel.id) or ChannelInfo(
                    channel.id, channel.topic, channel.message_encoding
                )
                yield info, message.log_time, message.data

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

    def decode(self, topic: str, ns: int, data: bytes) -> Any:
        """The JSON value of one message's ``data`` (any JSON value; a valid one is an object).

        Raises:
            LogError: not JSON, or nested more than 64 levels deep.
        """
        return loads_json(data, f"{self.path}: message on {topic} at t={ns * 1e-9:.9f} s")
