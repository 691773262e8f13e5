"""The keyboard (on a pseudo-terminal) and the live view's ``/cubix/command`` client channel
(a real WebSocket client speaking the Foxglove protocol) queue operator commands."""

from __future__ import annotations

import asyncio
import io
import json
import os
import struct
import termios
import time

import pytest
import websockets

from cubix_mission.keyboard import KeyboardCommands
from cubix_mission.live import SUBPROTOCOL, LiveView
from cubix_mission.live_commands import COMMAND_TOPIC, MAX_MESSAGE, LiveCommands
from cubix_mission.mission.commands_queue import CommandQueue
from cubix_mission.operator import Observers


def _wait(condition, timeout: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return False


def test_keys_on_a_terminal_are_queued_and_the_terminal_is_restored():
    master, slave = os.openpty()
    try:
        stdin = os.fdopen(slave, "r", closefd=False)
        before = termios.tcgetattr(slave)
        queue, out = CommandQueue(), io.StringIO()
        keyboard = KeyboardCommands(queue, stdin=stdin, out=out).start()
        assert keyboard.active and "p pause" in out.getvalue()
        assert not termios.tcgetattr(slave)[3] & (termios.ICANON | termios.ECHO)  # cbreak
        os.write(master, b"pxRa s?")
        assert _wait(lambda: len(queue._items) == 4)
        commands = queue.drain()
        assert [(c.name, c.source) for c in commands] == [
            ("pause", "keyboard"), ("resume", "keyboard"), ("abort", "keyboard"),
            ("safe_stop", "keyboard"),
        ]  # fmt: skip
        commands[1].answer(False, "not paused")
        assert "refused: not paused" in out.getvalue()
        keyboard.close()
        assert termios.tcgetattr(slave) == before
        os.write(master, b"p")
        time.sleep(0.2)
        assert queue.drain() == []  # closed: no more keys read
    finally:
        os.close(master)
        os.close(slave)


def test_no_terminal_no_keys():
    read, write = os.pipe()
    try:
        with os.fdopen(read, "r", closefd=False) as pipe:
            assert not KeyboardCommands(CommandQueue(), stdin=pipe).start().active
        assert not KeyboardCommands(CommandQueue(), stdin=io.StringIO("p")).start().active
    finally:
        os.close(read)
        os.close(write)


async def _publish(url: str, frames: list) -> dict:
    """Connect, advertise channel 1 on /cubix/command (json), channel 2 on /cubix/command
    (cbor) and channel 3 on /other, send ``frames`` (channel id, payload); the serverInfo."""
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5) as ws:
        info = json.loads(await asyncio.wait_for(ws.recv(), 5))
        assert info["op"] == "serverInfo"
        channels = [
            {"id": 1, "topic": COMMAND_TOPIC, "encoding": "json", "schemaName": "command"},
            {"id": 2, "topic": COMMAND_TOPIC, "encoding": "cbor", "schemaName": "command"},
            {"id": 3, "topic": "/other", "encoding": "json", "schemaName": "other"},
        ]
        await ws.send(json.dumps({"op": "advertise", "channels": channels}))
        for channel, payload in frames:
            await ws.send(b"\x01" + struct.pack("<I", channel) + payload)
        await asyncio.sleep(0.3)
    return info


def test_live_view_clients_publish_commands_and_junk_is_refused():
    got: list = []
    commands = LiveCommands()
    with LiveView(0, commands=commands) as view:
        frames = [
            (1, b'{"command": "pause"}'),
            (3, b'{"command": "abort"}'),  # another topic: not a command
            (1, b"not json {"),
            (1, b'{"cmd": "pause"}'),
            (1, b'{"command": ' + b"[" * 200 + b"]" * 200 + b"}"),
            (1, b'{"command": "' + b"x" * MAX_MESSAGE + b'"}'),
            (9, b'{"command": "abort"}'),  # never advertised
        ]
        info = asyncio.run(_publish(view.url, frames[:1]))
        assert "clientPublish" in info["capabilities"] and "json" in info["supportedEncodings"]
        assert commands.refused == 2  # the cbor channel; the pause: no run to go to yet
        commands.refused = 0
        commands.sink = lambda name, source, reply: got.append((name, source)) or True
        asyncio.run(_publish(view.url, frames + [(1, b'{"command": "resume"}')]))
        assert _wait(lambda: len(got) == 2), got
    assert got == [("pause", "live"), ("resume", "live")]
    assert commands.refused == 5  # cbor channel, not JSON, no command, too deep, too long


def test_live_view_without_commands_does_not_offer_client_publishing():
    with LiveView(0) as view:

        async def info():
            async with websockets.connect(view.url, subprotocols=[SUBPROTOCOL]) as ws:
                return json.loads(await asyncio.wait_for(ws.recv(), 5))

        assert "clientPublish" not in asyncio.run(info())["capabilities"]


def test_an_observer_that_raises_is_dropped_and_the_others_go_on():
    class Broken:
        def on_tick(self, t):
            raise RuntimeError("broken")

    class Counting:
        ticks = 0

        def on_tick(self, t):
            self.ticks += 1

    counting = Counting()
    observers = Observers(Broken(), None, counting)
    observers.on_tick(0.0)
    observers.on_tick(0.01)
    assert counting.ticks == 2 and len(observers.observers) == 1
    with pytest.raises(AttributeError):
        observers.missing  # noqa: B018 - not a forwarding proxy


def test_bad_operator_options_are_refused_before_anything_runs(capsys):
    from cubix_mission.cli import build_parser
    from cubix_mission.errors import ConfigError
    from cubix_mission.mavlink_component import MavlinkComponent

    parser = build_parser()
    for bad in (["--mavlink-sysid", "0"], ["--mavlink-sysid", "x"], ["--pause-limit", "-1"],
                ["--pause-limit", "nan"]):  # fmt: skip
        with pytest.raises(SystemExit) as e:
            parser.parse_args(["run", "m.yaml", *bad])
        assert e.value.code == 2
    assert "must be" in capsys.readouterr().err
    for url in ("udpin:0.0.0.0:14550", "udpout:192.168.1.5:14550", "tcp:127.0.0.1:5760"):
        with pytest.raises(ConfigError):
            MavlinkComponent(url)
    with pytest.raises(ConfigError, match="1..255"):
        MavlinkComponent("udpin:127.0.0.1:0", system_id=256)


def test_the_run_wires_the_live_view_commands_and_the_pause_limit_to_the_executor():
    import argparse
    from types import SimpleNamespace

    from cubix_mission.live import with_live_view
    from cubix_mission.operator import OperatorInputs

    logger = with_live_view(SimpleNamespace(metadata={}), 0)
    queue = CommandQueue()
    executor = SimpleNamespace(commands=SimpleNamespace(queue=queue, pause_limit=60.0))
    inputs = OperatorInputs(argparse.Namespace(mavlink=None, pause_limit=5.0))
    inputs.attach(executor, logger)
    try:
        commands = logger.live.commands
        commands.on_client_advertise(
            SimpleNamespace(id=1), SimpleNamespace(id=2, topic=COMMAND_TOPIC, encoding="json")
        )
        commands.on_message_data(SimpleNamespace(id=1), 2, b'{"command": "pause"}')
        assert [(c.name, c.source) for c in queue.drain()] == [("pause", "live")]
        assert executor.commands.pause_limit == 5.0
        assert inputs.fields() == {} and inputs.observer("primary") == "primary"
    finally:
        inputs.close()
