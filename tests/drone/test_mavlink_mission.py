"""The simulated vehicle's mission protocol, RTL, takeoff heights, FTP and DO_LAND_START.

A bare pymavlink ground station written from the MAVLink spec
(:mod:`tests.drone.mavlink_gcs`, not our link) against an in-process vehicle
on an ephemeral loopback port. Flights are short (1 m up, 1.5 m across) so the
whole file stays within a few CPU-seconds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.drones import SimDrone
from sim.mavlink_ftp import ftp_reply
from sim.mavlink_vehicle import SimMavlinkVehicle
from tests.drone.mavlink_gcs import Gcs, lat_lon_e7, m

REL = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
TAKEOFF, WAYPOINT, LAND = m.MAV_CMD_NAV_TAKEOFF, m.MAV_CMD_NAV_WAYPOINT, m.MAV_CMD_NAV_LAND


@pytest.fixture
def vehicle():
    v = SimMavlinkVehicle(SimDrone()).start()
    yield v
    v.stop()


@pytest.fixture
def gcs(vehicle):
    g = Gcs(vehicle.port)
    yield g
    g.close()


def _mission(home, north: float = 1.5) -> list[tuple]:
    x, y = lat_lon_e7(home, north, 0.0)
    return [
        (TAKEOFF, REL, 0, 0, 1.0, 0.0, 0.0),
        (WAYPOINT, REL, x, y, 1.0, 0.0, 0.0),
        (LAND, REL, 0, 0, 0.0, 0.0, 0.0),
    ]


def test_upload_download_and_clear(vehicle, gcs):
    items = _mission(vehicle.home)
    assert gcs.upload(items).type == m.MAV_MISSION_ACCEPTED
    got = gcs.download()
    assert [(i.command, i.frame, i.x, i.y, i.z) for i in got] == [it[:5] for it in items]
    assert got[0].current == 1 and got[1].current == 0
    current = gcs.recv("MISSION_CURRENT")
    assert (current.seq, current.total) == (0, 3)
    assert current.mission_state == m.MISSION_STATE_NOT_STARTED
    # float items (MISSION_ITEM) are accepted too, and replace the mission
    assert gcs.upload(items[:2], integer=False).type == m.MAV_MISSION_ACCEPTED
    got = gcs.download()  # float32 degrees: about 4e-6 deg (0.4 m) resolution
    assert got[0].x == 0 and got[1].x == pytest.approx(items[1][2], abs=50)
    gcs.mav.mission_clear_all_send(1, 1, 0)
    assert gcs.recv("MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert gcs.download() == [] and vehicle.mission.items == []
    gcs.mav.mission_request_list_send(1, 1, 1)  # geofence: none
    assert gcs.recv("MISSION_COUNT", mission_type=1).count == 0


def test_autopilot_version_has_mission_int(vehicle, gcs):
    assert gcs.command(m.MAV_CMD_REQUEST_MESSAGE, 148).result == m.MAV_RESULT_ACCEPTED
    caps = gcs.recv("AUTOPILOT_VERSION").capabilities
    assert caps & m.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert not caps & m.MAV_PROTOCOL_CAPABILITY_FTP  # FTP is refused, not offered


@pytest.mark.parametrize(
    ("item", "result", "text"),
    [
        ((m.MAV_CMD_DO_REPOSITION, REL, 0, 0, 1.0, 0, 0), m.MAV_MISSION_UNSUPPORTED, "unsupported"),
        ((WAYPOINT, 1, 0, 0, 1.0, 0, 0), m.MAV_MISSION_UNSUPPORTED_FRAME, "frame"),  # LOCAL_NED
        ((WAYPOINT, REL, 0, 0, 1.0, 0, 0), m.MAV_MISSION_INVALID_PARAM5_X, "m from home"),
        ((TAKEOFF, REL, 0, 0, 200.0, 0, 0), m.MAV_MISSION_INVALID_PARAM7, "not in 0.2..80"),
        ((TAKEOFF, REL, 0, 0, math.nan, 0, 0), m.MAV_MISSION_INVALID_PARAM7, "height nan"),
        ((TAKEOFF, REL, 0, 0, 1.0, math.inf, 0), m.MAV_MISSION_INVALID, "infinite"),
    ],
)  # fmt: skip
def test_bad_item_ends_upload_and_keeps_old_mission(vehicle, gcs, item, result, text):
    assert gcs.upload(_mission(vehicle.home)).type == m.MAV_MISSION_ACCEPTED
    gcs.mav.mission_count_send(1, 1, 2, 0)
    assert gcs.recv("MISSION_REQUEST_INT").seq == 0
    command, frame, x, y, z, p1, p2 = item
    gcs.mav.mission_item_int_send(1, 1, 0, frame, command, 0, 1, p1, p2, 0, 0, x, y, z)
    assert gcs.recv("MISSION_ACK").type == result
    assert any(text in t for t in gcs.texts())
    assert len(vehicle.mission.items) == 3


def test_mission_flown_in_auto_mission(vehicle, gcs):
    assert gcs.upload(_mission(vehicle.home)).type == m.MAV_MISSION_ACCEPTED
    assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
    assert gcs.command(m.MAV_CMD_MISSION_START, 0).result == m.MAV_RESULT_ACCEPTED
    assert vehicle.snapshot()["sub_mode"] == 4  # AUTO.MISSION
    heights = []
    for seq in range(3):
        assert gcs.recv("MISSION_ITEM_REACHED", 10.0).seq == seq
        heights.append(vehicle.snapshot()["position_in_world"].copy())
    assert heights[0][2] == pytest.approx(1.0, abs=0.12)  # takeoff: 1 m above home
    assert heights[1][:2] == pytest.approx([1.5, 0.0], abs=0.21)  # waypoint within 0.2 m
    s = vehicle.snapshot()
    assert not s["armed"] and not s["flying"] and s["sub_mode"] == 3  # landed, holds
    assert s["position_in_world"][0] == pytest.approx(1.5, abs=0.25)
    gcs.recv("STATUSTEXT", text="Mission finished")
    assert gcs.recv("MISSION_CURRENT").mission_state == m.MISSION_STATE_COMPLETE


def test_mission_mode_needs_a_mission(vehicle, gcs):
    ack = gcs.command(m.MAV_CMD_DO_SET_MODE, 1, 4, 4)  # AUTO.MISSION
    assert ack.result == m.MAV_RESULT_DENIED and "no mission uploaded" in gcs.texts()[-1]
    gcs.upload(_mission(vehicle.home))
    assert gcs.command(m.MAV_CMD_MISSION_START, 7).result == m.MAV_RESULT_DENIED
    assert gcs.command(m.MAV_CMD_DO_SET_MODE, 1, 4, 4).result == m.MAV_RESULT_ACCEPTED
    assert not vehicle.snapshot()["armed"]  # disarmed: waits in AUTO.MISSION
    gcs.mav.mission_clear_all_send(1, 1, 0)
    assert gcs.recv("MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert vehicle.snapshot()["sub_mode"] == 3  # no mission left to fly: AUTO.LOITER


def test_takeoff_height_relative_when_below_home_amsl(vehicle, gcs):
    """MAVProxy's ``takeoff 1.0`` (COMMAND_LONG, param7 1.0) was denied as -487 m AMSL."""
    gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    ack = gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0)
    assert ack.result == m.MAV_RESULT_ACCEPTED
    assert vehicle.takeoff_height == 1.0 and "read as above home" in gcs.texts()[-1]
    ack = gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, vehicle.home[2] + 1.5)
    assert ack.result == m.MAV_RESULT_ACCEPTED and vehicle.takeoff_height == 1.5  # AMSL
    for frame, z, height in ((REL, 1.2, 1.2), (m.MAV_FRAME_GLOBAL_INT, vehicle.home[2] + 2, 2)):
        gcs.mav.command_int_send(1, 1, frame, TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0, z)
        assert gcs.recv("COMMAND_ACK", command=TAKEOFF).result == m.MAV_RESULT_ACCEPTED
        assert vehicle.takeoff_height == pytest.approx(height)
    gcs.mav.command_int_send(1, 1, m.MAV_FRAME_GLOBAL_INT, TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0, 1.0)
    assert gcs.recv("COMMAND_ACK", command=TAKEOFF).result == m.MAV_RESULT_DENIED  # AMSL 1 m


@pytest.mark.parametrize("how", ["command", "mode"])
def test_rtl_returns_home_and_lands(vehicle, gcs, how):
    vehicle.params._params["RTL_RETURN_ALT"].value = 1.2
    assert gcs.command(m.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == m.MAV_RESULT_DENIED  # landed
    x, y = lat_lon_e7(vehicle.home, 1.0, -0.7)  # fly 1.2 m away and hold there
    gcs.upload([(TAKEOFF, REL, 0, 0, 0.8, 0, 0), (WAYPOINT, REL, x, y, 0.8, 60.0, 0)])
    gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.command(m.MAV_CMD_MISSION_START, 0)
    assert gcs.recv("MISSION_ITEM_REACHED", 6.0, seq=0)
    for _ in range(100):  # the waypoint is reached (its 60 s hold is never done)
        gcs.quiet("HEARTBEAT", 0.05)
        if np.linalg.norm(vehicle.snapshot()["position_in_world"][:2] - [1.0, -0.7]) < 0.2:
            break
    ack = (
        gcs.command(m.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        if how == "command"
        else gcs.command(m.MAV_CMD_DO_SET_MODE, 1, 4, 5)
    )
    assert ack.result == m.MAV_RESULT_ACCEPTED and vehicle.snapshot()["sub_mode"] == 5
    top = 0.0
    for _ in range(200):
        gcs.quiet("HEARTBEAT", 0.05)
        s = vehicle.snapshot()
        top = max(top, s["position_in_world"][2])
        # landed, disarmed and back in AUTO.LOITER: the vehicle's loop switches the mode
        # in the iteration after the drone disarms, so a snapshot can fall between them
        if not s["flying"] and not s["armed"] and s["sub_mode"] == 3:
            break
    assert top == pytest.approx(1.2, abs=0.1)
    assert not s["flying"] and not s["armed"] and s["sub_mode"] == 3
    np.testing.assert_allclose(s["position_in_world"][:2], [0.0, 0.0], atol=0.25)


def test_do_land_start_refused_with_reason_or_jumps(vehicle, gcs):
    ack = gcs.command(m.MAV_CMD_DO_LAND_START)
    assert ack.result == m.MAV_RESULT_DENIED
    assert gcs.texts()[-1] == "DO_LAND_START denied: no such mission item"
    items = _mission(vehicle.home)
    items.insert(2, (m.MAV_CMD_DO_LAND_START, m.MAV_FRAME_MISSION, 0, 0, 0.0, 0.0, 0.0))
    assert gcs.upload(items).type == m.MAV_MISSION_ACCEPTED
    gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0.8)
    gcs.quiet("HEARTBEAT", 1.2)
    assert gcs.command(m.MAV_CMD_DO_LAND_START).result == m.MAV_RESULT_ACCEPTED
    assert vehicle.mission.current == 2 and vehicle.snapshot()["sub_mode"] == 4
    assert gcs.recv("MISSION_ITEM_REACHED", 2.0).seq == 2  # the marker, then the landing
    assert gcs.recv("MISSION_ITEM_REACHED", 6.0).seq == 3
    np.testing.assert_allclose(vehicle.snapshot()["position_in_world"][:2], 0.0, atol=0.1)


@pytest.mark.parametrize(
    ("opcode", "kind", "error"),
    [
        (4, 129, 10),
        (3, 129, 10),
        (5, 129, 4),
        (6, 129, 1),
        (99, 129, 7),
        (0, 129, 7),
        (2, 128, None),
    ],
)
def test_ftp_is_answered_with_nak(vehicle, gcs, opcode, kind, error):
    request = [0x34, 0x12, 3, opcode] + [0] * 247
    gcs.mav.file_transfer_protocol_send(0, 1, 1, request)
    reply = gcs.recv("FILE_TRANSFER_PROTOCOL").payload
    assert reply[0] | reply[1] << 8 == 0x1235 and reply[2] == 3
    assert (reply[3], reply[5]) == (kind, opcode)
    if error is not None:
        assert (reply[4], reply[12]) == (1, error)
    assert len(ftp_reply([255] * 300)) == 251 and ftp_reply([])[3] == 129  # any length
