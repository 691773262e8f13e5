"""Geometry helpers shared by the tag tests (independent of the code under test)."""

from __future__ import annotations

import math

import numpy as np


def tag_pose(centre, normal) -> np.ndarray:
    """Pose of a tag centred at ``centre`` facing ``normal`` (horizontal), y = world up."""
    z = np.asarray(normal, float) / np.linalg.norm(normal)
    y = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = centre
    return T


def look_at(position, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Optical camera pose (x right, y down, z forward) at ``position`` looking at ``target``."""
    position = np.asarray(position, float)
    z = np.asarray(target, float) - position
    z /= np.linalg.norm(z)
    y = -np.asarray(up, float)
    y = y - (y @ z) * z
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = position
    return T


def rotation_error_deg(Ra, Rb) -> float:
    c = 0.5 * (np.trace(np.asarray(Ra).T @ np.asarray(Rb)) - 1.0)
    return math.degrees(math.acos(float(np.clip(c, -1.0, 1.0))))
