"""Wire kinematics against finite differences and independent sums."""

import numpy as np
import pytest

from cubix_mission.kinematics import (
    WireGeometry,
    WireLayout,
    exit_points_in_world,
    wire_accelerations,
    wire_length_rates,
    wire_lengths,
    wire_matrix,
)
from cubix_mission.robot import load_robot
from cubix_mission.spatial import exp_so3, matrix_from_rpy, transform_from

ROBOT = load_robot()


def random_case(rng, m=None):
    m = m or int(rng.integers(1, 9))
    winches = rng.choice(8, size=m, replace=False)
    exits = ROBOT.exit_points_in_body[winches]
    anchors = rng.uniform([-2, -2, 0], [2, 2, 3], size=(m, 3))
    T = transform_from(
        matrix_from_rpy(rng.uniform(-0.8, 0.8, 3)), rng.uniform(-0.3, 0.3, 3) + [0, 0, 1.2]
    )
    return T, exits, anchors


def moved(T, twist, dt):
    """Pose after moving with world twist [v; w] for dt (exact for constant twist
    about the body centre: the centre moves with v, the rotation by exp(w dt))."""
    out = T.copy()
    out[:3, :3] = exp_so3(twist[3:] * dt) @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + twist[:3] * dt
    return out


@pytest.mark.parametrize("seed", range(20))
def test_length_rate_is_minus_W_transpose_twist(seed):
    rng = np.random.default_rng(seed)
    T, b, a = random_case(rng)
    xi = rng.normal(size=6)
    h = 1e-6
    fd = (wire_lengths(moved(T, xi, h), b, a) - wire_lengths(moved(T, xi, -h), b, a)) / (2 * h)
    np.testing.assert_allclose(wire_length_rates(T, b, a, xi), fd, atol=1e-7)
    W = wire_matrix(T, b, a)
    np.testing.assert_allclose(-W.T @ xi, fd, atol=1e-7)


@pytest.mark.parametrize("seed", range(20))
def test_W_f_equals_sum_of_forces_and_moments(seed):
    rng = np.random.default_rng(100 + seed)
    T, b, a = random_case(rng)
    f = rng.uniform(0, 180, len(b))
    p = T[:3, 3]
    force = np.zeros(3)
    moment = np.zeros(3)
    for bi, ai, fi in zip(b, a, f, strict=True):
        exit_w = T[:3, :3] @ bi + p
        direction = (ai - exit_w) / np.linalg.norm(ai - exit_w)
        force += fi * direction
        moment += np.cross(exit_w - p, fi * direction)
    np.testing.assert_allclose(wire_matrix(T, b, a) @ f, np.concatenate([force, moment]), atol=1e-9)


@pytest.mark.parametrize("seed", range(10))
def test_wire_accelerations_match_second_difference(seed):
    rng = np.random.default_rng(200 + seed)
    T, b, a = random_case(rng, m=8)
    xi0 = rng.normal(size=6) * 0.5
    acc = rng.normal(size=6)

    def pose_at(t):
        # constant linear acceleration; angular: R(t) = exp(w0 t + alpha t^2/2) R0 is only
        # exact for parallel w0, alpha, so use alpha parallel to w0 here.
        out = T.copy()
        out[:3, 3] = T[:3, 3] + xi0[:3] * t + 0.5 * acc[:3] * t * t
        out[:3, :3] = exp_so3(xi0[3:] * t + 0.5 * alpha * t * t) @ T[:3, :3]
        return out

    alpha = 0.7 * xi0[3:]
    h = 1e-4
    l_m, l_0, l_p = (wire_lengths(pose_at(t), b, a) for t in (-h, 0.0, h))
    fd = (l_p - 2 * l_0 + l_m) / (h * h)
    got = wire_accelerations(T, b, a, xi0, np.concatenate([acc[:3], alpha]))
    np.testing.assert_allclose(got, fd, atol=2e-5)


def test_geometry_object_matches_functions():
    rng = np.random.default_rng(7)
    T, b, a = random_case(rng, m=8)
    g = WireGeometry(b, a)
    g.update(T[:3, :3], T[:3, 3])
    np.testing.assert_allclose(g.W, wire_matrix(T, b, a), atol=1e-12)
    np.testing.assert_allclose(g.lengths, wire_lengths(T, b, a), atol=1e-12)
    xi, acc = rng.normal(size=6), rng.normal(size=6)
    np.testing.assert_allclose(g.length_rates(xi), wire_length_rates(T, b, a, xi), atol=1e-12)
    np.testing.assert_allclose(
        g.accelerations(xi, acc), wire_accelerations(T, b, a, xi, acc), atol=1e-12
    )
    np.testing.assert_allclose(
        exit_points_in_world(T, b) + g.lengths[:, None] * g.directions, a, atol=1e-12
    )


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="same shape"):
        wire_matrix(np.eye(4), np.zeros((2, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError, match="4x4"):
        wire_matrix(np.eye(3), np.zeros((1, 3)), np.ones((1, 3)))
    with pytest.raises(ValueError, match="zero length"):
        wire_matrix(np.eye(4), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="one anchor per wire"):
        WireLayout((0, 1), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="appears twice"):
        WireLayout((0, 0), np.zeros((2, 3)))
