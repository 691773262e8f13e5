"""A bare pymavlink ground station for the simulated vehicle's tests (loopback, bounded)."""

from __future__ import annotations

import contextlib
import math
import time

import pytest

from drone.mavlink_protocol import mavlink2, open_connection
from sim.mavlink_vehicle import EARTH_RADIUS

m = mavlink2


class Gcs:
    """System 255 / component 190 on ``udpout:127.0.0.1:PORT``; keeps every message seen."""

    def __init__(self, port: int) -> None:
        self.conn = open_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
        )
        self.mav = self.conn.mav
        self.seen: list = []
        self.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 4)

    def close(self) -> None:
        self.conn.close()

    def recv(self, kind: str, timeout: float = 2.0, **fields):
        """The next ``kind`` message with these field values (AssertionError after ``timeout``)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            self.seen.append(msg)
            if msg.get_type() == kind and all(getattr(msg, k) == v for k, v in fields.items()):
                return msg
        raise AssertionError(f"no {kind} {fields} within {timeout} s")

    def quiet(self, kind: str, duration: float) -> list:
        """Every ``kind`` message within ``duration`` [s]."""
        out, deadline = [], time.monotonic() + duration
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None:
                self.seen.append(msg)
                if msg.get_type() == kind:
                    out.append(msg)
        return out

    def texts(self) -> list[str]:
        return [x.text for x in self.seen if x.get_type() == "STATUSTEXT"]

    def command(self, command: int, *params: float, timeout: float = 2.0):
        p = (list(params) + [0.0] * 7)[:7]
        self.mav.command_long_send(1, 1, command, 0, *p)
        return self.recv("COMMAND_ACK", timeout, command=command)

    def upload(self, items: list[tuple], integer: bool = True):
        """Upload ``(command, frame, lat_e7, lon_e7, z, param1, param2)`` items; the MISSION_ACK."""
        self.mav.mission_count_send(1, 1, len(items), 0)
        for _ in range(len(items)):
            req = self.recv("MISSION_REQUEST_INT")
            command, frame, x, y, z, p1, p2 = items[req.seq]
            if integer:
                self.mav.mission_item_int_send(
                    1, 1, req.seq, frame, command, 0, 1, p1, p2, 0, math.nan, x, y, z
                )
            else:
                self.mav.mission_item_send(
                    1, 1, req.seq, frame, command, 0, 1, p1, p2, 0, math.nan, x * 1e-7, y * 1e-7, z
                )
        return self.recv("MISSION_ACK")

    def download(self) -> list:
        self.mav.mission_request_list_send(1, 1, 0)
        count = self.recv("MISSION_COUNT").count
        items = []
        for seq in range(count):
            self.mav.mission_request_int_send(1, 1, seq, 0)
            items.append(self.recv("MISSION_ITEM_INT", seq=seq))
        self.mav.mission_ack_send(1, 1, m.MAV_MISSION_ACCEPTED, 0)
        return items


def lat_lon_e7(home, north: float, east: float) -> tuple[int, int]:
    """lat, lon [deg 1e7] of a point ``north``, ``east`` [m] of ``home`` (flat earth)."""
    lat0, lon0, _ = home
    lat = lat0 + math.degrees(north / EARTH_RADIUS)
    lon = lon0 + math.degrees(east / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


@contextlib.contextmanager
def mavsdk_system(port: int):
    """A MAVSDK ground station on ``udpout://127.0.0.1:PORT`` and the autopilot it found
    within 5 s (the test skips without MAVSDK 4); the SDK is destroyed on the way out."""
    mavsdk = pytest.importorskip("mavsdk", minversion="4.0")
    sdk = mavsdk.Mavsdk(
        mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    )
    try:
        assert sdk.add_any_connection(f"udpout://127.0.0.1:{port}") == 0
        system = sdk.first_autopilot(5.0)
        assert system is not None
        yield system
    finally:
        sdk.destroy()
