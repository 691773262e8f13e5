"""``truth()`` reports a free box's quaternion from a cache by yaw: the quaternion its
rotation gives, to the bit (signed zeros included)."""

from __future__ import annotations

import math

import numpy as np

from cubix_mission.spatial import quat_xyzw_from_matrix
from sim.contact import FreeBox
from sim.world_truth import _box_quat


def test_a_box_quaternion_is_its_rotations_to_the_bit():
    for yaw in (0.0, -0.0, 0.3, -0.3, math.pi, -math.pi, 2.5, 0.0, -0.0, 0.3):
        box = FreeBox("box", np.array([0.2, 0.3, 0.25]), np.zeros(3), yaw)
        expected = quat_xyzw_from_matrix(box.rotation).tolist()
        got = _box_quat(box)
        assert [math.copysign(1.0, v) for v in got] == [math.copysign(1.0, v) for v in expected]
        assert got == expected
        got.append(1.0)  # the caller's list: the cache keeps its own
        assert _box_quat(box) == expected
