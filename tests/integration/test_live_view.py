"""``run --live``: a real WebSocket client speaking the Foxglove protocol watches a run.

The client is the ``websockets`` package with the protocol written out here (text
``advertise`` / ``subscribe`` messages, binary message data: opcode 1, uint32
subscription id, uint64 log time [ns], payload), so what is checked is what goes over
the wire, not what the SDK says it sent.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import queue
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import websockets

from cubix_mission.cli import main
from cubix_mission.errors import ConfigError
from cubix_mission.live import SUBPROTOCOL, LiveLogger, LiveView
from cubix_mission.log import LogReader, RunLogger, run_metadata
from cubix_mission.schemas import schema_problem, topic_definition, topics
from tests.integration.test_run_behaviour import SHORT

#: the cut-down outdoor mission, its lift-off shortened: about 3.5 s of run time
LIVE_MISSION = SHORT.replace("name: outdoor_trees", "name: live").replace(
    "ramp: 4.0\n      hold: 4.0", "ramp: 1.0\n      hold: 1.0"
)
WATCHED = (topics.STATE, topics.SCENE, topics.SCENE_STATIC)
MESSAGE_DATA = 1


def live_mission(tmp_path: Path) -> Path:
    assert LIVE_MISSION.count("ramp: 1.0\n      hold: 1.0") == 1
    path = tmp_path / "live.yaml"
    path.write_text(LIVE_MISSION)
    return path


async def watch(url: str, wanted, timeout: float, subprotocols=(SUBPROTOCOL,), first=None):
    """Subscribe to ``wanted`` topics as they are advertised and collect their messages
    until the server closes the connection (or ``timeout`` [s] of wall time); the
    ``asyncio.Event`` ``first`` is set when the first message arrives.

    Returns:
        ``(messages, channels, closed)``: topic -> list of (log time [ns], payload), topic ->
        the advertised channel, and whether the server closed the connection in time.
    """
    got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in wanted}
    channels: dict[str, dict] = {}
    by_sub: dict[int, str] = {}
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    async with websockets.connect(
        url, subprotocols=list(subprotocols), open_timeout=5, close_timeout=1, max_size=2**24
    ) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        while (left := end - loop.time()) > 0:
            try:
                frame = await asyncio.wait_for(ws.recv(), left)
            except websockets.ConnectionClosed:
                return got, channels, True
            except TimeoutError:
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] != "advertise":
                    continue
                new = [c for c in msg["channels"] if c["topic"] in got]
                for c in new:
                    channels[c["topic"]], by_sub[c["id"]] = c, c["topic"]
                if new:
                    subs = [{"id": c["id"], "channelId": c["id"]} for c in new]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            else:
                op, sub, ns = struct.unpack_from("<BIQ", frame)
                if op == MESSAGE_DATA:
                    got[by_sub[sub]].append((ns, bytes(frame[13:])))
                    if first is not None:
                        first.set()
    return got, channels, False


async def hostile(url: str) -> str:
    """A client that sends junk, subscribes to nothing real, then drops the connection
    without a close handshake. Returns what the old subprotocol name got."""
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5) as ws:
        await ws.send("not json {")
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1}]}))
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 2, "channelId": 9}]}))
        await ws.send(json.dumps({"op": "advertise", "channels": "all of them"}))
        await ws.send(b"\x01\xff\xff\xff\xffgarbage")
        await ws.send(b"")
        await asyncio.sleep(0.2)
        ws.transport.abort()
    try:  # clients that offer only the protocol's former name are refused at the handshake
        async with websockets.connect(url, subprotocols=["foxglove.websocket.v1"], open_timeout=5):
            return "accepted"
    except websockets.InvalidStatus as e:
        return f"refused {e.response.status_code}"


class LiveRun:
    """``cubix-mission run --live 0 --json`` in a child process; ``url()`` waits for
    ``run_started`` and returns the live view's URL."""

    def __init__(self, tmp_path: Path, *extra: str):
        self.log = tmp_path / "live.mcap"
        self.stderr = tmp_path / "stderr.txt"
        command = [sys.executable, "-m", "cubix_mission.cli", "run", str(live_mission(tmp_path))]
        command += ["--log", str(self.log), "--live", "0", "--json", "--reality", "ideal", *extra]
        with open(self.stderr, "w") as err:
            self.proc = subprocess.Popen(
                command,
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
                env=dict(os.environ, PYTHONUNBUFFERED="1"),
            )
        self.events: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.events.put(json.loads(line))
        self.events.put(None)

    def event(self, name: str, timeout: float) -> dict:
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            event = self.events.get(timeout=left)
            assert event is not None, f"no {name} event; stderr: {self.stderr.read_text()}"
            if event["event"] == name:
                return event
        raise AssertionError(f"no {name} event within {timeout} s")

    def url(self) -> str:
        return self.event("run_started", timeout=120)["live"]

    def finish(self, timeout: float = 60) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(5)


def test_a_live_client_sees_the_run_as_it_happens(tmp_path):
    run = LiveRun(tmp_path, "--realtime")
    try:
        url = run.url()
        assert url.startswith("ws://127.0.0.1:") and int(url.rsplit(":", 1)[1]) > 0

        async def clients():
            return await asyncio.gather(watch(url, WATCHED, timeout=60), hostile(url))

        (got, channels, closed), old_protocol = asyncio.run(clients())
        assert run.finish() == 0, run.stderr.read_text()
    finally:
        run.finish()
    finished = run.event("run_finished", timeout=5)
    assert finished["outcome"] == "succeeded"  # the junk and the dropped client changed nothing
    assert finished["real_time_factor"] <= 1.1  # --realtime: never faster than the wall clock
    assert closed  # the server went away with the run
    assert old_protocol == "refused 400"
    assert len(got[topics.STATE]) >= 30  # 100 Hz over about 3.5 s, the first ones maybe missed
    assert len(got[topics.SCENE]) >= 5
    assert len(got[topics.SCENE_STATIC]) >= 1  # written once, before or after we subscribed
    # the same channels and bytes as the log, and every message valid against its schema
    logged = {t: set() for t in WATCHED}
    for channel, ns, data in LogReader(run.log).raw_messages(WATCHED):
        logged[channel.topic].add((ns, data))
    for topic, messages in got.items():
        definition = topic_definition(topic)
        channel = channels[topic]
        assert (channel["encoding"], channel["schemaEncoding"]) == ("json", "jsonschema")
        assert channel["schemaName"] == definition.schema_name
        assert json.loads(channel["schema"]) == definition.schema
        assert set(messages) <= logged[topic], topic
        times = [ns for ns, _ in messages]
        assert times == sorted(times), topic
        for _, data in messages:
            assert schema_problem(definition, json.loads(data)) is None
    state = [(ns, json.loads(data)) for ns, data in got[topics.STATE]]
    assert all(abs(m["t"] - ns * 1e-9) < 1e-9 for ns, m in state)  # log time = run time
    assert state[-1][1]["position"][2] > 0.3  # the lift-off was seen: the cube rose off the ground


def _started_ports(monkeypatch) -> list[int]:
    """The ports of the live views this process starts from now on."""
    ports: list[int] = []
    start = LiveView.start

    def recording(self):
        view = start(self)
        ports.append(view.port)
        return view

    monkeypatch.setattr(LiveView, "start", recording)
    return ports


def _refused(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=2).close()
    except OSError:
        return True
    return False


def test_ctrl_c_stops_a_live_run_and_its_server(tmp_path, monkeypatch, capsys):
    """In this process (so it is the run that closes the port, not the process's end):
    a client watches, the operator presses Ctrl-C, the run stops safely (130)."""
    ports = _started_ports(monkeypatch)
    seen: dict = {}

    def operator():
        end = time.monotonic() + 60
        while not ports and time.monotonic() < end:
            time.sleep(0.01)

        async def watch_then_interrupt():
            url = f"ws://127.0.0.1:{ports[0]}"
            first = asyncio.Event()
            task = asyncio.ensure_future(watch(url, [topics.STATE], timeout=30, first=first))
            try:  # the run is executing (it writes states); a few tenths of its 3.5 s later:
                await asyncio.wait_for(first.wait(), 30)
                await asyncio.sleep(0.3)
                os.kill(os.getpid(), signal.SIGINT)  # handled in the main thread, by the run
            except TimeoutError:
                pass  # no signal outside the run's handlers: the asserts below fail
            return await task

        seen["got"], _, seen["closed"] = asyncio.run(watch_then_interrupt())

    client = threading.Thread(target=operator, daemon=True)
    client.start()
    log = tmp_path / "interrupted.mcap"
    args = ["run", str(live_mission(tmp_path)), "--log", str(log), "--live", "0", "--realtime"]
    assert main([*args, "--reality", "ideal"]) == 130
    client.join(30)
    assert "stopped" in capsys.readouterr().out
    assert seen["closed"] and seen["got"][topics.STATE]  # it watched, then the server went
    assert _refused(ports[0])
    assert not LogReader(log).truncated


def test_the_server_stops_when_a_run_fails(tmp_path, monkeypatch):
    ports = _started_ports(monkeypatch)
    log = tmp_path / "run.mcap"
    args = ["run", str(live_mission(tmp_path)), "--log", str(log), "--live", "0", "--quiet"]
    assert main([*args, "--inject", "wire_break@2.0:wire=left_w", "--reality", "ideal"]) == 1
    assert _refused(ports[0])  # in this process, which goes on: the server is gone


def test_the_live_view_listens_on_loopback_only(tmp_path, capsys):
    for host in ("0.0.0.0", "192.168.1.10", "::", ""):
        with pytest.raises(ConfigError, match=r"127\.0\.0\.1 only, not"):
            LiveView(0, host=host)
    with pytest.raises(SystemExit) as e:
        main(["run", str(live_mission(tmp_path)), "--live", "0.0.0.0:8765"])
    assert e.value.code == 2
    assert "listens on 127.0.0.1 only, not '0.0.0.0'" in capsys.readouterr().err
    for port in ("70000", "-1", "x"):
        with pytest.raises(SystemExit):
            main(["run", str(live_mission(tmp_path)), "--live", port])
        assert "port must be an integer in 0..65535" in capsys.readouterr().err
    with LiveView(0, host="localhost") as view:
        assert view.url == f"ws://127.0.0.1:{view.port}"
        socket.create_connection(("127.0.0.1", view.port), timeout=2).close()
        # bound to 127.0.0.1 itself, not to every address: another address is refused
        # (on Linux all of 127/8 reaches this host, so 127.0.0.2 would reach 0.0.0.0)
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.2", view.port), timeout=2).close()


def test_a_port_in_use_is_exit_2_before_anything_moves(tmp_path, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        log = tmp_path / "never.mcap"
        code = main(["run", str(live_mission(tmp_path)), "--log", str(log), "--live", str(port)])
    assert code == 2
    err = capsys.readouterr().err
    assert f"live view: cannot serve on 127.0.0.1:{port}" in err and "--live 0" in err
    assert not log.exists()  # the run did not start: no log, nothing moved


def _logger(tmp_path: Path) -> RunLogger:
    metadata = run_metadata(
        mission_file="m.yaml", mission_text="", robot={}, environment={}, seed=0
    )
    return RunLogger(tmp_path / "unit.mcap", metadata=metadata, validate=True)


STATIC = {"deletions": [], "entities": []}


def test_a_late_subscriber_gets_the_static_scene_again(tmp_path):
    async def late():
        live = LiveLogger(_logger(tmp_path), LiveView(0)).open()
        try:
            live.write(topics.SCENE_STATIC, 0.0, STATIC)  # written once, before anyone looks
            url = live.url

            async def keep_writing():  # the run goes on: its next writes resend the scene
                for k in range(1, 200):
                    await asyncio.sleep(0.01)
                    live.write(topics.LOG, k * 0.01, _log_message(k * 0.01))

            writer = asyncio.ensure_future(keep_writing())
            got, _, _ = await watch(url, [topics.SCENE_STATIC], timeout=1.5)
            writer.cancel()
            return got[topics.SCENE_STATIC]
        finally:
            live.close()

    static = asyncio.run(late())
    assert static and static[0] == (0, json.dumps(STATIC, separators=(",", ":")).encode())


def _log_message(t: float) -> dict:
    from cubix_mission.scene import log_message

    return log_message(t, "info", "tick")


def test_a_failing_send_never_stops_the_run_or_the_log(tmp_path, monkeypatch, caplog):
    import foxglove

    original, make_channel = foxglove.Channel.log, LiveView._channel
    served: set[int] = set()  # the live view's channels (the log writes through its own)

    def broken(self, *args, **kwargs):
        if id(self) in served:
            raise RuntimeError("socket on fire")
        return original(self, *args, **kwargs)

    def channel(view, topic):
        made = make_channel(view, topic)
        served.add(id(made))
        return made

    monkeypatch.setattr(foxglove.Channel, "log", broken)
    monkeypatch.setattr(LiveView, "_channel", channel)
    live = LiveLogger(_logger(tmp_path), LiveView(0))
    with live:
        for k in range(3):
            live.write(topics.LOG, k * 0.1, _log_message(k * 0.1))
        assert live.live.errors == 3
    warnings = [r for r in caplog.records if "live view: sending /log failed" in r.message]
    assert len(warnings) == 1  # rate-limited
    assert len(list(LogReader(live.path).messages([topics.LOG]))) == 3
    live.live.publish(topics.LOG, 1.0, b"{}")  # after close: nothing, no error
    with pytest.raises(ConfigError, match="not started"):
        _ = live.url


def test_a_client_that_stops_reading_never_blocks_the_run(tmp_path):
    """A viewer that subscribes and then reads nothing: its socket and queue fill up, and
    the run's writes still return at once (the oldest messages are dropped for it)."""
    payload = b'{"pad":"' + b"x" * 2000 + b'"}'

    async def stalled():
        with LiveView(0, message_backlog=8) as view:
            url, channel_id = view.url, None
            async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_queue=1) as ws:
                while channel_id is None:
                    msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
                    for c in msg.get("channels", []):
                        if c["topic"] == topics.LOG:
                            channel_id = c["id"]
                subs = [{"id": 1, "channelId": channel_id}]
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                await asyncio.sleep(0.2)  # subscribed; from now on this client reads nothing
                started = time.perf_counter()
                for k in range(20_000):  # 40 MB: far more than the socket buffers hold
                    view.publish(topics.LOG, k * 1e-3, payload)
                elapsed = time.perf_counter() - started
                ws.transport.abort()  # no closing handshake through a full socket
                return elapsed, view.errors

    elapsed, errors = asyncio.run(stalled())
    assert errors == 0
    assert elapsed < 2.0  # about 2 us a message when nothing blocks


def test_every_topic_is_advertised_when_a_client_connects():
    """Channels of the fixed topics and of the mission's drones exist from the start: a
    client is not raced by channels advertised while it subscribes (docstring of
    LiveView._known_topics)."""
    from cubix_mission.schemas import project_topics

    async def first_advertised(url: str) -> set[str]:
        seen: set[str] = set()
        async with websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5) as ws:
            with contextlib.suppress(TimeoutError):
                while True:
                    msg = json.loads(await asyncio.wait_for(ws.recv(), 0.5))
                    seen |= {c["topic"] for c in msg.get("channels", [])}
        return seen

    with LiveView(0, drones=["d1", "d2"]) as view:
        seen = asyncio.run(first_advertised(view.url))
    fixed = {t for t in project_topics() if "<" not in t}
    drones = {t.replace("<name>", d) for t in project_topics() if "<" in t for d in ("d1", "d2")}
    assert seen == fixed | drones
