"""Real ground-station clients fly missions and RTL on the simulated vehicle (loopback).

MAVSDK (PyPI ``mavsdk``, in the test extra): ``mission_raw`` upload, download and
start, ``action.return_to_launch``. MAVProxy (PyPI ``mavproxy``; its declared
dependencies include vtk and opencv-python, so install it with
``pip install --no-deps mavproxy``, with ``pyserial`` from the test extra; skipped
when absent): driven through its stdin (it reads commands line by line from a pipe,
no terminal needed), each command followed by a wait for its answer in MAVProxy's
output, with hard timeouts; ``wp load``, ``wp list``, ``ftp list /`` (a NAK),
``arm throttle``, ``takeoff 1.0``, ``land`` (DO_LAND_START, refused with a reason)
and RTL.

MAVProxy's ``rtl`` and ``mode RTL`` do not work with any PX4 vehicle: pymavlink's
``mode_mapping()`` gives PX4 modes as tuples that ``set_mode`` then sends as a float
(``required argument is not a float``; pymavlink 2.4.50, MAVProxy 1.8.75). On that
error the test sends the same request as MAVProxy's ``long NAV_RETURN_TO_LAUNCH``.
"""

from __future__ import annotations

import math
import queue
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from sim.drones import SimDrone
from sim.mavlink_vehicle import SimMavlinkVehicle
from tests.drone.mavlink_gcs import lat_lon_e7, mavsdk_system

pytestmark = pytest.mark.slow


@pytest.fixture
def vehicle():
    v = SimMavlinkVehicle(SimDrone()).start()
    yield v
    v.stop()


def _wait(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False


def test_mavsdk_mission_raw_and_return_to_launch(vehicle):
    pytest.importorskip("mavsdk", minversion="4.0")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw

    with mavsdk_system(vehicle.port) as system:
        mission, action = MissionRaw(system), Action(system)
        x, y = lat_lon_e7(vehicle.home, 1.0, 0.0)
        items = [
            MissionItem(0, 6, 22, 1, 1, 0, 0, 0, math.nan, 0, 0, 1.0, 0),  # takeoff 1 m
            MissionItem(1, 6, 16, 0, 1, 30.0, 0, 0, math.nan, x, y, 1.0, 0),  # 1 m N, hold
        ]
        mission.upload_mission(items)  # raises MissionRawError unless ACCEPTED
        got = mission.download_mission()
        assert [(i.seq, i.command, i.x, i.y, i.z) for i in got] == [
            (0, 22, 0, 0, 1.0),
            (1, 16, x, y, 1.0),
        ]
        action.arm()
        mission.start_mission()
        at_waypoint = _wait(
            lambda: np.linalg.norm(vehicle.snapshot()["position_in_world"] - [1, 0, 1]) < 0.25,
            8.0,
        )
        assert at_waypoint and vehicle.snapshot()["sub_mode"] == 4  # AUTO.MISSION
        assert mission.mission_progress().current == 1
        action.return_to_launch()
        assert vehicle.snapshot()["sub_mode"] == 5  # AUTO.RTL
        # disarmed on touchdown, then back to AUTO.LOITER on the vehicle's next loop
        assert _wait(lambda: _landed_in_loiter(vehicle.snapshot()), 10.0)
        s = vehicle.snapshot()
        assert not s["flying"] and not s["armed"] and s["sub_mode"] == 3
        np.testing.assert_allclose(s["position_in_world"][:2], 0.0, atol=0.25)


def _landed_in_loiter(snapshot: dict) -> bool:
    return not snapshot["armed"] and snapshot["sub_mode"] == 3


class _MavProxy:
    """MAVProxy in a subprocess on a pipe; :meth:`run` sends a line, waits for a pattern."""

    def __init__(self, port: int, cwd) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{port}",
             "--no-state", "--default-modules=wp,cmdlong,mode,arm,misc,ftp", "--source-system=255"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=cwd,
        )  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in iter(self.proc.stdout.readline, ""):
            self.lines.put(line)

    def expect(self, pattern: str, timeout: float = 5.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.output.append(line)
            if re.search(pattern, line):
                return line
        raise AssertionError(f"MAVProxy printed no {pattern!r}; output:\n{''.join(self.output)}")

    def run(self, command: str, pattern: str, timeout: float = 5.0) -> str:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return self.expect(pattern, timeout)

    def close(self) -> None:
        try:
            self.proc.stdin.close()  # EOF ends MAVProxy's input loop
            self.proc.wait(timeout=5.0)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait(timeout=5.0)


def test_mavproxy_wp_load_list_takeoff_land_and_rtl(vehicle, tmp_path):
    pytest.importorskip("MAVProxy")
    pytest.importorskip("serial")  # pyserial: MAVProxy imports it at start
    lat0, lon0, alt0 = vehicle.home
    x, y = lat_lon_e7(vehicle.home, 1.0, 0.0)
    (tmp_path / "mission.txt").write_text(
        "QGC WPL 110\n"
        f"0\t1\t0\t16\t0\t0\t0\t0\t{lat0:.7f}\t{lon0:.7f}\t{alt0:.2f}\t1\n"
        "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t1.0\t1\n"
        f"2\t0\t3\t16\t0\t0\t0\t0\t{x * 1e-7:.7f}\t{y * 1e-7:.7f}\t1.0\t1\n"
    )
    mp = _MavProxy(vehicle.port, tmp_path)
    try:
        mp.expect(r"Detected vehicle 1:1", 10.0)
        mp.run("wp load mission.txt", r"MISSION_ACK: TYPE_MISSION: ACCEPTED")
        assert [(i.command, i.x, i.z) for i in vehicle.mission.items] == [
            (16, int(round(lat0 * 1e7)), alt0),
            (22, 0, 1.0),
            (16, x, 1.0),
        ]
        mp.run("wp list", r"^16 3 47\.39775")
        mp.run("ftp list /", r"opcode:129 req_opcode:3 .*\[10\]")  # NAK FileNotFound
        mp.run("arm throttle", r"COMPONENT_ARM_DISARM: ACCEPTED")
        mp.run("takeoff 1.0", r"NAV_TAKEOFF: ACCEPTED")
        assert any("read as above home" in line for line in mp.output)
        assert _wait(lambda: vehicle.snapshot()["sub_mode"] == 3, 6.0)  # climbed, holds
        assert vehicle.snapshot()["position_in_world"][2] == pytest.approx(1.0, abs=0.05)
        mp.run("land", r"DO_LAND_START: DENIED")
        assert any("DO_LAND_START denied: no such mission item" in line for line in mp.output)
        line = mp.run("rtl", r"required argument is not a float|DO_SET_MODE: ACCEPTED")
        if "float" in line:  # MAVProxy + PX4 (module docstring): the same request by hand
            mp.run("long NAV_RETURN_TO_LAUNCH", r"NAV_RETURN_TO_LAUNCH: ACCEPTED")
        assert vehicle.snapshot()["sub_mode"] == 5  # AUTO.RTL
        assert _wait(lambda: not vehicle.snapshot()["armed"], 10.0)
        s = vehicle.snapshot()
        assert not s["flying"] and s["position_in_world"][2] == 0.0
    finally:
        mp.close()
