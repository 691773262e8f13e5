"""``RunLogger.write_many``: the file content of one ``write`` per message (records, log
times, order), with the flush policy checked once per call."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader

from cubix_mission.errors import LogError
from cubix_mission.log import LogReader, RunLogger
from tests.cubix_mission.log_examples import EXAMPLES
from tests.cubix_mission.log_examples import at as _at
from tests.cubix_mission.log_examples import meta as _meta


def _records(path) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as f:
        return [
            (channel.topic, m.log_time, m.publish_time, m.data)
            for _, channel, m in make_reader(f).iter_messages(log_time_order=False)
        ]


def test_write_many_writes_what_a_write_each_writes(tmp_path):
    topics = [tp for tp in EXAMPLES if tp not in ("/mission/step", "/mission/fault")]
    ticks = [(0.01 * k + 0.0003, [(tp, _at(tp, 0.01 * k)) for tp in topics]) for k in range(40)]
    each, many = tmp_path / "each.mcap", tmp_path / "many.mcap"
    with RunLogger(each, metadata=_meta(), flush_period=0.05) as log:
        for t, items in ticks:
            for topic, message in items:
                log.write(topic, t, message)
    with RunLogger(many, metadata=_meta(), flush_period=0.05) as log:
        for t, items in ticks:
            log.write_many(t, items)
    records = _records(many)
    assert len(records) == 40 * len(topics)
    assert records == _records(each)
    assert records[0][1] == records[0][2] == 300_000  # log and publish time: t in ns


def test_write_many_flushes_at_once_for_a_step_and_validates(tmp_path):
    path = tmp_path / "a.mcap"
    log = RunLogger(path, metadata=_meta(), flush_period=100.0, validate=True).open()
    log.write_many(0.001, [("/cubix/state", _at("/cubix/state", 0.001))])
    assert LogReader(path).message_counts() == {}  # still in the open chunk
    state, step = _at("/cubix/state", 0.002), _at("/mission/step", 0.002)
    log.write_many(0.002, [("/cubix/state", state), ("/mission/step", step)])
    assert LogReader(path).message_counts() == {"/cubix/state": 2, "/mission/step": 1}
    bad = dict(state, position="up")
    with pytest.raises(LogError, match="position"):
        log.write_many(0.003, [("/cubix/state", state), ("/cubix/state", bad)])
    with pytest.raises(LogError, match="unknown log topic"):
        log.write_many(0.004, [("/no/such/topic", {})])
    log.close()
    assert LogReader(path).message_counts() == {"/cubix/state": 3, "/mission/step": 1}
    with pytest.raises(LogError, match="not open"):
        log.write_many(0.005, [("/cubix/state", state)])


def test_a_replaced_write_sees_every_message_of_write_many(tmp_path, monkeypatch):
    seen = []

    class Hooked(RunLogger):
        def write(self, topic, t, message):
            seen.append(("subclass", topic, t))
            super().write(topic, t, message)

    items = [
        ("/cubix/state", _at("/cubix/state", 0.0)),
        ("/cubix/current", _at("/cubix/current", 0.0)),
    ]
    with Hooked(tmp_path / "a.mcap", metadata=_meta()) as log:
        log.write_many(0.01, items)
    plain = RunLogger.write

    def hook(self, topic, t, message):  # as a test hooks the class (test_review_logs)
        seen.append(("class", topic, t))
        plain(self, topic, t, message)

    monkeypatch.setattr(RunLogger, "write", hook)
    with RunLogger(tmp_path / "b.mcap", metadata=_meta()) as log:
        log.write_many(0.02, items)
    assert seen == [
        ("subclass", "/cubix/state", 0.01),
        ("subclass", "/cubix/current", 0.01),
        ("class", "/cubix/state", 0.02),
        ("class", "/cubix/current", 0.02),
    ]
    assert LogReader(tmp_path / "b.mcap").message_counts() == {
        "/cubix/state": 1,
        "/cubix/current": 1,
    }
