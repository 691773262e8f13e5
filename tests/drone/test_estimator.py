"""Tag map and the tag/odometry fusion of drone.estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cubix_mission.environment import AprilTagPlacement, Pillar
from cubix_mission.errors import ConfigError
from drone.apriltag import TagDetection, TagQuality
from drone.estimator import EstimatorConfig, PillarEstimator, TagMap, yaw_of
from drone.link import DroneState
from sim.camera import tag_transforms_for_pillar
from sim.drones import SimDroneConfig, rotation_from_yaw_tilt

TAGS = (
    AprilTagPlacement(0, "+x", 0.10, 1.95, 0.1),
    AprilTagPlacement(1, "-x", 0.10, 1.95, -0.2),
    AprilTagPlacement(2, "+y", 0.10, 1.90),
    AprilTagPlacement(3, "-y", 0.12, 2.0, 0.05),
)
PILLAR = Pillar("pa", np.array([0.4, 1.5]), np.array([0.35, 0.70]), 1.5, 2.6, TAGS)
CAMERA_TO_BODY = SimDroneConfig().transform_camera_to_body


def test_tag_map_matches_the_renderers_placement():
    """Two independent placements of the same tags agree (pillar frame origin (x, y, 0))."""
    tag_map = TagMap.from_pillar(PILLAR)
    origin = np.array([0.4, 1.5, 0.0])
    for placed in tag_transforms_for_pillar(PILLAR):
        size, T = tag_map.tags[placed.tag_id]
        assert size == placed.size
        np.testing.assert_allclose(T[:3, :3], placed.transform_tag_to_world[:3, :3], atol=1e-12)
        np.testing.assert_allclose(T[:3, 3] + origin, placed.transform_tag_to_world[:3, 3])
    with pytest.raises(ConfigError, match="tag id 0 is used twice"):
        TagMap.from_pillar(Pillar("p", np.zeros(2), np.ones(2), 0, 3, (TAGS[0], TAGS[0])))


def body_pose(position, yaw, roll=0.0, pitch=0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_from_yaw_tilt(yaw, roll, pitch)
    T[:3, 3] = position
    return T


def detection_from(tag_map: TagMap, tag_id: int, T_body_pillar: np.ndarray) -> TagDetection:
    """What a perfect detector reports for a body pose (pillar frame)."""
    T_tag_pillar = tag_map.tags[tag_id][1]
    T_cam_pillar = T_body_pillar @ CAMERA_TO_BODY
    T_tag_cam = np.linalg.inv(T_cam_pillar) @ T_tag_pillar
    d = float(np.linalg.norm(T_tag_cam[:3, 3]))
    return TagDetection(
        tag_id, np.zeros((4, 2)), TagQuality.GOOD, T_tag_cam, T_tag_cam[:3, 3], 0.1, 0.0, d, 0.2
    )


def state(t, position, yaw, velocity=(0.0, 0.0, 0.0)) -> DroneState:
    return DroneState(t, np.asarray(position), yaw, np.asarray(velocity), 1.0, True, True, True)


def test_a_tag_gives_the_drone_pose_in_the_pillar_frame():
    tag_map = TagMap.from_pillar(PILLAR)
    est = PillarEstimator(tag_map, CAMERA_TO_BODY, [0, 0, 0], 0.0)
    T = body_pose([0.7, 0.2, 1.9], math.radians(170.0), roll=0.05, pitch=-0.08)
    position, yaw = est.measurement(detection_from(tag_map, 0, T))
    np.testing.assert_allclose(position, T[:3, 3], atol=1e-9)
    assert yaw == pytest.approx(yaw_of(T[:3, :3]), abs=1e-9)


def test_fusion_tracks_a_drifting_odometry_through_delayed_frames_and_gaps():
    """Truth: a 0.35 m/s circle in the pillar frame. The odom -> pillar offset random-walks
    (1 cm/sqrt(s) per axis, 0.3 deg/sqrt(s)); frames arrive 0.1 s late with 1 cm / 1 deg
    noise and stop for 3 s. With tags the fused pose stays within 3 cm (RMS 1.5 cm) of the
    truth (without the frame-time odometry it would lag 3.5 cm behind); in the gap the
    error grows no more than the drift allows (3 sigma of sqrt(3) 1 cm/sqrt(s) per axis)."""
    rng = np.random.default_rng(7)
    tag_map = TagMap.from_pillar(PILLAR)
    offset_t, offset_yaw = np.array([0.6, -1.8, 0.05]), 1.2
    est = PillarEstimator(tag_map, CAMERA_TO_BODY, offset_t + [0.3, -0.2, 0.1], offset_yaw + 0.1)
    dt, radius, speed = 0.04, 0.8, 0.35
    history, errors = [], []
    for k in range(int(30.0 / dt)):
        t = k * dt
        angle = speed * t / radius
        p = np.array([radius * math.cos(angle), radius * math.sin(angle), 1.9])
        yaw = angle + math.pi  # facing the axis
        offset_t = offset_t + 0.01 * math.sqrt(dt) * rng.standard_normal(3)
        offset_yaw += math.radians(0.3) * math.sqrt(dt) * rng.standard_normal()
        c, s = math.cos(offset_yaw), math.sin(offset_yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        est.add_odometry(state(t, R.T @ (p - offset_t), yaw - offset_yaw))
        history.append((t, p, yaw))
        frame_k = k - round(0.1 / dt)
        if frame_k >= 0 and not 14.0 <= t < 17.0:
            t_f, p_f, yaw_f = history[frame_k]
            noisy = body_pose(p_f + 0.01 * rng.standard_normal(3), yaw_f + 0.017 * rng.normal())
            tag = 0 if math.cos(angle) > 0 else 1
            est.update([detection_from(tag_map, tag, noisy)], t_f)
        if t > 3.0:
            errors.append((14.0 <= t < 17.5, np.linalg.norm(est.pose()[0] - p)))
    seen = np.array([e for gap, e in errors if not gap])
    blind = np.array([e for gap, e in errors if gap])
    assert seen.max() < 0.03 and math.sqrt(np.mean(seen**2)) < 0.015
    assert blind.max() < 0.015 + 3 * math.sqrt(3.0) * 0.01 * math.sqrt(3.0)
    # an outlier after convergence is gated out
    t += dt
    est.add_odometry(state(t, R.T @ (p - offset_t), yaw - offset_yaw))
    wrong = body_pose(p + [1.0, 0.0, 0.0], yaw)
    (fix,) = est.update([detection_from(tag_map, 0, wrong)], t)
    assert not fix.accepted and fix.mahalanobis > EstimatorConfig().gate
    assert np.linalg.norm(est.pose()[0] - p) < 0.03


def test_estimator_inputs_are_checked():
    with pytest.raises(ConfigError, match="EstimatorConfig.gate must be finite and > 0"):
        EstimatorConfig(gate=0.0)
    est = PillarEstimator(TagMap.from_pillar(PILLAR), CAMERA_TO_BODY, [0, 0, 0], 0.0)
    with pytest.raises(ConfigError, match="no odometry yet"):
        est.pose()
    assert est.update([], 0.0) == []  # no odometry to match the frame: nothing fused
