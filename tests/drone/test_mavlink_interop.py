"""Standard MAVLink tools against ``cubix-mission sim-drone``, and the vehicle's protocol surface.

Two independent clients: MAVSDK (PyPI ``mavsdk``, the native C++ library;
skipped when it is not installed) and a bare pymavlink ground station written
here from the MAVLink spec (not our link). Both talk to the CLI in a
subprocess on an OS-chosen loopback port.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time

import pytest

from drone.mavlink_protocol import mavlink2, open_connection
from sim.drones import SimDrone
from sim.mavlink_params import float_from_int32, int32_from_float
from sim.mavlink_vehicle import SimMavlinkVehicle
from tests.drone.mavlink_gcs import mavsdk_system

m = mavlink2
TELEMETRY = {
    "HEARTBEAT", "SYS_STATUS", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
    "GPS_RAW_INT", "HOME_POSITION", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "MISSION_CURRENT",
}  # fmt: skip


@pytest.fixture
def sim_drone_cli():
    """``cubix-mission sim-drone --link mavlink --url udpin:127.0.0.1:0``; yields its port."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "cubix_mission.cli", "sim-drone", "--link", "mavlink",
         "--url", "udpin:127.0.0.1:0", "--duration", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        line = proc.stdout.readline()  # the CLI prints where it serves first
        match = re.search(r"udpin:127\.0\.0\.1:(\d+)", line)
        assert match, f"unexpected first line {line!r}; stderr: {proc.stderr.read()}"
        yield int(match.group(1))
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=5.0) == 0
        assert "stopped" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)


def _recv(conn, kind: str, timeout: float = 2.0, **fields):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if msg is not None and all(getattr(msg, k) == v for k, v in fields.items()):
            return msg
    raise AssertionError(f"no {kind} {fields} within {timeout} s")


@pytest.mark.slow
def test_plain_pymavlink_ground_station_flies_cli_vehicle(sim_drone_cli):
    gcs = open_connection(
        f"udpout:127.0.0.1:{sim_drone_cli}", source_system=255, source_component=190
    )
    try:
        gcs.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        hb = _recv(gcs, "HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert (hb.type, hb.autopilot) == (m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4)
        seen, deadline = set(), time.monotonic() + 3.0
        while not seen >= TELEMETRY and time.monotonic() < deadline:
            msg = gcs.recv_match(blocking=True, timeout=0.1)
            if msg is not None:
                seen.add(msg.get_type())
        assert seen >= TELEMETRY
        status = _recv(gcs, "SYS_STATUS")
        assert status.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK
        gcs.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        assert _recv(gcs, "COMMAND_ACK", command=m.MAV_CMD_REQUEST_MESSAGE).result == 0
        version = _recv(gcs, "AUTOPILOT_VERSION")
        assert version.capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        # offboard velocity: stream, switch, arm, climb and go north
        t0 = time.monotonic()
        acks = {}
        while time.monotonic() - t0 < 3.5:
            t = time.monotonic() - t0
            vz = -0.8 if t < 2.0 else 0.0
            vx = 0.0 if t < 2.0 else 0.6
            gcs.mav.set_position_target_local_ned_send(
                0, 1, 1, m.MAV_FRAME_LOCAL_NED, 1479, 0, 0, 0, vx, 0, vz, 0, 0, 0, 0, 0
            )
            if t > 0.3 and m.MAV_CMD_DO_SET_MODE not in acks:
                gcs.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
            if m.MAV_CMD_DO_SET_MODE in acks and m.MAV_CMD_COMPONENT_ARM_DISARM not in acks:
                gcs.mav.command_long_send(
                    1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                )
            time.sleep(0.04)
            while (msg := gcs.recv_msg()) is not None:
                if msg.get_type() == "COMMAND_ACK":
                    acks[msg.command] = msg.result
        assert acks[m.MAV_CMD_DO_SET_MODE] == acks[m.MAV_CMD_COMPONENT_ARM_DISARM] == 0
        pos = _recv(gcs, "LOCAL_POSITION_NED")
        assert pos.z < -0.8 and pos.x > 0.3 and abs(pos.y) < 0.05
        hb = _recv(gcs, "HEARTBEAT")
        assert hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == 6 << 16
    finally:
        gcs.close()


def test_parameter_protocol():
    vehicle = SimMavlinkVehicle(SimDrone()).start()
    gcs = open_connection(
        f"udpout:127.0.0.1:{vehicle.port}", source_system=255, source_component=190
    )
    try:
        gcs.mav.param_request_list_send(1, 1)
        values = {}
        while len(values) < len(vehicle.params):
            msg = _recv(gcs, "PARAM_VALUE")
            values[msg.param_id] = msg
        assert {v.param_count for v in values.values()} == {len(vehicle.params)}
        assert sorted(v.param_index for v in values.values()) == list(range(len(vehicle.params)))
        sys_id = values["MAV_SYS_ID"]
        assert (
            sys_id.param_type == m.MAV_PARAM_TYPE_INT32
            and int32_from_float(sys_id.param_value) == 1
        )
        gcs.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, m.MAV_PARAM_TYPE_REAL32)
        assert _recv(gcs, "PARAM_VALUE", param_id="COM_OF_LOSS_T").param_value == 0.5
        gcs.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 1e6, m.MAV_PARAM_TYPE_REAL32)  # out of range
        assert _recv(gcs, "PARAM_VALUE", param_id="COM_OF_LOSS_T").param_value == 0.5
        gcs.mav.param_set_send(1, 1, b"MAV_SYS_ID", float_from_int32(7), m.MAV_PARAM_TYPE_INT32)
        assert int32_from_float(_recv(gcs, "PARAM_VALUE", param_id="MAV_SYS_ID").param_value) == 1
        gcs.mav.param_request_read_send(1, 1, b"", vehicle.params.index_of("MIS_TAKEOFF_ALT"))
        assert _recv(gcs, "PARAM_VALUE", param_id="MIS_TAKEOFF_ALT").param_value == 2.5
        assert vehicle.params["COM_OF_LOSS_T"] == 0.5
    finally:
        gcs.close()
        vehicle.stop()


@pytest.mark.slow
def test_mavsdk_connects_arms_and_flies_offboard(sim_drone_cli):
    pytest.importorskip("mavsdk", minversion="4.0")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed
    from mavsdk.plugins.telemetry import Telemetry

    with mavsdk_system(sim_drone_cli) as system:
        telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
        deadline = time.monotonic() + 5.0
        while not telemetry.health().is_armable and time.monotonic() < deadline:
            time.sleep(0.1)
        health = telemetry.health()
        assert health.is_armable and health.is_local_position_ok and health.is_home_position_ok
        assert telemetry.battery().remaining_percent == pytest.approx(100.0, abs=1.0)
        action.arm()
        offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -0.8, 0.0))  # up (FRD)
        offboard.start()
        time.sleep(1.5)
        offboard.set_velocity_body(VelocityBodyYawspeed(0.6, 0.0, 0.0, 0.0))  # forward
        time.sleep(1.5)
        pv = telemetry.position_velocity_ned()
        assert pv.position.down_m < -0.8
        assert pv.position.north_m > 0.4 and abs(pv.position.east_m) < 0.05
        assert telemetry.armed()
        assert not math.isnan(telemetry.position().latitude_deg)
        offboard.stop()
