"""DroneState / Frame validation and the DroneLink protocol."""

from __future__ import annotations

import numpy as np
import pytest

from cubix_mission.errors import ConfigError
from drone.camera_model import InvalidImageError, tello_edu_intrinsics
from drone.link import DroneLink, DroneState, Frame


def _state(**overrides) -> DroneState:
    fields = {
        "t": 1.5,
        "position_in_odom": [0.1, 0.2, 1.0],
        "yaw_in_odom": 0.3,
        "velocity_in_odom": (0.0, 0.0, 0.0),
        "battery": 0.8,
        "flying": True,
        "armed": True,
        "ok": True,
    }
    return DroneState(**{**fields, **overrides})


def test_state_stores_float_vectors():
    s = _state()
    assert s.position_in_odom.dtype == np.float64
    np.testing.assert_array_equal(s.position_in_odom, [0.1, 0.2, 1.0])
    assert s.message == ""


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"position_in_odom": [0.0, 1.0]}, r"position_in_odom must have shape \(3,\), got \(2,\)"),
        ({"velocity_in_odom": np.zeros((3, 1))}, r"velocity_in_odom must have shape \(3,\)"),
        ({"battery": 85.0}, r"battery is a fraction in \[0, 1\], got 85.0"),
        ({"yaw_in_odom": float("inf")}, "must be finite"),
    ],
)
def test_malformed_state_raises(overrides, match):
    with pytest.raises(ConfigError, match=match):
        _state(**overrides)


def test_frame_checks_image_against_intrinsics():
    K = tello_edu_intrinsics().scaled(0.25)
    Frame(np.zeros((K.height, K.width), np.uint8), 0.0, K)
    with pytest.raises(InvalidImageError, match="intrinsics are 240 x 180"):
        Frame(np.zeros((720, 960), np.uint8), 0.0, K)


class _FakeLink:
    def connect(self):
        pass

    def takeoff(self):
        pass

    def land(self):
        pass

    def send_velocity(self, v_body, yaw_rate):
        pass

    def state(self):
        return _state()

    def frame(self):
        return None

    def close(self):
        pass


class _NoCamera:
    def connect(self):
        pass

    def state(self):
        return _state()


def test_protocol_is_checked_at_runtime():
    assert isinstance(_FakeLink(), DroneLink)
    assert not isinstance(_NoCamera(), DroneLink)
