"""Run log: round trip, metadata, errors, crash recovery, the writer's helpers."""

from __future__ import annotations

import datetime as dt
import math
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from mcap.writer import Writer

from cubix_mission.errors import LogError
from cubix_mission.log import (
    LOG_FORMAT_VERSION,
    Decimator,
    LogReader,
    RunLogger,
    default_log_path,
)
from cubix_mission.robot import load_robot
from cubix_mission.scene import frame_transforms, log_message
from tests.cubix_mission.log_examples import EXAMPLES
from tests.cubix_mission.log_examples import at as _at
from tests.cubix_mission.log_examples import meta as _meta

# -- writing and reading -----------------------------------------------------------------------


def test_round_trip_every_topic_in_log_time_order(tmp_path):
    path = tmp_path / "run.mcap"
    written = []
    with RunLogger(path, metadata=_meta(operator="ann"), validate=True) as log:
        for k in range(3):
            for i, topic in enumerate(EXAMPLES):
                t = 0.1 * k + 0.001 * i
                log.write(topic, t, _at(topic, t))
                written.append((topic, t, _at(topic, t)))
        log.write("/drone/d2/state", 0.05, _at("/drone/d1/state", 0.05))
        log.write("/tf", 0.0005, frame_transforms(0.0005, np.eye(4)))
        log.write("/log", 0.0, log_message(0.0, "info", "hello"))
    written += [
        ("/drone/d2/state", 0.05, _at("/drone/d1/state", 0.05)),
        ("/tf", 0.0005, frame_transforms(0.0005, np.eye(4))),
        ("/log", 0.0, log_message(0.0, "info", "hello")),
    ]
    expected = sorted(written, key=lambda m: m[1])  # stable: file order for ties
    reader = LogReader(path)
    assert reader.truncated is False
    assert reader.last_time == pytest.approx(0.2 + 0.001 * (len(EXAMPLES) - 1))
    got = list(reader.messages())
    assert [(tp, m) for tp, _, m in got] == [(tp, m) for tp, _, m in expected]
    assert [t for _, t, _ in got] == pytest.approx([t for _, t, _ in expected], abs=1e-9)
    assert reader.topics() == sorted({m[0] for m in written})
    assert reader.message_counts()["/cubix/state"] == 3
    i = list(EXAMPLES).index("/drone/d1/state")
    states = reader.read_topic("/drone/d1/state")
    assert [t for t, _ in states] == pytest.approx([0.1 * k + 0.001 * i for k in range(3)])
    assert [m for _, m in states] == [m for tp, _, m in written if tp == "/drone/d1/state"]
    assert reader.read_topic("/drone/zz/tag") == []  # project topic not logged in this run


def test_metadata_is_decoded_with_defaults(tmp_path):
    path = tmp_path / "run.mcap"
    meta = _meta(operator="ann")
    RunLogger(path, metadata=meta).open().close()
    got = LogReader(path).metadata()
    assert got["robot"] == load_robot().to_dict()
    assert got["environment"]["trees"][0]["name"] == "oak"
    assert got["seed"] == 42 and got["operator"] == "ann"
    assert got["mission_text"] == "name: test\nsteps: []\n"
    assert got["command_line"] == ["cubix-mission", "run", "missions/test.yaml"]
    assert got["log_format_version"] == LOG_FORMAT_VERSION
    assert got["software_version"] == "0.1.0"
    start = dt.datetime.fromisoformat(got["start_wall_time"])
    assert abs((dt.datetime.now(dt.UTC) - start).total_seconds()) < 60


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(LogError, match="refusing to overwrite existing log"):
        RunLogger(path, metadata=_meta()).open()
    assert path.read_bytes() == b"precious"


def test_writer_errors(tmp_path):
    log = RunLogger(tmp_path / "a.mcap", metadata=_meta())
    with pytest.raises(LogError, match="is not open"):
        log.write("/cubix/state", 0.0, EXAMPLES["/cubix/state"])
    with log:
        with pytest.raises(LogError, match="unknown log topic '/cubix/stat'"):
            log.write("/cubix/stat", 0.0, {"t": 0.0})
        with pytest.raises(LogError, match=r"t must be a finite number >= 0 s, got -0.1"):
            log.write("/cubix/state", -0.1, EXAMPLES["/cubix/state"])
        with pytest.raises(LogError, match="got nan"):
            log.write("/cubix/state", math.nan, EXAMPLES["/cubix/state"])
        with pytest.raises(LogError, match="is a project topic"):
            log.register_topic("/cubix/state", "x", {"type": "object", "properties": {}})
        with pytest.raises(LogError, match='"type": "object"'):
            log.register_topic("/extra", "x", {"type": "array"})
    log.close()  # idempotent
    with pytest.raises(LogError, match="already opened"):
        log.open()
    with pytest.raises(LogError, match="lacks mission_text, seed"):
        RunLogger(
            tmp_path / "b.mcap", metadata={"mission_file": "m", "robot": {}, "environment": {}}
        ).open()
    with pytest.raises(LogError, match="reserved"):
        RunLogger(tmp_path / "c.mcap", metadata=_meta(log_format_version=3)).open()


def test_validate_mode_reports_the_bad_field(tmp_path):
    with RunLogger(tmp_path / "a.mcap", metadata=_meta(), validate=True) as log:
        bad = {**EXAMPLES["/cubix/state"], "odometry_ok": "yes"}
        with pytest.raises(LogError, match=r"/cubix/state at t=0.0: field odometry_ok breaks"):
            log.write("/cubix/state", 0.0, bad)


def test_registered_topic_round_trip(tmp_path):
    path = tmp_path / "a.mcap"
    schema = {"type": "object", "properties": {"t": {"type": "number", "description": "[s]"}}}
    with RunLogger(path, metadata=_meta()) as log:
        log.register_topic("/experiment/x", "lab.X", schema)
        log.write("/experiment/x", 1.0, {"t": 1.0})
    assert LogReader(path).read_topic("/experiment/x") == [(1.0, {"t": 1.0})]
    with pytest.raises(LogError, match=r"topic '/nope' is not in .* \(topics in the file: /exp"):
        LogReader(path).read_topic("/nope")


def test_non_finite_values_read_back_as_none(tmp_path):
    path = tmp_path / "a.mcap"
    with RunLogger(path, metadata=_meta()) as log:
        log.write("/cubix/tension", 0.0, {**EXAMPLES["/cubix/tension"], "final": [np.nan, 1.0]})
    ((t, m),) = LogReader(path).read_topic("/cubix/tension")
    assert m["final"] == [None, 1.0]
    assert np.isnan(np.asarray(m["final"], dtype=float)[0])


def test_reader_errors(tmp_path):
    with pytest.raises(LogError, match="not found"):
        LogReader(tmp_path / "missing.mcap").metadata()
    with pytest.raises(LogError, match="is a directory"):
        LogReader(tmp_path).open()
    text = tmp_path / "notes.mcap"
    text.write_text("hello, I am not a log\n")
    with pytest.raises(LogError, match="is not an MCAP file"):
        LogReader(text).topics()
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="some-other-tool")
        w.add_metadata("other", {"a": "b"})
        w.finish()
    with pytest.raises(LogError, match="not a cubix-mission log.*some-other-tool"):
        LogReader(foreign).open()
    newer = tmp_path / "newer.mcap"
    with open(newer, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata(
            "cubix_mission", {"log_format_version": "99", "json_keys": '["log_format_version"]'}
        )
        w.finish()
    with pytest.raises(LogError, match="log format version 99, newer than .* upgrade"):
        LogReader(newer).metadata()


def test_step_and_fault_reach_the_file_at_once(tmp_path):
    path = tmp_path / "a.mcap"
    log = RunLogger(path, metadata=_meta(), flush_period=100.0).open()
    log.write("/cubix/state", 0.001, _at("/cubix/state", 0.001))
    assert LogReader(path).message_counts() == {}  # still in the open chunk
    log.write("/mission/step", 0.002, _at("/mission/step", 0.002))
    reader = LogReader(path)
    assert reader.truncated and reader.message_counts() == {"/cubix/state": 1, "/mission/step": 1}
    log.close()
    assert not LogReader(path).truncated


def test_run_time_flush_period(tmp_path):
    path = tmp_path / "a.mcap"
    log = RunLogger(path, metadata=_meta(), flush_period=0.5).open()
    for i in range(1200):  # 1.2 s of run time in much less wall time
        log.write("/cubix/state", i * 1e-3, _at("/cubix/state", i * 1e-3))
    reader = LogReader(path)
    assert reader.truncated and 1.199 - 0.5 <= reader.last_time <= 1.199
    log.close()


def test_truncation_at_any_byte_recovers_a_prefix(tmp_path):
    full = tmp_path / "full.mcap"
    with RunLogger(full, metadata=_meta(), flush_period=0.05) as log:
        for i in range(300):
            log.write("/cubix/state", i * 1e-3, _at("/cubix/state", i * 1e-3))
    reference = list(LogReader(full).messages())
    data = full.read_bytes()
    rng = np.random.default_rng(7)
    for k, cut in enumerate(sorted(rng.integers(200, len(data) - 1, size=25))):
        part = tmp_path / f"cut{k}.mcap"
        part.write_bytes(data[:cut])
        reader = LogReader(part)
        try:
            got = list(reader.messages())
        except LogError as e:  # cut inside the metadata record, which comes first
            assert "cut short before the end of its 'cubix_mission' metadata" in str(e)
            assert cut < len(data) // 3
            continue
        assert reader.truncated
        assert got == reference[: len(got)]
        assert reader.last_time == (got[-1][1] if got else None)


# -- crash safety ------------------------------------------------------------------------------

CHILD = textwrap.dedent(
    """
    import sys, time
    from cubix_mission.log import RunLogger, run_metadata
    path, rate, dt_run = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    meta = run_metadata(mission_file="m.yaml", mission_text="", robot={}, environment={}, seed=1)
    log = RunLogger(path, metadata=meta, flush_period=0.5).open()
    start, i = time.monotonic(), 0
    while True:
        delay = start + i / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        t = i * dt_run
        zeros = [0.0] * 3
        log.write("/cubix/state", t, {"t": t, "position": [0.0, 0.0, i * 1e-3],
            "quat_xyzw": [0, 0, 0, 1.0], "rpy": zeros, "linear_velocity": zeros,
            "angular_velocity": zeros, "wire_lengths": [1.0] * 8, "wire_speeds": [0.0] * 8,
            "odometry_ok": True})
        print(i, flush=True)
        i += 1
    """
)


def _run_and_kill(tmp_path, rate, dt_run, kill_after_s):
    """Run the writer child, SIGKILL it ``kill_after_s`` after its first write.

    Returns the reader and the wall time at which each message index was reported.
    """
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    path = tmp_path / "killed.mcap"
    cmd = [sys.executable, str(script), str(path), str(rate), str(dt_run)]
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    seen = {}
    try:
        first = None
        for line in child.stdout:
            now = time.monotonic()
            seen[int(line)] = now
            first = first or now
            if now - first >= kill_after_s:
                break
        killed_at = time.monotonic()
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait(5)
    assert seen, "the writer child produced nothing"
    return LogReader(path), seen, killed_at


@pytest.mark.timeout(30)
def test_sigkill_loses_at_most_the_flush_period_of_run_time(tmp_path):
    rate = 500.0  # messages per second of wall time and of run time
    reader, seen, _ = _run_and_kill(tmp_path, rate, 1.0 / rate, kill_after_s=1.2)
    got = reader.read_topic("/cubix/state")
    assert reader.truncated and reader.metadata()["seed"] == 1
    assert got, "nothing was recovered from the killed writer"
    n = len(got)
    assert [t for t, _ in got] == pytest.approx([i / rate for i in range(n)], abs=1e-9)
    assert [m["position"][2] for _, m in got] == pytest.approx([i * 1e-3 for i in range(n)])
    last_reported = max(seen) / rate
    assert last_reported - reader.last_time <= 0.5 + 1.0 / rate


@pytest.mark.timeout(30)
def test_sigkill_loses_at_most_the_flush_period_of_wall_time(tmp_path):
    # Run time nearly stands still (a paused simulation): only the wall-time flush can help.
    reader, seen, killed_at = _run_and_kill(tmp_path, 400.0, 1e-6, kill_after_s=1.2)
    n = len(reader.read_topic("/cubix/state"))
    must_have = [i for i, at in seen.items() if at <= killed_at - 0.5 - 0.1]
    assert must_have and n >= max(must_have) + 1


# -- helpers -----------------------------------------------------------------------------------


def test_default_log_path(tmp_path):
    now = dt.datetime(2025, 3, 4, 5, 6, 7, tzinfo=dt.UTC)
    first = default_log_path("missions/frame_8wire.yaml", tmp_path, now=now)
    assert first == tmp_path / "frame_8wire-20250304T050607Z.mcap"
    first.write_bytes(b"")
    second = default_log_path("frame_8wire", tmp_path, now=now)
    assert second == tmp_path / "frame_8wire-20250304T050607Z-1.mcap"
    second.write_bytes(b"")
    assert default_log_path("frame_8wire", tmp_path, now=now).name.endswith("Z-2.mcap")
    assert default_log_path("my mission v1.2", tmp_path, now=now).name == (
        "my_mission_v1.2-20250304T050607Z.mcap"
    )
    local = dt.datetime(2025, 3, 4, 7, 6, 7, tzinfo=dt.timezone(dt.timedelta(hours=2)))
    assert default_log_path("m", tmp_path, now=local).name == "m-20250304T050607Z.mcap"


def test_decimator_keeps_an_even_rate():
    dec = Decimator(100.0)
    times = [i * 1e-3 for i in range(1000)]  # 1 kHz control loop
    kept = [t for t in times if dec.due(t)]
    assert len(kept) == 100
    assert np.diff(kept) == pytest.approx(0.01, abs=1e-9)
    gap = Decimator(10.0)
    assert [gap.due(t) for t in (0.0, 0.05, 0.1, 0.5, 0.55, 0.6)] == [1, 0, 1, 1, 0, 1]
    with pytest.raises(LogError, match="rate_hz must be > 0 Hz, got 0"):
        Decimator(0)


def test_a_full_disk_is_a_log_error_and_what_was_flushed_stays_readable(tmp_path, monkeypatch):
    """The disk fills while the run logs: the write that meets it raises LogError naming
    the cause (the Rust writer only reports it to its own log), later writes and close
    raise too, and the chunks already on disk read back as the run's first messages."""
    import builtins
    import errno

    import cubix_mission.log as log_module

    class FullDisk:
        """A real file with room for ``room`` bytes."""

        def __init__(self, f, room):
            self.f, self.room = f, room

        def write(self, data):
            if self.f.tell() + len(data) > self.room:
                raise OSError(errno.ENOSPC, "No space left on device")
            return self.f.write(data)

        def __getattr__(self, name):
            return getattr(self.f, name)

    def small_disk(path, mode):
        return FullDisk(builtins.open(path, mode), 20_000)

    monkeypatch.setattr(log_module, "open", small_disk, raising=False)
    path = tmp_path / "full.mcap"
    log = RunLogger(path, metadata=_meta(), flush_period=0.05).open()
    written = 0
    with pytest.raises(LogError, match="No space left on device"):
        for i in range(5000):
            log.write("/cubix/state", i * 1e-3, _at("/cubix/state", i * 1e-3))
            written += 1
    assert 10 < written < 5000
    t = written * 1e-3  # the failed write's time: no flush is due, the write itself refuses
    with pytest.raises(LogError, match="No space left on device"):
        log.write("/cubix/state", t, _at("/cubix/state", t))
    with pytest.raises(LogError, match="No space left on device"):
        log.close()
    reader = LogReader(path)
    got = [m for _, _, m in reader.messages()]
    assert reader.truncated and 0 < len(got) <= written
    assert got == [_at("/cubix/state", i * 1e-3) for i in range(len(got))]
