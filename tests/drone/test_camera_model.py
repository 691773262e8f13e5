"""Camera intrinsics, the optical/FLU frame conversion and image validation."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from cubix_mission.errors import ConfigError
from drone.camera_model import (
    ROTATION_CAMERA_TO_CAMERA_FLU,
    CameraIntrinsics,
    InvalidImageError,
    tello_edu_intrinsics,
    transform_camera_to_world_from_flu,
    validate_image,
)


def test_tello_default_matches_the_documented_calibration():
    K = tello_edu_intrinsics()
    assert (K.width, K.height) == (960, 720)
    assert K.fx == pytest.approx(920.0) and K.fy == pytest.approx(920.0)
    assert (K.cx, K.cy) == (479.5, 359.5)
    # 920 px over 960 px: ~55 deg horizontal field of view.
    assert math.degrees(K.horizontal_fov) == pytest.approx(55.1, abs=0.2)
    np.testing.assert_array_equal(
        K.camera_matrix, [[920.0, 0.0, 479.5], [0.0, 920.0, 359.5], [0.0, 0.0, 1.0]]
    )
    assert K.dist_coeffs.shape == (5,) and not K.has_distortion


def test_scaled_intrinsics_project_like_a_resized_image():
    K = CameraIntrinsics(
        960, 720, 910.0, 915.0, 470.2, 351.7, dist=(-0.03, 0.1, 0.001, -0.002, 0.0)
    )
    half = K.scaled(0.5)
    assert (half.width, half.height) == (480, 360)
    point = np.array([[0.3, -0.2, 2.1]])
    full_px, _ = cv2.projectPoints(point, np.zeros(3), np.zeros(3), K.camera_matrix, K.dist_coeffs)
    half_px, _ = cv2.projectPoints(
        point, np.zeros(3), np.zeros(3), half.camera_matrix, half.dist_coeffs
    )
    # Pixel centres at integers: u_half = (u_full + 0.5) / 2 - 0.5.
    np.testing.assert_allclose(half_px.ravel(), (full_px.ravel() + 0.5) / 2 - 0.5, atol=1e-9)


def test_flu_to_optical_rotation_maps_the_named_axes():
    R = ROTATION_CAMERA_TO_CAMERA_FLU
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_array_equal(R @ [0, 0, 1], [1, 0, 0])  # optical forward = FLU x
    np.testing.assert_array_equal(R @ [1, 0, 0], [0, -1, 0])  # optical right = FLU -y
    np.testing.assert_array_equal(R @ [0, 1, 0], [0, 0, -1])  # optical down = FLU -z


def test_transform_from_flu_keeps_position_and_turns_axes():
    yaw = 0.7
    T_flu = np.eye(4)
    T_flu[:3, :3] = [
        [math.cos(yaw), -math.sin(yaw), 0],
        [math.sin(yaw), math.cos(yaw), 0],
        [0, 0, 1],
    ]
    T_flu[:3, 3] = [1.0, 2.0, 3.0]
    T = transform_camera_to_world_from_flu(T_flu)
    np.testing.assert_allclose(T[:3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(T[:3, 2], T_flu[:3, 0], atol=1e-12)  # looks along FLU forward
    np.testing.assert_allclose(T[:3, 1], [0.0, 0.0, -1.0], atol=1e-12)  # image down = world down


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"width": 0}, "image size must be positive"),
        ({"width": 640.5}, "whole pixels"),
        ({"fx": -1.0}, "focal lengths must be positive"),
        ({"cy": float("nan")}, "cy must be finite"),
        ({"dist": (0.1, 0.2)}, "dist must be 5 finite numbers"),
    ],
)
def test_bad_intrinsics_raise(kwargs, match):
    base = {"width": 640, "height": 480, "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0}
    with pytest.raises(ConfigError, match=match):
        CameraIntrinsics(**{**base, **kwargs})


def test_bad_scale_factor_raises():
    K = tello_edu_intrinsics()
    with pytest.raises(ConfigError, match="not whole pixels"):
        K.scaled(0.3333)
    with pytest.raises(ConfigError, match="positive and finite"):
        K.scaled(0.0)


def test_validate_image_accepts_grey_and_bgr():
    K = tello_edu_intrinsics().scaled(0.25)
    grey = np.full((K.height, K.width), 77, np.uint8)
    assert validate_image(grey, K) is grey
    bgr = np.dstack([grey, grey, grey])
    np.testing.assert_array_equal(validate_image(bgr, K), grey)


@pytest.mark.parametrize(
    ("image", "match"),
    [
        ([[0, 1], [2, 3]], "must be a numpy uint8 array"),
        (np.zeros((180, 240), np.float32), "dtype must be uint8"),
        (np.zeros((180, 240, 4), np.uint8), r"shape must be \(H, W\) grey or \(H, W, 3\) BGR"),
        (np.zeros((360, 480), np.uint8), "image is 480 x 360 px but the intrinsics are 240 x 180"),
    ],
)
def test_validate_image_rejects_bad_images(image, match):
    K = tello_edu_intrinsics().scaled(0.25)
    with pytest.raises(InvalidImageError, match=match):
        validate_image(image, K)
