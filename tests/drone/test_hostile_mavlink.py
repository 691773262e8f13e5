"""The simulated MAVLink vehicle under hostile input: floods, NaN commands, loopback only.

Seeded and bounded: every datagram goes to a vehicle on 127.0.0.1 at an
ephemeral port, from a socket bound to 127.0.0.1; the non-loopback source
filter is tested with fake address tuples, never with real traffic.
"""

from __future__ import annotations

import math
import random
import time

import numpy as np
import pytest

from cubix_mission.cli import main
from cubix_mission.errors import ConfigError
from drone.loopback import is_loopback_source, parse_udp_url
from sim.drones import SimDrone
from sim.mavlink_vehicle import SimMavlinkVehicle
from tests.drone.hostile import (
    NASTY,
    Sender,
    command_int,
    command_long,
    encoder,
    hostile_command,
    hostile_message,
    m,
    messages,
    mutate,
    pack,
    random_bytes,
)

FLOOD = 10_000  #: hostile datagrams of the unsigned flood


@pytest.fixture
def vehicle():
    v = SimMavlinkVehicle(SimDrone(rng=np.random.default_rng(1))).start()
    yield v
    v.stop()


def _round_trip(vehicle, sender: Sender, mav, timeout: float = 2.0) -> tuple:
    """REQUEST_MESSAGE(HEARTBEAT): the ACCEPTED ack and the heartbeat that follows."""
    sender.drain()
    sender.send(command_long(mav, m.MAV_CMD_REQUEST_MESSAGE, (0, 0, 0, 0, 0, 0, 0)))
    ack = hb = None
    deadline = time.monotonic() + timeout
    while (ack is None or hb is None) and time.monotonic() < deadline:
        time.sleep(0.01)
        for msg in messages(encoder(), sender.drain()):
            if msg.get_type() == "COMMAND_ACK" and msg.command == m.MAV_CMD_REQUEST_MESSAGE:
                ack = msg
            elif msg.get_type() == "HEARTBEAT" and ack is not None:
                hb = msg
    return ack, hb


def _alive(vehicle) -> None:
    assert vehicle._thread.is_alive()
    assert vehicle.handler_errors == 0 and vehicle.loop_errors == 0


# -- the flood ------------------------------------------------------------------------


def test_flood_of_hostile_datagrams_leaves_vehicle_answering(vehicle):
    rng = random.Random(14)
    mav = encoder()
    sender = Sender(vehicle.port)
    valid = [hostile_command(rng, mav) for _ in range(50)] + [
        hostile_message(rng, mav) for _ in range(50)
    ]
    before = vehicle.snapshot()
    t0 = time.monotonic()
    try:
        for i in range(FLOOD):
            kind = i % 4
            if kind == 0:
                data = random_bytes(rng)
            elif kind == 1:
                data = mutate(rng, rng.choice(valid))
            elif kind == 2:
                data = hostile_command(rng, mav)
            else:
                data = hostile_message(rng, mav)
            sender.send(data)
            if sender.sent % 100 == 0:
                sender.pace(lambda: vehicle.endpoint.datagrams)
        sender.pace(lambda: vehicle.endpoint.datagrams)
        elapsed = time.monotonic() - t0
        assert sender.sent == FLOOD and vehicle.endpoint.datagrams >= FLOOD
        assert vehicle.endpoint.bad_packets > 1000  # the garbage was seen and dropped
        assert vehicle.commands.refused > 1000  # the nasty commands were answered, not obeyed
        _alive(vehicle)
        ack, hb = _round_trip(vehicle, sender, mav)
        assert ack is not None and ack.result == m.MAV_RESULT_ACCEPTED and hb is not None
        after = vehicle.snapshot()
        assert not after["armed"] and not after["flying"]
        np.testing.assert_array_equal(after["position_in_world"], before["position_in_world"])
        assert all(x == -1.0 or 0.005 <= x <= 1e3 for x in vehicle.intervals.values())
        assert elapsed < 20.0
    finally:
        sender.close()


# -- the reported cases, one test each ------------------------------------------------

_NAN_CASES = [
    (cmd, value, form)
    for cmd in (m.MAV_CMD_DO_SET_MODE, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_CMD_REQUEST_MESSAGE)
    for value in (math.nan, math.inf, -math.inf)
    for form in ("long", "int")
]


@pytest.mark.parametrize(("command", "value", "form"), _NAN_CASES)
def test_nan_inf_param_is_denied_and_loop_goes_on(vehicle, command, value, form):
    """DO_SET_MODE / SET_MESSAGE_INTERVAL / REQUEST_MESSAGE with NaN or +-inf used to stop
    the loop for good (``cannot convert float NaN to integer``)."""
    mav, sender = encoder(), Sender(vehicle.port)
    try:
        build = command_long if form == "long" else command_int
        sender.send(build(mav, command, (value, value, value, 0, 0, 0, 0)))
        deadline, ack = time.monotonic() + 2.0, None
        while ack is None and time.monotonic() < deadline:
            time.sleep(0.01)
            acks = [x for x in messages(encoder(), sender.drain()) if x.get_type() == "COMMAND_ACK"]
            ack = next((x for x in acks if x.command == command), None)
        assert ack is not None and ack.result == m.MAV_RESULT_DENIED
        _alive(vehicle)
        ack, hb = _round_trip(vehicle, sender, mav)
        assert ack.result == m.MAV_RESULT_ACCEPTED and hb is not None
    finally:
        sender.close()


def test_handler_exception_is_answered_failed_and_counted(vehicle):
    """A handler that raises (here: the drone refuses to arm) gets FAILED, the loop lives."""

    def broken_arm():
        raise RuntimeError("motor controller fault")

    vehicle.drone.arm = broken_arm
    mav, sender = encoder(), Sender(vehicle.port)
    try:
        sender.send(command_long(mav, m.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0)))
        deadline, acks = time.monotonic() + 2.0, []
        while not acks and time.monotonic() < deadline:
            time.sleep(0.01)
            acks = [x for x in messages(encoder(), sender.drain()) if x.get_type() == "COMMAND_ACK"]
        assert acks[0].result == m.MAV_RESULT_FAILED
        assert vehicle.handler_errors == 1 and vehicle._thread.is_alive()
        ack, _ = _round_trip(vehicle, sender, mav)
        assert ack.result == m.MAV_RESULT_ACCEPTED
    finally:
        sender.close()


@pytest.mark.parametrize("value", NASTY)
def test_arm_disarm_with_nasty_params_never_arms(vehicle, value):
    mav, sender = encoder(), Sender(vehicle.port)
    try:
        for p2 in (0.0, value):
            sender.send(
                command_long(mav, m.MAV_CMD_COMPONENT_ARM_DISARM, (value, p2, 0, 0, 0, 0, 0))
            )
        sender.pace(lambda: vehicle.endpoint.datagrams)
        ack, _ = _round_trip(vehicle, sender, mav)
        assert ack.result == m.MAV_RESULT_ACCEPTED
        assert not vehicle.snapshot()["armed"]
        _alive(vehicle)
    finally:
        sender.close()


def test_udpout_vehicle_binds_loopback_only():
    """``--url udpout:127.0.0.1:P`` bound 0.0.0.0 (any interface could command it)."""
    listener = Sender(0)  # a stand-in ground station on loopback
    gcs_port = listener.sock.getsockname()[1]
    v = SimMavlinkVehicle(SimDrone(), f"udpout:127.0.0.1:{gcs_port}").start()
    try:
        assert v.endpoint.sock.getsockname()[0] == "127.0.0.1"
        deadline, got = time.monotonic() + 3.0, []
        while not got and time.monotonic() < deadline:
            time.sleep(0.05)
            got = [x for x in messages(encoder(), listener.drain()) if x.get_type() == "HEARTBEAT"]
        assert got  # it still serves its ground station
    finally:
        v.stop()
        listener.close()


@pytest.mark.parametrize(
    "url",
    ["udpin:0.0.0.0:14540", "udpout:192.168.1.10:14550", "udpin:10.0.0.1:0", "tcp:127.0.0.1:5760"],
)
def test_non_loopback_url_is_refused(url):
    with pytest.raises(ConfigError, match="not loopback|is not udpin"):
        SimMavlinkVehicle(SimDrone(), url)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--link", "mavlink", "--url", "udpin:0.0.0.0:0"], "host '0.0.0.0' is not loopback"),
        (["--link", "mavlink", "--url", "udpin:127.0.0.1:70000"], r"in 0\.\.65535"),
        (["--link", "mavlink", "--url", "udpout:127.0.0.1:0"], r"in 1\.\.65535"),
        (["--link", "tello", "--state-port", "70000"], r"--state-port must be .* 1\.\.65535"),
        (["--link", "tello", "--port", "-1"], r"--port must be .* 0\.\.65535"),
        (["--link", "tello", "--host", "0.0.0.0"], "host '0.0.0.0' is not loopback"),
    ],
)
def test_cli_refuses_bad_endpoint_with_exit_2(capsys, argv, message):
    assert main(["sim-drone", *argv, "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    assert pytest.importorskip("re").search(message, err)


def test_source_filter_drops_non_loopback_addresses():
    """Fake address tuples only: no datagram is sent to another interface."""
    assert is_loopback_source(("127.0.0.1", 14540)) and is_loopback_source(("127.3.2.1", 1))
    for addr in (("192.168.1.5", 14550), ("10.0.0.1", 1), ("0.0.0.0", 1), ("::1", 1), (), None):
        assert not is_loopback_source(addr)
    assert parse_udp_url("udp:localhost:0", "x") == ("udpin", "127.0.0.1", 0)
    v = SimMavlinkVehicle(SimDrone(), "udpout:127.0.0.1:14599").start()
    try:
        e = v.endpoint
        assert e.accepts_source(("127.0.0.1", 14599))
        assert not e.accepts_source(("127.0.0.1", 14598))  # not the ground station named
        assert not e.accepts_source(("192.168.1.5", 14599))
    finally:
        v.stop()


# -- the mission protocol -------------------------------------------------------------


def _replies(sender: Sender, kind: str, duration: float, want: int = 0) -> list:
    """The replies of ``kind`` heard for ``duration`` [s]; with ``want``, until that many
    arrived (at most 10 s: a loaded machine may be slow to answer) and ``duration`` more
    for any surplus."""
    out, start = [], time.monotonic()
    deadline = start + duration
    while time.monotonic() < deadline:
        time.sleep(0.02)
        out += [x for x in messages(encoder(), sender.drain()) if x.get_type() == kind]
        if len(out) < want and time.monotonic() < start + 10.0:
            deadline = time.monotonic() + duration
    return out


def _until(condition, timeout: float = 10.0) -> bool:
    """Wait for ``condition()`` (the vehicle's thread handles what it received)."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.005)
    return condition()


def _item(mav, seq: int, z: float = 1.0) -> bytes:
    return pack(mav, mav.mission_item_int_encode(1, 1, seq, 6, 22, 0, 1, 0, 0, 0, 0, 0, 0, z))


def test_mission_count_65535_is_refused_no_space(vehicle):
    mav, sender = encoder(), Sender(vehicle.port)
    try:
        sender.send(pack(mav, mav.mission_count_encode(1, 1, 65535, 0)))
        acks = _replies(sender, "MISSION_ACK", 0.3, want=1)
        assert [a.type for a in acks] == [m.MAV_MISSION_NO_SPACE]
        assert vehicle.mission._upload is None and vehicle.mission.items == []
        _alive(vehicle)
    finally:
        sender.close()


def test_mission_item_never_requested_is_ignored(vehicle):
    mav, sender = encoder(), Sender(vehicle.port)
    try:
        sender.send(_item(mav, 0))  # no upload running
        sender.send(pack(mav, mav.mission_count_encode(1, 1, 2, 0)))
        for seq in (5, 1, 65535, 1):  # never requested (0 is)
            sender.send(_item(mav, seq))
        sender.pace(lambda: vehicle.endpoint.datagrams)
        assert _until(lambda: vehicle.mission.ignored == 5)
        assert len(vehicle.mission._upload["items"]) == 0
        sender.send(_item(mav, 0))
        sender.send(_item(mav, 1))
        acks = _replies(sender, "MISSION_ACK", 0.3, want=1)
        assert [a.type for a in acks] == [m.MAV_MISSION_ACCEPTED]
        assert len(vehicle.mission.items) == 2
        _alive(vehicle)
    finally:
        sender.close()


def test_request_for_missing_item_gets_invalid_sequence(vehicle):
    mav, sender = encoder(), Sender(vehicle.port)
    try:
        for seq in (0, 1, 65535):
            sender.send(pack(mav, mav.mission_request_int_encode(1, 1, seq, 0)))
        sender.send(pack(mav, mav.mission_request_encode(1, 1, 3, 0)))
        acks = _replies(sender, "MISSION_ACK", 0.3, want=4)
        assert [a.type for a in acks] == [m.MAV_MISSION_INVALID_SEQUENCE] * 4
        assert not _replies(sender, "MISSION_ITEM_INT", 0.05)
        _alive(vehicle)
    finally:
        sender.close()


def test_abandoned_upload_is_retried_then_cancelled(vehicle):
    """A client that stops answering gets each request 1 + RETRIES times, then a cancel."""
    from sim.mavlink_mission import RETRIES, RETRY_S

    mav, sender = encoder(), Sender(vehicle.port)
    try:
        sender.send(pack(mav, mav.mission_count_encode(1, 1, 3, 0)))
        got, deadline = [], time.monotonic() + RETRY_S * (RETRIES + 3)
        while time.monotonic() < deadline and not any(x.get_type() == "MISSION_ACK" for x in got):
            time.sleep(0.05)
            got += [
                x
                for x in messages(encoder(), sender.drain())
                if x.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")
            ]
        kinds = [x.get_type() for x in got]
        assert kinds == ["MISSION_REQUEST_INT"] * (1 + RETRIES) + ["MISSION_ACK"]
        assert got[-1].type == m.MAV_MISSION_OPERATION_CANCELLED
        assert vehicle.mission._upload is None
        _alive(vehicle)
    finally:
        sender.close()


def test_flood_of_nasty_mission_and_ftp_messages(vehicle):
    rng, mav, sender = random.Random(18), encoder(), Sender(vehicle.port)
    try:
        for i in range(3000):
            f = [rng.choice(NASTY) for _ in range(5)]
            seq, kind = rng.randrange(65536), rng.choice((0, 1, 2, 255, 7))
            choice = i % 6
            if choice == 0:
                msg = mav.mission_count_encode(1, 1, rng.choice((0, 1, 3, 200, 201, 65535)), kind)
            elif choice == 1:
                msg = mav.mission_item_int_encode(
                    1, 1, rng.choice((0, 1, seq)), rng.randrange(256),
                    rng.choice((16, 21, 22, 189, seq)), 0, 1, *f[:4],
                    rng.getrandbits(31), -rng.getrandbits(31), f[4], kind,
                )  # fmt: skip
            elif choice == 2:
                msg = mav.mission_item_encode(
                    1, 1, rng.choice((0, seq)), 3, 16, 0, 1, *f[:4], f[4], f[0], f[1], kind
                )
            elif choice == 3:
                msg = mav.mission_request_int_encode(1, 1, seq, kind)
            elif choice == 4:
                msg = mav.mission_set_current_encode(1, 1, seq)
            else:
                msg = mav.file_transfer_protocol_encode(
                    rng.randrange(2), 1, 1, [rng.randrange(256) for _ in range(251)]
                )
            sender.send(pack(mav, msg))
            if sender.sent % 100 == 0:
                sender.pace(lambda: vehicle.endpoint.datagrams)
        sender.pace(lambda: vehicle.endpoint.datagrams)
        assert vehicle.endpoint.datagrams >= 3000
        _alive(vehicle)
        assert len(vehicle.mission.items) <= 200 and not vehicle.snapshot()["armed"]
        ack, hb = _round_trip(vehicle, sender, mav)
        assert ack.result == m.MAV_RESULT_ACCEPTED and hb is not None
    finally:
        sender.close()
