"""MavlinkLink against the simulated PX4 vehicle on loopback, and the frame conversions.

Every socket is on 127.0.0.1 with an OS-chosen port; every wait is bounded.
"""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest

from cubix_mission.errors import ConfigError, LinkError, LinkTimeout
from drone.link import DroneLink
from drone.mavlink import MavlinkLink
from drone.mavlink_protocol import (
    VELOCITY_YAW_RATE_MASK,
    Px4AutoMode,
    Px4MainMode,
    frd_from_flu,
    mavlink2,
    ned_from_odom,
    odom_from_ned,
    open_connection,
    px4_custom_mode,
    px4_modes_from_custom,
    rpy_frd_from_flu,
    vector_odom_from_ned,
)
from sim.drones import SimDrone, SimDroneConfig
from sim.mavlink_vehicle import SimMavlinkVehicle

m = mavlink2
FAST = SimDroneConfig(land_speed=1.0, takeoff_speed=1.0)


def _wait(predicate, timeout: float, what: str) -> float:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"{what} not reached within {timeout} s")
        time.sleep(0.02)
    return time.monotonic() - t0


def _link(vehicle, **kw) -> MavlinkLink:
    options = {"connect_timeout": 3.0, "takeoff_height": 0.6, "takeoff_speed": 0.8}
    return MavlinkLink(f"udpout:127.0.0.1:{vehicle.port}", **{**options, **kw})


@pytest.fixture
def vehicle():
    v = SimMavlinkVehicle(
        SimDrone(
            (1.0, 2.0, 0.0), yaw_in_world=math.pi / 2, config=FAST, rng=np.random.default_rng(3)
        ),
        params={"COM_DISARM_LAND": 0.2},
    ).start()
    yield v
    v.stop()


# -- frames and encodings (independent hand computations) ----------------------------


def test_px4_custom_mode_matches_px4_values():
    assert px4_custom_mode(Px4MainMode.OFFBOARD) == 393216  # 6 << 16
    assert px4_custom_mode(Px4MainMode.AUTO, Px4AutoMode.LOITER) == 50593792
    assert px4_modes_from_custom(50593792) == (4, 3)
    assert VELOCITY_YAW_RATE_MASK == 0b0000_0101_1100_0111 == 1479
    with pytest.raises(ConfigError, match="PX4 main/sub modes are bytes"):
        px4_custom_mode(300)


def test_flu_frd_and_attitude():
    np.testing.assert_array_equal(frd_from_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    # nose down (FLU pitch +0.1 about y-left) is FRD pitch -0.1; yaw CCW +0.3 is CW -0.3
    assert rpy_frd_from_flu(0.2, 0.1, 0.3) == (0.2, -0.1, -0.3)


def test_odom_from_ned_facing_east():
    # At takeoff the vehicle faces east (NED yaw +90 deg). Flying 1 m north puts it
    # 1 m to its left: odom +y. Climbing 2 m (NED z -2) is odom z +2.
    origin = np.array([5.0, -3.0, -0.5])
    p, yaw = odom_from_ned(origin + [1.0, 0.0, -2.0], math.pi / 2, origin, math.pi / 2)
    np.testing.assert_allclose(p, [0.0, 1.0, 2.0], atol=1e-12)
    assert yaw == pytest.approx(0.0)
    # turning to face north (NED yaw 0) is a left (CCW) turn of 90 deg
    _, yaw = odom_from_ned(origin, 0.0, origin, math.pi / 2)
    assert yaw == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(
        vector_odom_from_ned([0.0, 1.0, 0.0], math.pi / 2), [1, 0, 0], atol=1e-12
    )
    rng = np.random.default_rng(7)
    for _ in range(20):
        q, psi = rng.normal(size=3), rng.uniform(-3, 3)
        back, back_yaw = ned_from_odom(*odom_from_ned(q, psi, origin, 0.4), origin, 0.4)
        np.testing.assert_allclose(back, q, atol=1e-12)
        assert math.remainder(back_yaw - psi, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_link_is_a_drone_link_and_needs_connect():
    link = MavlinkLink("udpout:127.0.0.1:9")
    assert isinstance(link, DroneLink)
    with pytest.raises(LinkError, match="not connected; call connect"):
        link.takeoff()
    with pytest.raises(ConfigError, match="setpoint_rate_hz must be >= 20 Hz"):
        MavlinkLink("udpin:127.0.0.1:0", setpoint_rate_hz=10.0)
    with pytest.raises(ConfigError, match="is not one of udpin:HOST:PORT"):
        open_connection("http://x", source_system=1, source_component=1)


# -- flights -----------------------------------------------------------------------


@pytest.mark.slow
def test_force_disarm_in_the_air_drops_the_drone(vehicle):
    """The drone the vehicle flies is the missions' model: motors off in the air, it
    falls (the old stand-in model disarmed at 1 m stayed up and reported not flying)."""
    from sim.mavlink_commands import FORCE_DISARM

    link = _link(vehicle)
    link.connect()
    try:
        link.takeoff()
        drone = vehicle.drone
        height = drone.state.position_in_world[2]
        assert height == pytest.approx(0.6, abs=0.08) and drone.flying
        link.command_long(m.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM)
        fastest, t0 = 0.0, time.monotonic()
        # until touchdown ends the fall (``flying`` turns false already below 1 mm)
        while drone.phase != "idle" and time.monotonic() - t0 < 2.0:
            fastest = max(fastest, -float(drone.state.velocity_in_world[2]))
            time.sleep(0.004)
        assert not drone.flying and not drone.armed and drone.phase == "idle"
        assert drone.state.position_in_world[2] == 0.0
        # a free fall: up to sqrt(2 g h) = 3.4 m/s before impact (a landing is 1 m/s)
        assert 2.5 < fastest <= math.sqrt(2 * 9.80665 * height) + 1e-9
    finally:
        link.close()


def test_fly_takeoff_move_turn_land(vehicle):
    link = _link(vehicle)
    link.connect()
    try:
        assert link.vehicle == (1, 1)
        assert link.flavour.value == "px4"
        start = vehicle.snapshot()["position_in_world"]
        link.takeoff()
        snap = vehicle.snapshot()
        assert snap["main_mode"] == Px4MainMode.OFFBOARD and snap["armed"]
        assert snap["position_in_world"][2] == pytest.approx(0.6, abs=0.08)
        # the drone faces world +y: body forward and left are world +y and -x
        n0 = vehicle.setpoints_received
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.5:
            link.send_velocity(np.array([0.4, 0.2, 0.0]), 0.0)
            time.sleep(0.05)
        rate = (vehicle.setpoints_received - n0) / (time.monotonic() - t0)
        moved = vehicle.snapshot()["position_in_world"] - start
        assert moved[1] > 0.35 and moved[0] < -0.15, moved
        assert abs(moved[1] / moved[0]) == pytest.approx(2.0, rel=0.2)
        assert rate >= 20.0
        s = link.state()
        assert s.ok and s.flying and s.armed
        np.testing.assert_allclose(s.position_in_odom[:2], [moved[1], -moved[0]], atol=0.05)
        yaw0 = vehicle.snapshot()["yaw_in_world"]
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            link.send_velocity(np.zeros(3), 0.5)  # CCW
            time.sleep(0.05)
        turned = vehicle.snapshot()["yaw_in_world"] - yaw0
        assert 0.3 < turned < 0.6
        assert link.state().yaw_in_odom == pytest.approx(turned, abs=0.05)
        link.land()
        snap = vehicle.snapshot()
        assert not snap["flying"] and not snap["armed"]
        assert snap["position_in_world"][2] == pytest.approx(0.0, abs=1e-9)
        assert not link.state().flying
    finally:
        link.close()


def test_vehicle_stopped_mid_flight_faults_within_3_s(vehicle):
    link = _link(vehicle)
    link.connect()
    try:
        link.takeoff()
        vehicle.stop()
        t_stop = time.monotonic()
        _wait(lambda: link.fault is not None, 4.0, "link fault")
        assert time.monotonic() - t_stop <= 3.1
        assert "heartbeat lost" in link.fault
        assert not link.state().ok
        with pytest.raises(LinkError, match="faulted: vehicle 1/1 heartbeat lost"):
            link.send_velocity(np.zeros(3), 0.0)
    finally:
        link.close()


def test_refusals_are_clear_errors(vehicle):
    link = _link(vehicle)
    link.connect()
    try:
        t0 = time.monotonic()
        with pytest.raises(
            LinkError, match="refused MAV_CMD_DO_REPOSITION: MAV_RESULT_UNSUPPORTED"
        ):
            link.command_long(m.MAV_CMD_DO_REPOSITION)
        with pytest.raises(LinkError, match="refused MAV_CMD_NAV_TAKEOFF: MAV_RESULT_DENIED"):
            link.command_long(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, math.nan)
        # OFFBOARD before any setpoint: PX4 refuses
        with pytest.raises(LinkError, match="DO_SET_MODE: MAV_RESULT_TEMPORARILY_REJECTED"):
            link.set_offboard_mode()
        assert time.monotonic() - t0 < 1.0  # answered, not timed out
        vehicle.drone.battery = 0.05
        with pytest.raises(
            LinkError, match=r"ARM_DISARM: MAV_RESULT_DENIED \(Arming denied: battery"
        ):
            link.takeoff()
        assert not vehicle.snapshot()["armed"]
        assert link.state().ok  # a refusal is no link fault
    finally:
        link.close()


def test_offboard_stream_loss_holds_then_lands():
    vehicle = SimMavlinkVehicle(
        SimDrone(config=FAST), params={"COM_OF_LOSS_T": 0.3, "SIM_OBL_HOLD_T": 0.6}
    ).start()
    link = _link(vehicle)
    try:
        link.connect()
        link.takeoff()
        link.close()  # the setpoint stream stops
        _wait(lambda: vehicle.snapshot()["sub_mode"] == Px4AutoMode.LOITER, 1.0, "hold")
        z_hold = vehicle.snapshot()["position_in_world"][2]
        assert z_hold > 0.5
        _wait(lambda: vehicle.snapshot()["sub_mode"] == Px4AutoMode.LAND, 1.5, "land")
        _wait(lambda: not vehicle.snapshot()["flying"], 3.0, "touchdown")
    finally:
        link.close()
        vehicle.stop()


def _silent_autopilot(port_box: list, stop: threading.Event) -> None:
    """Heartbeats like an autopilot but never acknowledges a command."""
    conn = open_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
    port_box.append(conn.port.getsockname()[1])
    while not stop.wait(0.2):
        conn.mav.heartbeat_send(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 0, 0, 3)
        while conn.recv_msg() is not None:
            pass
    conn.close()


def test_unanswered_commands_time_out_bounded():
    box, stop = [], threading.Event()
    thread = threading.Thread(target=_silent_autopilot, args=(box, stop), daemon=True)
    thread.start()
    _wait(lambda: box, 2.0, "fake autopilot")
    link = MavlinkLink(f"udpout:127.0.0.1:{box[0]}", connect_timeout=3.0, command_timeout=0.3)
    try:
        link.connect()  # the message-interval requests go unanswered too, bounded
        t0 = time.monotonic()
        with pytest.raises(
            LinkTimeout, match="ARM_DISARM: no COMMAND_ACK from vehicle 1/1 after 3 tries"
        ):
            link.arm()
        assert 0.85 < time.monotonic() - t0 < 1.5
    finally:
        link.close()
        stop.set()
        thread.join(2.0)


def test_connect_without_vehicle_times_out():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as quiet:
        quiet.bind(("127.0.0.1", 0))
        link = MavlinkLink(f"udpout:127.0.0.1:{quiet.getsockname()[1]}", connect_timeout=0.5)
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout, match="no autopilot heartbeat on udpout:127.0.0.1"):
            link.connect()
        assert time.monotonic() - t0 < 1.5
        assert link.fault is None  # closed again
