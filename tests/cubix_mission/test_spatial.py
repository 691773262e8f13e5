"""Rotation conversions of :mod:`cubix_mission.spatial` against scipy's Rotation (an
independent implementation), on random rotations and on the half turns where the
quaternion's trace branch changes (trace <= 0 about each axis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cubix_mission.errors import ConfigError
from cubix_mission.spatial import (
    matrix_from_quat_xyzw,
    matrix_from_rpy,
    quat_xyzw_from_matrix,
    rpy_from_matrix,
)


def _rotations() -> list[Rotation]:
    rng = np.random.default_rng(7)
    half_turns = [Rotation.from_rotvec(math.pi * np.eye(3)[k]) for k in range(3)]
    near_half = [Rotation.from_rotvec((math.pi - 1e-3) * v) for v in rng.normal(size=(6, 3))]
    return [*Rotation.random(200, random_state=3), *half_turns, *near_half]


def _positive_w(q: np.ndarray) -> np.ndarray:
    return -q if q[3] < 0.0 else q


def test_quaternion_from_matrix_matches_scipy_on_every_branch():
    for r in _rotations():
        q = quat_xyzw_from_matrix(r.as_matrix())
        np.testing.assert_allclose(q, _positive_w(r.as_quat()), atol=1e-12)
        assert q[3] >= 0.0 and abs(np.linalg.norm(q) - 1.0) < 1e-14


def test_matrix_from_quaternion_matches_scipy_and_normalises():
    for r in _rotations():
        q = r.as_quat() * 3.7  # not unit: normalised inside
        np.testing.assert_allclose(matrix_from_quat_xyzw(q), r.as_matrix(), atol=1e-12)
    with pytest.raises(ConfigError):
        matrix_from_quat_xyzw([0.0, 0.0, 0.0, 0.0])


def test_rpy_is_scipy_intrinsic_zyx_both_ways():
    rng = np.random.default_rng(11)
    for roll, pitch, yaw in rng.uniform([-3.1, -1.5, -3.1], [3.1, 1.5, 3.1], size=(200, 3)):
        expected = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        R = matrix_from_rpy([roll, pitch, yaw])
        np.testing.assert_allclose(R, expected, atol=1e-12)
        np.testing.assert_allclose(rpy_from_matrix(R), [roll, pitch, yaw], atol=1e-9)
    # gimbal lock: the yaw carries the whole rotation about z
    R = matrix_from_rpy([0.0, math.pi / 2, 0.4])
    np.testing.assert_allclose(matrix_from_rpy(rpy_from_matrix(R)), R, atol=1e-9)


@pytest.mark.parametrize("bad", [np.eye(4), np.eye(3)[:, :2], [1.0, 2.0, 3.0]])
def test_a_matrix_that_is_not_3x3_is_refused(bad):
    for convert in (quat_xyzw_from_matrix, rpy_from_matrix):
        with pytest.raises(ConfigError, match="must be 3x3"):
            convert(bad)
