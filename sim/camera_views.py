"""Random camera poses looking at a planar target (tests and benchmarks of the tag camera)."""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["sample_camera_views"]


def sample_camera_views(
    rng: np.random.Generator,
    transform_target_to_world: np.ndarray,
    count: int,
    distance_range: tuple[float, float] = (0.5, 3.0),
    max_view_angle: float = math.radians(60.0),
    max_off_axis: float = math.radians(8.0),
    max_roll: float = math.radians(20.0),
) -> list[np.ndarray]:
    """Random optical-camera poses that look at a planar target (a tag) from its front.

    The camera centre lies at a distance uniform in ``distance_range`` from
    the target origin, in a direction uniform over the cone of half-angle
    ``max_view_angle`` about the target's z (normal). The optical axis points
    at the target origin, tilted by up to ``max_off_axis`` so the target is
    not always centred; the image "up" follows the target's y, rolled by up
    to ``max_roll`` about the optical axis.

    Args:
        rng: random source (all randomness comes from it).
        transform_target_to_world: 4x4 target pose.
        count: number of poses.
        distance_range: (min, max) distance [m].
        max_view_angle, max_off_axis, max_roll: [rad].

    Returns:
        ``count`` 4x4 ``transform_camera_to_world`` (optical frame).
    """
    T_t = np.asarray(transform_target_to_world, dtype=float)
    R_t, origin = T_t[:3, :3], T_t[:3, 3]
    views = []
    for _ in range(count):
        cos_theta = rng.uniform(math.cos(max_view_angle), 1.0)
        sin_theta = math.sqrt(max(0.0, 1.0 - cos_theta * cos_theta))
        phi = rng.uniform(0.0, 2.0 * math.pi)
        direction = R_t @ np.array(
            [sin_theta * math.cos(phi), sin_theta * math.sin(phi), cos_theta]
        )
        position = origin + rng.uniform(*distance_range) * direction
        z = -direction
        y = -R_t[:, 1] - (-R_t[:, 1] @ z) * z
        if np.linalg.norm(y) < 1e-6:  # looking along the target's y: any "up" will do
            y = np.cross(z, R_t[:, 0])
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        R_c = np.column_stack([x, y, z])
        roll = rng.uniform(-max_roll, max_roll)
        tilt_axis_angle = rng.uniform(0.0, 2.0 * math.pi)
        tilt = rng.uniform(0.0, max_off_axis)
        R_c = R_c @ _axis_rotation(np.array([0.0, 0.0, 1.0]), roll)
        axis = np.array([math.cos(tilt_axis_angle), math.sin(tilt_axis_angle), 0.0])
        R_c = R_c @ _axis_rotation(axis, tilt)
        T = np.eye(4)
        T[:3, :3] = R_c
        T[:3, 3] = position
        views.append(T)
    return views


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis, float) * angle)[0]
