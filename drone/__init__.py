"""Drone side: links, AprilTag detection, guidance.

Frames used here (see :mod:`drone.camera_model` and :mod:`drone.link`): the
drone ``body`` is FLU (x forward, y left, z up), its ``odom`` frame is z up,
and the camera's OpenCV optical frame (x right, y down, z forward) is named
``camera``. NED/FRD frames stay inside the protocol adapters.
"""

from drone.apriltag import (
    DEFAULT_REFINEMENT,
    Refinement,
    TagDetection,
    TagDetector,
    TagPoseLimits,
    TagQuality,
    estimate_tag_pose,
    tag_object_points,
)
from drone.camera_model import (
    TRANSFORM_CAMERA_TO_CAMERA_FLU,
    CameraIntrinsics,
    InvalidImageError,
    tello_edu_intrinsics,
    transform_camera_to_world_from_flu,
)
from drone.link import DroneLink, DroneState, Frame

__all__ = [
    "CameraIntrinsics",
    "DEFAULT_REFINEMENT",
    "DroneLink",
    "DroneState",
    "Frame",
    "InvalidImageError",
    "Refinement",
    "TRANSFORM_CAMERA_TO_CAMERA_FLU",
    "TagDetection",
    "TagDetector",
    "TagPoseLimits",
    "TagQuality",
    "estimate_tag_pose",
    "tag_object_points",
    "tello_edu_intrinsics",
    "transform_camera_to_world_from_flu",
]
