"""AprilTags and faces of pillars, placed in the world for :mod:`sim.camera`.

Tag frame (as in :mod:`drone.apriltag`): origin at the tag centre, z out of
the face, x to the tag's right and y up as seen when looking at the tag. A face
frame is alike: x right, y up, z outward, origin at the face centre.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cubix_mission.environment import Pillar
from cubix_mission.errors import ConfigError

__all__ = [
    "TAG_CELLS",
    "PlacedTag",
    "Surface",
    "pillar_surfaces",
    "tag_transforms_for_pillar",
]

TAG_CELLS = 8  # 6 x 6 data bits + a 1-cell black border


class PlacedTag(NamedTuple):
    """A 36h11 tag in the world: id, black-border edge length [m], pose."""

    tag_id: int
    size: float
    transform_tag_to_world: np.ndarray


class Surface(NamedTuple):
    """A flat uniformly lit rectangle (a pillar face) centred on its frame origin.

    ``width`` along its x, ``height`` along its y [m]; z is the outward normal.
    """

    width: float
    height: float
    transform_surface_to_world: np.ndarray


_FACE_NORMALS = {
    "+x": np.array([1.0, 0.0, 0.0]),
    "-x": np.array([-1.0, 0.0, 0.0]),
    "+y": np.array([0.0, 1.0, 0.0]),
    "-y": np.array([0.0, -1.0, 0.0]),
}


def _face_frame(pillar: Pillar, face: str) -> tuple[np.ndarray, float]:
    """Rotation of a face frame (x right, y up, z outward) and the face's width [m]."""
    if face not in _FACE_NORMALS:
        raise ConfigError(
            f"pillar {pillar.name!r}: unknown face {face!r}; choose one of {list(_FACE_NORMALS)}"
        )
    z = _FACE_NORMALS[face]
    y = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z)
    width = float(pillar.size[1] if face in ("+x", "-x") else pillar.size[0])
    return np.column_stack([x, y, z]), width


def _face_centre(pillar: Pillar, face: str, z: float) -> np.ndarray:
    half_depth = 0.5 * float(pillar.size[0] if face in ("+x", "-x") else pillar.size[1])
    centre = np.array([pillar.position[0], pillar.position[1], z], dtype=float)
    return centre + half_depth * _FACE_NORMALS[face]


def tag_transforms_for_pillar(pillar: Pillar) -> list[PlacedTag]:
    """Poses of the pillar's AprilTags on its faces.

    A tag on face ``+x`` lies in the plane ``x = position_x + size_x / 2``
    facing +x (outward), centre at z = ``height``, shifted by ``offset`` along
    the tag's own x axis (to the right as seen from outside). Its axes are
    z = outward normal, y = world up, x = y cross z.

    Raises:
        ConfigError: unknown face, or a tag that does not fit on its face.
    """
    placed = []
    for tag in pillar.tags:
        rotation, width = _face_frame(pillar, tag.face)
        half = 0.5 * tag.size
        if tag.size <= 0.0 or abs(tag.offset) + half > 0.5 * width + 1e-9:
            raise ConfigError(
                f"pillar {pillar.name!r} tag {tag.tag_id}: size {tag.size} m at offset "
                f"{tag.offset} m does not fit on face {tag.face} ({width} m wide)"
            )
        if not (pillar.z_bottom <= tag.height - half and tag.height + half <= pillar.z_top):
            raise ConfigError(
                f"pillar {pillar.name!r} tag {tag.tag_id}: height {tag.height} m +- {half} m "
                f"is outside the pillar [{pillar.z_bottom}, {pillar.z_top}] m"
            )
        T = np.eye(4)
        T[:3, :3] = rotation
        T[:3, 3] = _face_centre(pillar, tag.face, tag.height) + tag.offset * rotation[:, 0]
        placed.append(PlacedTag(int(tag.tag_id), float(tag.size), T))
    return placed


def pillar_surfaces(pillar: Pillar) -> list[Surface]:
    """The four side faces of a pillar, each facing outward."""
    z_mid = 0.5 * (pillar.z_bottom + pillar.z_top)
    out = []
    for face in _FACE_NORMALS:
        rotation, width = _face_frame(pillar, face)
        T = np.eye(4)
        T[:3, :3] = rotation
        T[:3, 3] = _face_centre(pillar, face, z_mid)
        out.append(Surface(width, pillar.z_top - pillar.z_bottom, T))
    return out
