"""CameraLink: protocol link + frame source on one clock, takeoff/land in the background."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from cubix_mission.errors import LinkError, LinkTimeout
from drone.camera_link import CameraLink
from drone.camera_model import tello_edu_intrinsics
from drone.link import DroneLink, DroneState, Frame


class FakeLink:
    """A protocol link whose takeoff blocks until released (as a real one waits for the
    drone to climb) and whose telemetry is set by the test."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.fail_takeoff: Exception | None = None
        self.sent: list[tuple] = []
        self.velocity = np.zeros(3)
        self.t = 100.0  # the link's own (wall) clock
        self.closed = False

    def connect(self) -> None:
        pass

    def takeoff(self) -> None:
        if not self.release.wait(5.0):
            raise AssertionError("takeoff never released")
        if self.fail_takeoff is not None:
            raise self.fail_takeoff

    def land(self) -> None:
        pass

    def send_velocity(self, v_body, yaw_rate) -> None:
        self.sent.append((tuple(v_body), yaw_rate))

    def state(self) -> DroneState:
        return DroneState(self.t, [9.0, 9.0, 0.8], 0.3, self.velocity, 0.9, True, True, True)

    def frame(self):
        return None

    def close(self) -> None:
        self.closed = True


class FakeFrames:
    def __init__(self) -> None:
        self.connected = self.closed = False
        self.next: Frame | None = None

    def connect(self) -> None:
        self.connected = True

    def frame(self):
        f, self.next = self.next, None
        return f

    def close(self) -> None:
        self.closed = True


def test_takeoff_returns_at_once_and_owns_the_setpoints_until_done():
    fake = FakeLink()
    link = CameraLink(fake, FakeFrames())
    assert isinstance(link, DroneLink)
    link.connect()
    link.takeoff()  # would block until released without the background worker
    assert link.busy == "takeoff"
    link.send_velocity(np.array([0.3, 0.0, 0.0]), 0.0)
    assert fake.sent == []  # dropped while the takeoff streams its own setpoints
    with pytest.raises(LinkError, match="cannot land: takeoff is still running"):
        link.land()
    fake.release.set()
    link._worker.join(2.0)
    assert link.busy is None and link.state().ok
    link.send_velocity(np.array([0.3, 0.0, 0.0]), 0.1)
    assert fake.sent == [((0.3, 0.0, 0.0), 0.1)]


def test_a_failed_background_command_makes_the_state_not_ok_with_its_reason():
    fake = FakeLink()
    fake.fail_takeoff = LinkTimeout("takeoff: height 0.10 m of 0.8 m after 20.0 s")
    fake.release.set()
    link = CameraLink(fake)
    link.takeoff()
    link._worker.join(2.0)
    s = link.state()
    assert not s.ok and s.message == "takeoff failed: takeoff: height 0.10 m of 0.8 m after 20.0 s"
    fake.fail_takeoff = None
    link.takeoff()  # a new command clears it
    link._worker.join(2.0)
    assert link.state().ok


def test_states_and_frames_share_the_given_clock_and_dead_reckoning_uses_it():
    fake, frames = FakeLink(), FakeFrames()
    now = {"t": 10.0}
    link = CameraLink(fake, frames, clock=lambda: now["t"], dead_reckon=True)
    link.connect()
    assert frames.connected
    frames.next = Frame(np.zeros((720, 960), np.uint8), 9.9, tello_edu_intrinsics())
    assert link.frame().t == 9.9 and link.frame() is None
    fake.velocity = np.array([0.2, -0.1, 0.0])
    s = link.state()
    assert s.t == 10.0  # the clock's time, not the link's 100 s
    np.testing.assert_allclose(s.position_in_odom, [0.0, 0.0, 0.8])  # z from the link
    assert s.yaw_in_odom == 0.3 and s.battery == 0.9
    # 1.5 s of the clock at the reported velocity, in three reads (the link's own
    # position, integrated over its wall clock, is ignored)
    for t in (10.5, 11.0, 11.5):
        now["t"] = t
        s = link.state()
    np.testing.assert_allclose(s.position_in_odom, [0.3, -0.15, 0.8], atol=1e-12)
    link.close()
    assert fake.closed and frames.closed


def test_dead_reckoning_needs_a_clock():
    with pytest.raises(LinkError, match="dead_reckon integrates over a clock"):
        CameraLink(FakeLink(), dead_reckon=True)
