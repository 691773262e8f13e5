"""Tests of the cubic-spline pose references (paper Sec. III-A)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline

from cubix_mission.spatial import (
    exp_so3,
    log_so3,
    matrix_from_quat_xyzw,
    matrix_from_rpy,
)
from cubix_mission.trajectory import (
    CubicSegment,
    Pose,
    Trajectory,
    inverse_right_jacobian,
)
from cubix_mission.trajectory_kernel import so3_coefficients

H = 1e-5  # finite-difference step [s]


def random_pose(rng: np.random.Generator) -> Pose:
    return Pose.from_rpy(rng.uniform(-1.0, 1.0, 3), rng.uniform(-math.pi, math.pi, 3))


def angular_velocity_fd(sample, t: float) -> np.ndarray:
    """World angular velocity from central differences of R(t): log(R+ R-^T) / 2h."""
    return log_so3(sample(t + H).rotation @ sample(t - H).rotation.T) / (2.0 * H)


# ---------------------------------------------------------------- Pose


def test_pose_constructors_agree_with_spatial_conversions():
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform([-3.0, -1.5, -3.0], [3.0, 1.5, 3.0])
        pose = Pose.from_rpy([0.1, 0.2, 0.3], rpy)
        np.testing.assert_allclose(pose.rpy, rpy, atol=1e-12)
        again = Pose.from_quat_xyzw(pose.position, pose.quat_xyzw)
        np.testing.assert_allclose(again.rotation, pose.rotation, atol=1e-12)
        point_in_body = rng.normal(size=3)
        np.testing.assert_allclose(
            (pose.transform @ np.append(point_in_body, 1.0))[:3],
            pose.position + matrix_from_rpy(rpy) @ point_in_body,
            atol=1e-12,
        )
        np.testing.assert_allclose(Pose.from_transform(pose.transform).rotation, pose.rotation)


def test_pose_from_quat_normalises():
    pose = Pose.from_quat_xyzw([0, 0, 0], [0.0, 0.0, 2.0, 2.0])
    np.testing.assert_allclose(pose.rotation, matrix_from_rpy([0.0, 0.0, math.pi / 2]), atol=1e-12)


def test_pose_rejects_bad_input():
    with pytest.raises(ValueError, match="not a rotation matrix"):
        Pose(np.zeros(3), 1.01 * np.eye(3))
    with pytest.raises(ValueError, match="not a rotation matrix"):
        Pose(np.zeros(3), np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match=r"Pose.position must have shape \(3,\)"):
        Pose(np.zeros(2))
    with pytest.raises(ValueError, match="Pose.position must be finite"):
        Pose([0.0, math.nan, 0.0])
    with pytest.raises(ValueError, match="transform must be 4x4"):
        Pose.from_transform(np.eye(3))


# ---------------------------------------------------------------- CubicSegment


def test_segment_meets_boundary_poses_and_twists():
    rng = np.random.default_rng(1)
    for _ in range(20):
        pose_s, pose_f = random_pose(rng), random_pose(rng)
        twist_s, twist_f = rng.normal(scale=0.5, size=6), rng.normal(scale=0.5, size=6)
        segment = CubicSegment(pose_s, pose_f, 1.7, twist_s, twist_f)
        start, end = segment.evaluate(0.0), segment.evaluate(1.7)
        np.testing.assert_allclose(start.position, pose_s.position, atol=1e-12)
        np.testing.assert_allclose(start.rotation, pose_s.rotation, atol=1e-12)
        np.testing.assert_allclose(end.position, pose_f.position, atol=1e-12)
        np.testing.assert_allclose(end.rotation, pose_f.rotation, atol=1e-9)
        np.testing.assert_allclose(start.twist, twist_s, atol=1e-12)
        np.testing.assert_allclose(end.twist, twist_f, atol=1e-9)


def test_segment_derivatives_are_true_derivatives():
    """Velocity and acceleration references match finite differences of the pose."""
    rng = np.random.default_rng(2)
    for _ in range(15):
        segment = CubicSegment(
            random_pose(rng),
            random_pose(rng),
            2.0,
            rng.normal(scale=0.8, size=6),
            rng.normal(scale=0.8, size=6),
        )
        for tau in np.linspace(0.01, 1.99, 12):
            ref = segment.evaluate(tau)
            before, after = segment.evaluate(tau - H), segment.evaluate(tau + H)
            np.testing.assert_allclose(
                ref.linear_velocity, (after.position - before.position) / (2 * H), atol=1e-8
            )
            np.testing.assert_allclose(
                ref.linear_acceleration,
                (after.linear_velocity - before.linear_velocity) / (2 * H),
                atol=1e-8,
            )
            np.testing.assert_allclose(
                ref.angular_velocity, angular_velocity_fd(segment.evaluate, tau), atol=1e-7
            )
            np.testing.assert_allclose(
                ref.angular_acceleration,
                (after.angular_velocity - before.angular_velocity) / (2 * H),
                atol=1e-6,
            )


def test_segment_position_is_the_cubic_hermite_spline():
    rng = np.random.default_rng(3)
    pose_s, pose_f = random_pose(rng), random_pose(rng)
    twist_s, twist_f = rng.normal(size=6), rng.normal(size=6)
    segment = CubicSegment(pose_s, pose_f, 3.0, twist_s, twist_f)
    spline = CubicHermiteSpline(
        [0.0, 3.0], [pose_s.position, pose_f.position], [twist_s[:3], twist_f[:3]]
    )
    for tau in np.linspace(0.0, 3.0, 17):
        ref = segment.evaluate(tau)
        np.testing.assert_allclose(ref.position, spline(tau), atol=1e-12)
        np.testing.assert_allclose(ref.linear_velocity, spline(tau, 1), atol=1e-12)
        np.testing.assert_allclose(ref.linear_acceleration, spline(tau, 2), atol=1e-12)


@pytest.mark.parametrize("angle_deg", [2.0, 90.0, 170.0, 179.0])
def test_rest_to_rest_rotation_is_a_geodesic_with_cubic_timing(angle_deg):
    rng = np.random.default_rng(4)
    axis_in_body = rng.normal(size=3)
    axis_in_body /= np.linalg.norm(axis_in_body)
    rotation_s = matrix_from_rpy([0.3, -0.2, 1.0])
    angle = math.radians(angle_deg)
    rotation_f = rotation_s @ exp_so3(angle * axis_in_body)
    T = 2.5
    segment = CubicSegment(Pose(np.zeros(3), rotation_s), Pose(np.ones(3), rotation_f), T)
    previous = -1.0
    for tau in np.linspace(0.0, T, 51):
        ref = segment.evaluate(tau)
        s = tau / T
        relative = log_so3(rotation_s.T @ ref.rotation)
        np.testing.assert_allclose(
            relative, angle * (3 * s**2 - 2 * s**3) * axis_in_body, atol=1e-9
        )
        progress = float(relative @ axis_in_body)
        assert progress >= previous - 1e-12  # monotone: no flip the other way round
        previous = progress
        # Angular velocity stays on the rotation axis (world axis = R_s axis_in_body).
        np.testing.assert_allclose(
            ref.angular_velocity,
            angle * 6 * (s - s**2) / T * (rotation_s @ axis_in_body),
            atol=1e-9,
        )
    assert segment.rotation_angle == pytest.approx(angle, abs=1e-9)


def test_series_and_closed_forms_agree_at_the_switch():
    below, above = so3_coefficients(0.1 - 1e-12), so3_coefficients(0.1 + 1e-12)
    np.testing.assert_allclose(below, above, rtol=1e-9, atol=1e-12)


def test_inverse_right_jacobian_inverts_the_right_jacobian():
    """J_r from finite differences of exp: exp(phi + d) ~ exp(phi) exp(J_r d)."""
    rng = np.random.default_rng(5)
    for theta in [1e-4, 0.05, 0.5, 2.0, 3.1, math.pi]:
        phi = rng.normal(size=3)
        phi *= theta / np.linalg.norm(phi)
        J_r = (
            np.column_stack(
                [
                    log_so3(exp_so3(phi).T @ exp_so3(phi + 1e-6 * e)) / 1e-6
                    - log_so3(exp_so3(phi).T @ exp_so3(phi - 1e-6 * e)) / 1e-6
                    for e in np.eye(3)
                ]
            )
            / 2.0
        )
        np.testing.assert_allclose(inverse_right_jacobian(phi) @ J_r, np.eye(3), atol=1e-6)


def test_segment_rejects_bad_input():
    pose = Pose(np.zeros(3))
    with pytest.raises(ValueError, match="segment duration must be finite and > 0"):
        CubicSegment(pose, pose, 0.0)
    with pytest.raises(ValueError, match=r"twist_f must have shape \(6,\)"):
        CubicSegment(pose, pose, 1.0, None, np.zeros(3))
    with pytest.raises(ValueError, match="time scale factor must be finite and > 0"):
        CubicSegment(pose, pose, 1.0).time_scaled(-2.0)


# ---------------------------------------------------------------- Trajectory


def via_poses() -> list[Pose]:
    return [
        Pose.from_rpy([0.0, 0.0, 0.3], [0.0, 0.0, 0.0]),
        Pose.from_rpy([0.2, 0.1, 0.4], [0.1, 0.0, 0.4]),
        Pose.from_rpy([0.3, 0.3, 0.6], [0.2, -0.1, 0.9]),
        Pose.from_rpy([0.1, 0.4, 0.5], [0.0, 0.0, 1.2]),
    ]


def test_through_passes_the_vias_with_continuous_velocity():
    poses = via_poses()
    trajectory = Trajectory.through(poses, [1.0, 1.5, 0.8], start_time=10.0)
    assert trajectory.duration == pytest.approx(3.3)
    assert trajectory.knot_times == pytest.approx([10.0, 11.0, 12.5, 13.3])
    for t, pose in zip(trajectory.knot_times, poses, strict=True):
        ref = trajectory.sample(t)
        np.testing.assert_allclose(ref.position, pose.position, atol=1e-12)
        np.testing.assert_allclose(ref.rotation, pose.rotation, atol=1e-9)
    for t in trajectory.knot_times[1:-1]:
        left, right = trajectory.sample(t - 1e-9), trajectory.sample(t + 1e-9)
        np.testing.assert_allclose(left.twist, right.twist, atol=1e-6)
        assert np.linalg.norm(right.twist) > 0.05  # it does not stop at the via
        np.testing.assert_allclose(
            right.angular_velocity, angular_velocity_fd(trajectory.sample, t), atol=1e-5
        )


def test_via_velocity_is_exact_for_a_quadratic_path():
    """Three-point slopes reproduce p'(t) when the vias lie on a parabola in time."""

    def p(t):
        return np.array([0.1 + 0.2 * t + 0.05 * t**2, 0.3 * t - 0.02 * t**2, 0.5 + 0.04 * t**2])

    knots = [0.0, 0.7, 2.0, 2.6]
    poses = [Pose(p(t)) for t in knots]
    trajectory = Trajectory.through(poses, np.diff(knots).tolist())
    for t in knots[1:-1]:
        expected = np.array([0.2 + 0.1 * t, 0.3 - 0.04 * t, 0.08 * t])
        np.testing.assert_allclose(trajectory.sample(t).linear_velocity, expected, atol=1e-12)


def test_turn_around_via_does_not_overshoot():
    poses = [Pose([0.0, 0.0, 0.5]), Pose([0.4, 0.1, 0.5]), Pose([0.3, 0.4, 0.5])]
    trajectory = Trajectory.through(poses, 2.0)
    assert trajectory.sample(trajectory.knot_times[1]).linear_velocity[0] == 0.0
    xs = [trajectory.sample(t).position[0] for t in np.linspace(0.0, 2.0, 201)]
    assert max(xs) <= 0.4 + 1e-12


def test_stop_at_vias_and_boundary_twists():
    end_twist = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.1])
    trajectory = Trajectory.through(via_poses(), 4.0, stop_at_vias=True, end_twist=end_twist)
    for t in trajectory.knot_times[:-1]:
        np.testing.assert_allclose(trajectory.sample(t).twist, np.zeros(6), atol=1e-12)
    np.testing.assert_allclose(trajectory.sample(trajectory.end_time).twist, end_twist, atol=1e-9)


def test_total_duration_is_split_by_path_length():
    poses = [Pose([0.0, 0.0, 0.0]), Pose([0.1, 0.0, 0.0]), Pose([0.4, 0.0, 0.0])]
    trajectory = Trajectory.through(poses, 2.2)
    durations = np.diff(trajectory.knot_times)
    # lengths 0.1 and 0.3 plus 10 % of their mean each: 0.12 : 0.32.
    np.testing.assert_allclose(durations, 2.2 * np.array([0.12, 0.32]) / 0.44)
    hold = Trajectory.through([Pose(np.zeros(3)), Pose(np.zeros(3))], 1.0)
    assert hold.duration == pytest.approx(1.0)


def test_sample_clamps_outside_the_interval():
    poses = via_poses()
    trajectory = Trajectory.through(poses, 3.0, start_time=5.0, end_twist=np.full(6, 0.1))
    before, after = trajectory.sample(0.0), trajectory.sample(100.0)
    np.testing.assert_allclose(before.position, poses[0].position)
    np.testing.assert_allclose(after.rotation, poses[-1].rotation)
    for ref in (before, after):
        np.testing.assert_array_equal(ref.twist, np.zeros(6))
        np.testing.assert_array_equal(ref.acceleration, np.zeros(6))
    assert after.t == 100.0
    shifted = trajectory.with_start_time(0.0)
    np.testing.assert_allclose(shifted.sample(1.2).position, trajectory.sample(6.2).position)


def test_time_scaling_keeps_the_path_and_scales_rates():
    trajectory = Trajectory.through(via_poses(), 3.0, start_twist=np.full(6, 0.05))
    k = 2.5
    slow = trajectory.time_scaled(k)
    assert slow.duration == pytest.approx(k * trajectory.duration)
    for t in np.linspace(0.0, trajectory.duration, 9):
        fast_ref, slow_ref = trajectory.sample(t), slow.sample(k * t)
        np.testing.assert_allclose(slow_ref.position, fast_ref.position, atol=1e-12)
        np.testing.assert_allclose(slow_ref.rotation, fast_ref.rotation, atol=1e-12)
        np.testing.assert_allclose(slow_ref.twist, fast_ref.twist / k, atol=1e-12)
        np.testing.assert_allclose(slow_ref.acceleration, fast_ref.acceleration / k**2, atol=1e-12)


def test_reference_views():
    ref = Trajectory.between(Pose(np.zeros(3)), Pose.from_rpy([1, 0, 0], [0, 0, 1]), 2.0).sample(1)
    np.testing.assert_allclose(matrix_from_quat_xyzw(ref.quat_xyzw), ref.rotation, atol=1e-12)
    np.testing.assert_allclose(ref.rpy, [0.0, 0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(ref.transform[:3, 3], [0.5, 0.0, 0.0], atol=1e-12)
    assert ref.twist.shape == (6,) and ref.acceleration.shape == (6,)


def test_trajectory_rejects_bad_input():
    poses = via_poses()
    with pytest.raises(ValueError, match="at least 2 poses, got 1"):
        Trajectory.through(poses[:1], 1.0)
    with pytest.raises(ValueError, match="4 poses need 3 durations, got 2"):
        Trajectory.through(poses, [1.0, 2.0])
    with pytest.raises(
        ValueError, match=r"durations must be finite and > 0 s, got \[1.0, 0.0, 1.0\]"
    ):
        Trajectory.through(poses, [1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="total duration must be finite and > 0 s"):
        Trajectory.through(poses, -3.0)
    with pytest.raises(ValueError, match="poses must be Pose instances"):
        Trajectory.through([np.zeros(3), np.ones(3)], 1.0)
    with pytest.raises(ValueError, match=r"start_twist must have shape \(6,\)"):
        Trajectory.through(poses, 1.0, start_twist=[0.0, 0.0])
    with pytest.raises(ValueError, match="at least one segment"):
        Trajectory([])
    with pytest.raises(ValueError, match="start_time must be finite"):
        Trajectory.between(poses[0], poses[1], 1.0, start_time=math.inf)
