"""Tests of camera -> body odometry, its Kalman filter and the stream monitor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from cubix_mission.odometry import (
    FilterUpdate,
    OdometryError,
    OdometryFilter,
    OdometryMonitor,
    OdometrySample,
    OdometryStatus,
    body_from_camera,
    sample_array,
)
from cubix_mission.odometry_kernels import (
    BODY_SIZE,
    SAMPLE_SIZE,
    exp_so3_into,
    log_so3_of,
    odometry_filter_estimate,
    odometry_filter_update,
    quat_xyzw_from_rotation,
)
from cubix_mission.spatial import (
    exp_so3,
    invert_transform,
    log_so3,
    matrix_from_rpy,
    quat_xyzw_from_matrix,
    transform_from,
)

RATE_HZ = 200.0
H = 1e-6  # finite-difference step [s]
# Camera off-centre and rotated on the body; odometry frame offset and yawed in world.
CAMERA_TO_BODY = transform_from(matrix_from_rpy([0.1, -0.3, 0.6]), [0.05, -0.03, 0.14])
ODOM_TO_WORLD = transform_from(matrix_from_rpy([0.0, 0.0, 0.8]), [1.0, -0.5, 0.2])


def body_pose(t: float) -> np.ndarray:
    """A smooth, generic body motion (varying linear and angular velocity)."""
    position = np.array([0.3 * math.sin(t), 0.2 * t, 0.5 + 0.1 * t * t])
    rpy = np.array([0.4 * math.sin(1.3 * t), 0.3 * math.cos(0.7 * t), 0.5 * t])
    return transform_from(matrix_from_rpy(rpy), position)


def camera_sample(t: float, transform_body_to_world) -> OdometrySample:
    """An exact camera sample built from a body-pose function by finite differences."""

    def camera_in_odom(tt):
        return invert_transform(ODOM_TO_WORLD) @ transform_body_to_world(tt) @ CAMERA_TO_BODY

    before, now, after = camera_in_odom(t - H), camera_in_odom(t), camera_in_odom(t + H)
    velocity = (after[:3, 3] - before[:3, 3]) / (2 * H)
    angular_velocity = log_so3(after[:3, :3] @ before[:3, :3].T) / (2 * H)
    return OdometrySample(t, now, velocity, angular_velocity, confidence=1.0)


def test_body_from_camera_matches_the_rigid_body():
    for t in np.linspace(0.0, 3.0, 7):
        sample = camera_sample(t, body_pose)
        transform, velocity, angular_velocity = body_from_camera(
            sample, CAMERA_TO_BODY, ODOM_TO_WORLD
        )
        np.testing.assert_allclose(transform, body_pose(t), atol=1e-12)
        expected_v = (body_pose(t + H)[:3, 3] - body_pose(t - H)[:3, 3]) / (2 * H)
        expected_w = log_so3(body_pose(t + H)[:3, :3] @ body_pose(t - H)[:3, :3].T) / (2 * H)
        np.testing.assert_allclose(velocity, expected_v, atol=1e-7)
        np.testing.assert_allclose(angular_velocity, expected_w, atol=1e-7)
        # The lever arm matters here: the camera itself moves differently.
        assert np.linalg.norm(sample.linear_velocity_in_odom) != pytest.approx(
            np.linalg.norm(expected_v), rel=1e-3
        )


def test_sample_from_quaternion_and_bad_samples():
    sample = OdometrySample.from_quat_xyzw(0.5, [1, 2, 3], [0, 0, math.sin(0.5), math.cos(0.5)])
    np.testing.assert_allclose(
        sample.transform_camera_to_odom, transform_from(matrix_from_rpy([0, 0, 1.0]), [1, 2, 3])
    )
    with pytest.raises(ValueError, match="transform_camera_to_odom is not a rigid transform"):
        OdometrySample(0.0, np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="must be a finite 4x4 transform, got shape"):
        OdometrySample(0.0, np.eye(3))
    with pytest.raises(ValueError, match=r"linear_velocity_in_odom must be a finite \(3,\)"):
        OdometrySample(0.0, np.eye(4), [0.0, math.nan, 0.0])
    with pytest.raises(ValueError, match=r"confidence must be in \[0, 1\] or None, got 3"):
        OdometrySample(0.0, np.eye(4), confidence=3)
    with pytest.raises(ValueError, match="odometry timestamp must be finite"):
        OdometrySample(math.nan, np.eye(4))
    with pytest.raises(ValueError, match="transform_odom_to_world is not a rigid transform"):
        body_from_camera(OdometrySample(0.0, np.eye(4)), np.eye(4), 2.0 * np.eye(4))


# ---------------------------------------------------------------- filter


def ramp(t: float, accel: float = 0.0) -> np.ndarray:
    """Constant linear and angular velocity (plus optional acceleration along x)."""
    position = np.array([0.1 + 0.2 * t + 0.5 * accel * t * t, -0.1 * t, 0.5 + 0.05 * t])
    rotation = exp_so3(np.array([0.3, -0.2, 1.2]) * t) @ matrix_from_rpy([0.2, 0.1, -0.5])
    return transform_from(rotation, position)


def noisy(sample: OdometrySample, rng: np.random.Generator) -> OdometrySample:
    """T265-like noise: 1 mm, 0.1 deg, 10 mm/s, 5 mrad/s (the filter defaults)."""
    T = sample.transform_camera_to_odom.copy()
    T[:3, 3] += rng.normal(scale=1e-3, size=3)
    T[:3, :3] = exp_so3(rng.normal(scale=math.radians(0.1), size=3)) @ T[:3, :3]
    return OdometrySample(
        sample.t,
        T,
        sample.linear_velocity_in_odom + rng.normal(scale=0.01, size=3),
        sample.angular_velocity_in_odom + rng.normal(scale=0.005, size=3),
    )


def run_filter(odometry: OdometryFilter, motion, seconds: float, seed: int = 0):
    """Errors of the raw (body-mapped) measurement and of the estimate after 1 s."""
    rng = np.random.default_rng(seed)
    raw_p, raw_r, est_p, est_r = [], [], [], []
    for k in range(int(seconds * RATE_HZ)):
        t = k / RATE_HZ
        sample = noisy(camera_sample(t, motion), rng)
        assert odometry.update(sample)
        if t < 1.0:
            continue
        truth = motion(t)
        measured = body_from_camera(sample, CAMERA_TO_BODY, ODOM_TO_WORLD)[0]
        estimate = odometry.estimate(t)
        raw_p.append(measured[:3, 3] - truth[:3, 3])
        raw_r.append(log_so3(measured[:3, :3] @ truth[:3, :3].T))
        est_p.append(estimate.position - truth[:3, 3])
        est_r.append(log_so3(estimate.rotation @ truth[:3, :3].T))
    return tuple(np.array(x) for x in (raw_p, raw_r, est_p, est_r))


def test_filter_reduces_noise_variance_by_tenfold():
    """On a 1.2 rad/s spin (past 180 deg, no wrap-around) and a ramp: variance / 10."""
    odometry = OdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD)
    raw_p, raw_r, est_p, est_r = run_filter(odometry, ramp, 5.0)
    assert np.mean(raw_p**2) / np.mean(est_p**2) > 10.0
    assert np.mean(raw_r**2) / np.mean(est_r**2) > 10.0
    assert odometry.reset_count == 0 and odometry.rejected_count == 0


def test_filter_without_velocities_still_halves_the_variance():
    odometry = OdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD, fuse_velocity=False)
    raw_p, raw_r, est_p, est_r = run_filter(odometry, ramp, 5.0, seed=1)
    assert np.mean(raw_p**2) / np.mean(est_p**2) > 2.0
    assert np.mean(raw_r**2) / np.mean(est_r**2) > 2.0


def max_error_after_settling(odometry: OdometryFilter, motion, seconds: float = 4.0):
    """Largest position and rotation error of a noise-free run, after 1 s."""
    worst_p = worst_r = 0.0
    for k in range(int(seconds * RATE_HZ)):
        t = k / RATE_HZ
        odometry.update(camera_sample(t, motion))
        if t >= 1.0:
            estimate, truth = odometry.estimate(t), motion(t)
            worst_p = max(worst_p, float(np.linalg.norm(estimate.position - truth[:3, 3])))
            angle = np.linalg.norm(log_so3(estimate.rotation @ truth[:3, :3].T))
            worst_r = max(worst_r, float(angle))
    return worst_p, worst_r


@pytest.mark.parametrize("fuse_velocity", [True, False])
def test_filter_follows_ramps_with_bounded_lag(fuse_velocity):
    # Constant velocity (linear and 1.2 rad/s): the model is exact, no lag.
    odometry = OdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD, fuse_velocity=fuse_velocity)
    lag_p, lag_r = max_error_after_settling(odometry, ramp)
    assert lag_p < 1e-9 and lag_r < 1e-9
    # Accelerating at 0.5 m/s^2 (above a CubiX spline's peak): lag below 0.1 mm.
    odometry = OdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD, fuse_velocity=fuse_velocity)
    lag_p, _ = max_error_after_settling(odometry, lambda t: ramp(t, 0.5))
    assert lag_p < (1e-6 if fuse_velocity else 1e-4)


def test_filter_is_unbiased_under_noise():
    _, _, est_p, est_r = run_filter(OdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD), ramp, 4.0, 2)
    assert np.abs(est_p.mean(axis=0)).max() < 3e-4  # 1 mm noise per sample
    assert np.abs(est_r.mean(axis=0)).max() < math.radians(0.03)


def test_estimate_predicts_forward_up_to_the_horizon():
    odometry = OdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD, max_prediction=0.05)
    for k in range(200):
        odometry.update(camera_sample(k / RATE_HZ, ramp))
    t_last = 199 / RATE_HZ
    ahead = odometry.estimate(t_last + 0.03)
    np.testing.assert_allclose(ahead.transform_body_to_world, ramp(t_last + 0.03), atol=1e-9)
    np.testing.assert_allclose(ahead.linear_velocity_in_world, [0.2, -0.1, 0.05], atol=1e-9)
    np.testing.assert_allclose(ahead.angular_velocity_in_world, [0.3, -0.2, 1.2], atol=1e-9)
    assert ahead.age == pytest.approx(0.03)
    far = odometry.estimate(t_last + 1.0)
    np.testing.assert_allclose(far.position, ramp(t_last + 0.05)[:3, 3], atol=1e-9)
    assert far.age == pytest.approx(1.0)
    np.testing.assert_allclose(odometry.estimate().position, ramp(t_last)[:3, 3], atol=1e-9)


def test_filter_rejects_and_resets():
    odometry = OdometryFilter(CAMERA_TO_BODY)
    with pytest.raises(OdometryError, match="no odometry sample fused yet"):
        odometry.estimate(0.0)
    assert odometry.update(OdometrySample(1.0, np.eye(4)))
    assert not odometry.update(OdometrySample(1.0, np.eye(4)))  # same timestamp
    assert not odometry.update(OdometrySample(0.5, np.eye(4)))  # out of order
    assert not odometry.update(
        OdometrySample(1.1, transform_from(np.eye(3), [1, 0, 0]), confidence=0.0)
    )
    assert odometry.rejected_count == 3
    # A relocalisation jump of 0.3 m: re-initialise at the measurement.
    jumped = transform_from(np.eye(3), [0.3, 0.0, 0.0])
    assert odometry.update(OdometrySample(1.005, jumped))
    assert odometry.reset_count == 1
    expected = jumped @ invert_transform(CAMERA_TO_BODY)
    np.testing.assert_allclose(odometry.estimate().transform_body_to_world, expected, atol=1e-12)
    odometry.reset()
    assert not odometry.initialized


def test_filter_rejects_bad_parameters():
    with pytest.raises(ValueError, match="position_noise must be finite and > 0, got 0.0"):
        OdometryFilter(np.eye(4), position_noise=0.0)
    with pytest.raises(ValueError, match="max_prediction must be finite and > 0"):
        OdometryFilter(np.eye(4), max_prediction=-1.0)
    with pytest.raises(ValueError, match="transform_camera_to_body must be a finite 4x4"):
        OdometryFilter(np.eye(3))


# ---------------------------------------------------------------- monitor


def test_monitor_flags_stale_and_lost_at_the_right_times():
    monitor = OdometryMonitor(timeout=0.05, lost_timeout=0.5)
    assert monitor.status(0.0) is OdometryStatus.LOST and monitor.age(0.0) == math.inf
    monitor.update(OdometrySample(1.0, np.eye(4)))
    assert monitor.age(1.02) == pytest.approx(0.02)
    assert monitor.status(1.0) is OdometryStatus.OK
    assert monitor.status(1.049) is OdometryStatus.OK
    assert monitor.status(1.051) is OdometryStatus.STALE
    assert monitor.status(1.499) is OdometryStatus.STALE
    assert monitor.status(1.501) is OdometryStatus.LOST
    monitor.update(OdometrySample(1.6, np.eye(4), confidence=0.0))
    assert monitor.status(1.6) is OdometryStatus.LOST
    monitor.update(OdometrySample(1.61, np.eye(4), confidence=0.3))
    assert monitor.status(1.61) is OdometryStatus.OK
    monitor.update(OdometrySample(1.2, np.eye(4), confidence=0.0))  # out of order: ignored
    assert monitor.status(1.61) is OdometryStatus.OK


def relocalised(sample: OdometrySample, offset, rotation) -> OdometrySample:
    """The sample seen through a shifted odometry frame (a T265 relocalisation)."""
    T = transform_from(rotation, offset) @ sample.transform_camera_to_odom
    return OdometrySample(
        sample.t,
        T,
        rotation @ sample.linear_velocity_in_odom,
        rotation @ sample.angular_velocity_in_odom,
    )


def test_monitor_flags_jumps_not_motion():
    monitor = OdometryMonitor(jump_distance=0.02, jump_angle=math.radians(5.0), jump_hold=0.25)
    # 0.2 m/s and 1.2 rad/s: the sampled velocities explain the pose changes.
    for k in range(100):
        monitor.update(camera_sample(k / RATE_HZ, ramp))
    assert monitor.jump_count == 0 and monitor.status(99 / RATE_HZ) is OdometryStatus.OK
    # The odometry frame jumps by 3 cm and stays there.
    offset, rotation = np.array([0.0, 0.03, 0.0]), np.eye(3)
    for k in range(100, 161):
        monitor.update(relocalised(camera_sample(k / RATE_HZ, ramp), offset, rotation))
    assert monitor.jump_count == 1 and monitor.last_jump_time == pytest.approx(0.5)
    assert monitor.status(0.5 + 0.24) is OdometryStatus.JUMP
    assert monitor.status(160 / RATE_HZ) is OdometryStatus.OK  # 0.3 s later: no longer
    # Then turns by 8 degrees about z.
    rotation = exp_so3([0.0, 0.0, math.radians(8.0)])
    monitor.update(relocalised(camera_sample(161 / RATE_HZ, ramp), offset, rotation))
    assert monitor.jump_count == 2 and monitor.status(161 / RATE_HZ) is OdometryStatus.JUMP


def test_monitor_rejects_bad_parameters():
    with pytest.raises(ValueError, match=r"lost_timeout \(0.05 s\) must be longer than timeout"):
        OdometryMonitor(timeout=0.05, lost_timeout=0.05)
    with pytest.raises(ValueError, match="timeout must be finite and > 0, got -1"):
        OdometryMonitor(timeout=-1)


# ---------------------------------------------------------------- compiled filter vs filterpy


class ReferenceOdometryFilter:
    """The filter as two filterpy ``KalmanFilter`` 6-state blocks (the reference).

    The same model and rules as :class:`OdometryFilter` (its docstring), written
    with full matrices: the compiled closed-form per-axis kernels must agree.
    """

    def __init__(self, transform_camera_to_body, transform_odom_to_world=None, **kw):
        from filterpy.kalman import KalmanFilter

        self._KalmanFilter = KalmanFilter
        self.T_cb = np.asarray(transform_camera_to_body, dtype=float)
        self.T_ow = np.eye(4) if transform_odom_to_world is None else transform_odom_to_world
        self.position_noise = kw.get("position_noise", 1e-3)
        self.orientation_noise = kw.get("orientation_noise", math.radians(0.1))
        self.linear_velocity_noise = kw.get("linear_velocity_noise", 0.01)
        self.angular_velocity_noise = kw.get("angular_velocity_noise", 0.005)
        self.acceleration_noise = kw.get("acceleration_noise", 0.5)
        self.angular_acceleration_noise = kw.get("angular_acceleration_noise", 1.0)
        self.fuse_velocity = kw.get("fuse_velocity", True)
        self.max_prediction = kw.get("max_prediction", 0.1)
        self.reset_distance = kw.get("reset_distance", 0.1)
        self.reset_angle = kw.get("reset_angle", math.radians(10.0))
        self.reset_gap = kw.get("reset_gap", 0.5)
        self.rejected_count = self.reset_count = 0
        self.t = None
        self.kf_p = self.kf_r = None
        self.R_ref = np.eye(3)

    @staticmethod
    def model(dt, q):
        F = np.eye(6) + dt * np.eye(6, k=3)
        Q = q * np.block(
            [
                [dt**3 / 3 * np.eye(3), dt**2 / 2 * np.eye(3)],
                [dt**2 / 2 * np.eye(3), dt * np.eye(3)],
            ]
        )
        return F, Q

    def block(self, value_noise, rate_noise):
        dim_z = 6 if self.fuse_velocity else 3
        kf = self._KalmanFilter(dim_x=6, dim_z=dim_z)
        kf.H = np.eye(6)[:dim_z]
        kf.R = np.diag([value_noise**2] * 3 + [rate_noise**2] * 3)[:dim_z, :dim_z]
        kf.P = np.diag([value_noise**2] * 3 + [rate_noise**2 if self.fuse_velocity else 1.0] * 3)
        return kf

    def initialise(self, t, p, R, v, w):
        self.kf_p = self.block(self.position_noise, self.linear_velocity_noise)
        self.kf_r = self.block(self.orientation_noise, self.angular_velocity_noise)
        rates = self.fuse_velocity
        self.kf_p.x = np.concatenate([p, v if rates else np.zeros(3)])
        self.kf_r.x = np.concatenate([np.zeros(3), w if rates else np.zeros(3)])
        self.R_ref = R.copy()
        self.t = t

    def reset(self):
        self.t = None

    def update(self, sample):
        if sample.confidence == 0.0 or (self.t is not None and sample.t <= self.t):
            self.rejected_count += 1
            return False
        # camera -> body with the lever-arm term, in numpy (independent of the kernels)
        T_cw = self.T_ow @ sample.transform_camera_to_odom
        T = T_cw @ invert_transform(self.T_cb)
        w = self.T_ow[:3, :3] @ sample.angular_velocity_in_odom
        v = self.T_ow[:3, :3] @ sample.linear_velocity_in_odom + np.cross(w, T[:3, 3] - T_cw[:3, 3])
        p, R = T[:3, 3], T[:3, :3]
        if self.t is None or sample.t - self.t > self.reset_gap:
            self.initialise(sample.t, p, R, v, w)
            return True
        dt = sample.t - self.t
        F, Q = self.model(dt, self.acceleration_noise**2)
        self.kf_p.predict(F=F, Q=Q)
        F, Q = self.model(dt, self.angular_acceleration_noise**2)
        self.kf_r.predict(F=F, Q=Q)
        d = log_so3(R @ self.R_ref.T)
        jump = np.linalg.norm(p - self.kf_p.x[:3])
        turn = np.linalg.norm(d - self.kf_r.x[:3])
        if jump > self.reset_distance or turn > self.reset_angle:
            self.reset_count += 1
            self.initialise(sample.t, p, R, v, w)
            return True
        n = 6 if self.fuse_velocity else 3
        self.kf_p.update(np.concatenate([p, v])[:n])
        self.kf_r.update(np.concatenate([d, w])[:n])
        self.R_ref = exp_so3(self.kf_r.x[:3]) @ self.R_ref
        self.kf_r.x[:3] = 0.0
        self.t = sample.t
        return True

    def estimate(self, t):
        h = min(max(t - self.t, 0.0), self.max_prediction)
        xp, xr = self.kf_p.x, self.kf_r.x
        R = exp_so3(xr[:3] + h * xr[3:]) @ self.R_ref
        return transform_from(R, xp[:3] + h * xp[3:]), xp[3:].copy(), xr[3:].copy()


def eventful_samples(seed: int):
    """A noisy ramp with rejected samples, gaps, a relocalisation and a restart.

    Yields ``(sample, query_time, restart)``; ``restart`` asks for ``reset()``.
    """
    rng = np.random.default_rng(seed)
    t = previous_t = 0.0
    for k in range(700):
        previous_t = t
        t += 1.0 / RATE_HZ * (1.0 + 0.2 * rng.uniform(-1, 1))  # jittered rate
        restart = k == 520
        if k == 300:
            t += 0.7  # a gap above reset_gap: re-initialise
        sample = noisy(camera_sample(t, ramp), rng)
        if k == 150:  # duplicate, out-of-order and confidence-0 samples: rejected
            for bad_t in (previous_t, t - 0.5):
                yield OdometrySample(bad_t, sample.transform_camera_to_odom), t, False
        if k in (151, 400):
            yield (
                OdometrySample(t + 0.001, sample.transform_camera_to_odom, confidence=0.0),
                t,
                False,
            )
        if 450 <= k < 460:  # a relocalisation: the odometry frame shifts 0.2 m, turns 15 deg
            sample = relocalised(sample, [0.2, 0.0, 0.0], exp_so3([0, 0, math.radians(15)]))
        if k == 200:  # a 4 cm outlier, below the reset threshold: fused
            sample = relocalised(sample, [0.0, 0.04, 0.0], np.eye(3))
        confidence = None if k % 3 else float(rng.uniform(0.3, 1.0))
        sample = OdometrySample(
            sample.t,
            sample.transform_camera_to_odom,
            sample.linear_velocity_in_odom,
            sample.angular_velocity_in_odom,
            confidence,
        )
        yield sample, t + float(rng.choice([0.0, 0.004, 0.03, 0.2])), restart


@pytest.mark.parametrize("fuse_velocity", [True, False])
def test_compiled_filter_agrees_with_filterpy(fuse_velocity):
    """Same samples (rejects, outliers, gaps, relocalisation, restart): same estimates."""
    kw = {"fuse_velocity": fuse_velocity, "max_prediction": 0.05}
    compiled = OdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD, **kw)
    reference = ReferenceOdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD, **kw)
    outcomes = []
    for sample, query, restart in eventful_samples(seed=3 if fuse_velocity else 4):
        if restart:
            compiled.reset()
            reference.reset()
        fused = compiled.update(sample)
        assert fused == reference.update(sample)
        outcomes.append(fused)
        assert compiled.last_sample_time == reference.t
        T, v, w = reference.estimate(query)
        estimate = compiled.estimate(query)
        np.testing.assert_allclose(estimate.transform_body_to_world, T, rtol=0, atol=1e-9)
        np.testing.assert_allclose(estimate.linear_velocity_in_world, v, rtol=0, atol=1e-9)
        np.testing.assert_allclose(estimate.angular_velocity_in_world, w, rtol=0, atol=1e-9)
        assert estimate.age == pytest.approx(max(query - reference.t, 0.0), abs=1e-12)
        # one shared 2x2 covariance per block, P = P2 kron I3, as filterpy keeps it
        for P, offset in ((reference.kf_p.P, 13), (reference.kf_r.P, 16)):
            P2 = compiled.state[offset : offset + 3]
            expected = np.kron([[P2[0], P2[1]], [P2[1], P2[2]]], np.eye(3))
            np.testing.assert_allclose(P, expected, rtol=1e-9, atol=1e-15)
    assert compiled.rejected_count == reference.rejected_count == 4
    assert compiled.reset_count == reference.reset_count >= 1
    assert sum(outcomes) == len(outcomes) - 4


def test_filter_update_codes_and_the_jump_log(caplog):
    odometry = OdometryFilter(CAMERA_TO_BODY)
    assert odometry.update_from_array(sample_array(OdometrySample(1.0, np.eye(4)))) is (
        FilterUpdate.INITIALISED
    )
    moved = OdometrySample(1.005, transform_from(np.eye(3), [1e-4, 0, 0]))
    assert odometry.update_from_array(sample_array(moved)) is FilterUpdate.FUSED
    assert odometry.update_from_array(sample_array(moved)) is FilterUpdate.REJECTED
    with caplog.at_level("INFO", logger="cubix_mission.odometry"):
        jumped = OdometrySample(1.01, transform_from(np.eye(3), [0.3, 0, 0]))
        assert odometry.update_from_array(sample_array(jumped)) is FilterUpdate.RESET
    assert "odometry jump at t=1.010: reset" in caplog.text
    gap = OdometrySample(2.0, transform_from(np.eye(3), [0.3, 0, 0]))
    assert odometry.update_from_array(sample_array(gap)) is FilterUpdate.INITIALISED
    assert (odometry.rejected_count, odometry.reset_count) == (1, 1)


@njit
def _filter_loop(state, params, samples, queries, out):
    """A caller compiled with numba, as the batched 1 kHz loop will be."""
    codes = np.empty(samples.shape[0], dtype=np.int64)
    for k in range(samples.shape[0]):
        codes[k] = odometry_filter_update(state, params, samples[k])
        odometry_filter_estimate(state, params, queries[k], out[k])
    return codes


def test_kernels_run_inside_another_compiled_function():
    """The njit contract: arrays in, arrays out, same numbers as the Python API."""
    python = OdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD)
    compiled = OdometryFilter(CAMERA_TO_BODY, ODOM_TO_WORLD)
    events = list(eventful_samples(seed=5))[:320]  # rejects, an outlier, a gap
    samples = np.array([sample_array(s) for s, _, _ in events])
    assert samples.shape == (len(events), SAMPLE_SIZE)
    queries = np.array([q for _, q, _ in events])
    out = np.empty((len(events), BODY_SIZE))
    codes = _filter_loop(compiled.state, compiled.params, samples, queries, out)
    for k, (sample, query, _) in enumerate(events):
        assert (codes[k] != FilterUpdate.REJECTED) == python.update(sample)
        estimate = python.estimate(query)
        np.testing.assert_array_equal(out[k, 0:3], estimate.position)
        np.testing.assert_array_equal(out[k, 3:12].reshape(3, 3), estimate.rotation)
        q = quat_xyzw_from_matrix(estimate.rotation)
        np.testing.assert_allclose(out[k, 18:22], q, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(compiled.state, python.state)
    assert list(codes).count(FilterUpdate.INITIALISED) == 2  # the first sample, the gap


def test_so3_kernels_match_spatial_on_every_branch():
    """exp (tiny and finite angles), log (small, generic, near pi), quaternion (4 branches)."""
    rng = np.random.default_rng(8)
    vectors = [rng.normal(size=3) * s for s in (1e-10, 1e-7, 1e-3, 0.5, 2.0) for _ in range(5)]
    for axis in np.eye(3):
        vectors += [axis * (math.pi - 1e-5), axis * (math.pi - 1e-3), -axis * 3.0, axis * math.pi]
    vectors += [rng.normal(size=3) / math.sqrt(3) * (math.pi - 1e-5) for _ in range(5)]
    out9, out3, out4 = np.empty(9), np.empty(3), np.empty(4)
    branches = set()
    for phi in vectors:
        exp_so3_into(phi, out9)
        R = exp_so3(phi)
        np.testing.assert_allclose(out9.reshape(3, 3), R, rtol=0, atol=1e-15)
        log_so3_of(R.ravel(), out3)
        np.testing.assert_allclose(out3, log_so3(R), rtol=0, atol=1e-12)
        quat_xyzw_from_rotation(R.ravel(), out4)
        np.testing.assert_allclose(out4, quat_xyzw_from_matrix(R), rtol=0, atol=1e-15)
        d = np.diag(R)
        branches.add(-1 if d.sum() > 0 else int(np.argmax(d)))
    assert branches == {-1, 0, 1, 2}
