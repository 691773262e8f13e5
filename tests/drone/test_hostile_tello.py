"""The simulated Tello under hostile input: a seeded flood, strangers, bad bytes, bad ports.

All datagrams go to a server on 127.0.0.1 at an ephemeral port from loopback
sockets; the non-loopback filter is tested with a fake address tuple and a
recording ``_send``, so nothing is ever sent to another interface.
"""

from __future__ import annotations

import random
import socket
import time

import numpy as np
import pytest

from cubix_mission.errors import ConfigError
from sim.drones import SimDrone, SimDroneConfig
from sim.tello_server import MAX_COMMAND_BYTES, NOT_CONTROLLER, SimTelloServer, command_text

FLOOD = 1_500  #: hostile datagrams of the flood
FAST = SimDroneConfig(land_speed=1.0, takeoff_speed=1.0, hover_height=0.8)
VERBS = ("takeoff", "land", "emergency", "up", "down", "left", "right", "forward", "back", "cw",
         "ccw", "speed", "rc", "stop", "streamon", "command", "battery?", "go", "flip")  # fmt: skip
WILD = ("0", "-1", "20", "100", "101", "500", "501", "1e999", "nan", "-0", "9" * 40, "0x10", "")


class Client:
    def __init__(self, port: int, timeout: float = 1.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(timeout)
        self.port, self.timeout = port, timeout

    def send(self, data: bytes | str) -> None:
        self.sock.sendto(data.encode() if isinstance(data, str) else data, ("127.0.0.1", self.port))

    def ask(self, text: bytes | str) -> str:
        self.drain()
        self.send(text)
        return self.sock.recv(4096).decode("ascii")

    def ask_after_flood(self, text: str, quiet: float = 0.2) -> str:
        """The answer to ``text`` when replies to earlier datagrams may still be on the
        way: the server answers in order, so its answer is the last reply before a
        ``quiet`` pause (a drain alone loses that race on a loaded machine)."""
        self.drain()
        self.send(text)
        reply = self.sock.recv(4096)
        self.sock.settimeout(quiet)
        try:
            for _ in range(100):
                reply = self.sock.recv(4096)
        except TimeoutError:
            pass
        finally:
            self.sock.settimeout(self.timeout)
        return reply.decode("ascii")

    def drain(self) -> None:
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recv(4096)
        except BlockingIOError:
            pass
        finally:
            self.sock.settimeout(self.timeout)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def server():
    s = SimTelloServer(
        SimDrone(config=FAST, rng=np.random.default_rng(4)), "127.0.0.1", 0, 0
    ).start()
    yield s
    s.stop()


def _alive(server) -> None:
    assert server._thread.is_alive() and server.handler_errors == 0


def _garbage(rng: random.Random) -> bytes:
    """Bytes the controller may send that must change nothing."""
    kind = rng.randrange(5)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 80))
    if kind == 1:
        return rng.choice(VERBS).encode() + bytes([rng.randrange(128, 256)])
    if kind == 2:
        return b"x" * rng.randrange(MAX_COMMAND_BYTES + 1, 3000)
    if kind == 3:  # out-of-range or malformed arguments of real verbs
        verb = rng.choice(("up", "down", "left", "right", "forward", "back", "cw", "ccw", "speed"))
        arg = rng.choice(("0", "-1", "1e999", "nan", "9" * 40, "0x10", "", "1 2"))
        return f"{verb} {arg}".encode()
    args = " ".join(rng.choice(("101", "-101", "nan", "9" * 30, "1.5")) for _ in range(4))
    return f"rc {args}".encode()


def _anything(rng: random.Random) -> bytes:
    """A stranger's datagram: valid commands included."""
    if rng.random() < 0.5:
        args = " ".join(rng.choice(WILD) for _ in range(rng.randrange(5)))
        return f"{rng.choice(VERBS)} {args}".encode()
    return _garbage(rng)


def test_flood_leaves_server_answering_and_drone_still(server):
    rng = random.Random(16)
    owner, stranger = Client(server.port), Client(server.port)
    try:
        assert owner.ask("command") == "ok"
        before = server.drone.state.position_in_world.copy()
        t0 = time.monotonic()
        for i in range(FLOOD):
            (owner if i % 2 else stranger).send(_garbage(rng) if i % 2 else _anything(rng))
            if i % 50 == 49:
                deadline = time.monotonic() + 2.0
                while server.datagrams < i + 2 and time.monotonic() < deadline:  # +1: 'command'
                    time.sleep(0.001)
                owner.drain()
                stranger.drain()
        deadline = time.monotonic() + 3.0
        while server.datagrams < FLOOD + 1 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert server.datagrams >= FLOOD + 1
        _alive(server)
        assert owner.ask_after_flood("battery?") == "100"
        assert stranger.ask_after_flood("battery?") == NOT_CONTROLLER
        d = server.drone
        assert not d.flying and not d.armed and server.pending is None
        np.testing.assert_allclose(d.state.position_in_world, before, atol=1e-9)
        assert server.refused_datagrams >= FLOOD // 2
        assert time.monotonic() - t0 < 20.0
    finally:
        owner.close()
        stranger.close()


def test_non_ascii_after_command_is_answered_error(server):
    """One non-ASCII byte after ``command`` killed the server thread (UnicodeEncodeError)."""
    c = Client(server.port)
    try:
        assert c.ask("command") == "ok"
        assert c.ask(b"battery?\xff") == "error Not an ASCII command"
        assert c.ask(b"\xe9mergency") == "error Not an ASCII command"
        assert c.ask(b"up " + b"9" * MAX_COMMAND_BYTES) == "error Command too long"
        assert c.ask("battery?") == "100"
        _alive(server)
    finally:
        c.close()


def test_second_client_cannot_land_or_stop_the_drone(server):
    """A client that never sent ``command`` could send ``emergency`` and drop the drone."""
    owner, other = Client(server.port, timeout=5.0), Client(server.port)
    try:
        assert owner.ask("command") == "ok"
        assert owner.ask("takeoff") == "ok"
        for text in ("emergency", "land", "rc 0 0 -100 0", "command", "stop"):
            assert other.ask(text) == NOT_CONTROLLER
        time.sleep(0.2)
        assert server.drone.flying and server.drone.armed
        assert owner.ask("height?") == "8dm"
        assert owner.ask("land") == "ok"
    finally:
        owner.close()
        other.close()


def test_silent_controller_can_be_taken_over():
    s = SimTelloServer(SimDrone(), "127.0.0.1", 0, 0, client_timeout=0.2).start()
    first, second = Client(s.port), Client(s.port)
    try:
        assert first.ask("command") == "ok"
        assert second.ask("command") == NOT_CONTROLLER
        time.sleep(0.3)
        assert second.ask("command") == "ok"
        assert first.ask("battery?") == NOT_CONTROLLER
    finally:
        first.close()
        second.close()
        s.stop()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"state_port": 70000}, r"state port must be an integer in 0\.\.65535"),
        ({"port": 70000}, r"command port must be an integer in 0\.\.65535"),
        ({"port": -1}, r"command port must be"),
        ({"host": "0.0.0.0"}, "host '0.0.0.0' is not loopback"),
        ({"host": "192.168.10.1"}, "is not loopback"),
    ],
)
def test_bad_host_or_port_is_refused_at_construction(kwargs, message):
    """``--state-port 70000`` was accepted and killed the server at the first command."""
    args = {"host": "127.0.0.1", "port": 0, "state_port": 0, **kwargs}
    with pytest.raises(ConfigError, match=message):
        SimTelloServer(SimDrone(), args["host"], args["port"], args["state_port"])


def test_non_loopback_source_is_ignored(server):
    """Fake address tuple; ``_send`` records instead of sending."""
    sent = []
    server._send = lambda text, addr: sent.append((text, addr))
    with server._lock:
        server._on_datagram(b"command", ("192.168.10.2", 8889))
        server._on_datagram(b"emergency", ("10.0.0.7", 1234))
    assert sent == [] and server.client is None and server.foreign_datagrams == 2


def test_command_text():
    assert command_text(b" takeoff\r\n") == ("takeoff", "")
    assert command_text(b"rc 1 2 3 4\x00") == ("", "Not an ASCII command")
    assert command_text(b"a" * (MAX_COMMAND_BYTES + 1)) == ("", "Command too long")
