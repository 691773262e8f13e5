"""What a pinhole camera sees of plane polygons, and in which order to paint them.

:func:`visible_planars` culls the surfaces and tags of a frame: those facing
away, behind the near plane or outside the image cost no pixel work.
:func:`painter_order` sorts the rest back to front: for each pair of polygons
whose outlines overlap, the plane depths ``z = (n . t) / (n . K^-1 (u, v, 1))``
on one ray through the overlap say which is drawn over the other. Used by
:class:`sim.camera.TagRenderer`.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

import cv2
import numpy as np

from drone.camera_model import CameraIntrinsics
from sim.pillar_tags import TAG_CELLS, PlacedTag, Surface

__all__ = [
    "Planar",
    "clip_near",
    "clip_to_image",
    "depth_at",
    "painter_order",
    "project",
    "visible_planars",
]


class Planar(NamedTuple):
    """A visible plane polygon of one frame: a surface or a tag, in painter's terms."""

    tag: PlacedTag | None  # None: a surface
    level: float  # grey of a surface
    R: np.ndarray  # plane -> camera rotation
    t: np.ndarray  # plane origin in camera [m]
    polygon: np.ndarray  # (N, 2) float32 [px], convex, clipped to the image
    corners: np.ndarray  # (4, 2) [px] of the whole (tag: textured square incl. quiet zone)
    side: float  # tag: textured square edge [m]


def project(intrinsics: CameraIntrinsics, points_in_camera: np.ndarray) -> np.ndarray:
    """Ideal pinhole pixels (N, 2) of points (N, 3) in the optical camera frame [px]."""
    K = intrinsics
    z = points_in_camera[:, 2]
    return np.column_stack(
        [
            K.fx * points_in_camera[:, 0] / z + K.cx,
            K.fy * points_in_camera[:, 1] / z + K.cy,
        ]
    )


def clip_near(points: np.ndarray, near: float) -> np.ndarray:
    """Clip a convex polygon (N, 3) in the camera frame to z >= near (Sutherland-Hodgman)."""
    out = []
    for i in range(len(points)):
        a, b = points[i], points[(i + 1) % len(points)]
        a_in, b_in = a[2] >= near, b[2] >= near
        if a_in:
            out.append(a)
        if a_in != b_in:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out).reshape(-1, 3)


def clip_to_image(pixels: np.ndarray, image_rect: np.ndarray) -> np.ndarray | None:
    """The part of a convex polygon [px] inside ``image_rect`` (4, 2), or None when none is."""
    polygon = np.ascontiguousarray(pixels, dtype=np.float32)
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    rect = image_rect
    if lo[0] > rect[2, 0] or lo[1] > rect[2, 1] or hi[0] < rect[0, 0] or hi[1] < rect[0, 1]:
        return None
    if lo[0] >= rect[0, 0] and lo[1] >= rect[0, 1] and hi[0] <= rect[2, 0] and hi[1] <= rect[2, 1]:
        return polygon
    area, clipped = cv2.intersectConvexConvex(polygon, rect)
    if area <= 1e-6 or clipped is None:
        return None
    return clipped.reshape(-1, 2)


def visible_planars(
    transform_world_to_camera: np.ndarray,
    surfaces: Iterable[Surface],
    tags: Iterable[PlacedTag],
    intrinsics: CameraIntrinsics,
    image_rect: np.ndarray,
    *,
    near: float,
    surface_level: float,
    quiet_zone_cells: int,
) -> list[Planar]:
    """Surfaces and tags facing the camera, in front of it and in the image (culling).

    Args:
        transform_world_to_camera: 4x4 world -> optical camera frame.
        surfaces, tags: what the world holds.
        intrinsics: the camera's projection.
        image_rect: the image's outline [px] (pixel centres at integers).
        near: near clipping distance [m]; a surface is clipped to it, a tag
            partly nearer is skipped.
        surface_level: grey of the surfaces [0..255].
        quiet_zone_cells: white margin around a tag's black border [cells].
    """
    items = []
    for surface in surfaces:
        T = transform_world_to_camera @ surface.transform_surface_to_world
        R, t = T[:3, :3], T[:3, 3]
        if float(R[:, 2] @ t) >= 0.0:  # back face (camera behind the plane)
            continue
        hw, hh = 0.5 * surface.width, 0.5 * surface.height
        local = np.array([[-hw, hh, 0.0], [hw, hh, 0.0], [hw, -hh, 0.0], [-hw, -hh, 0.0]])
        polygon = clip_near(local @ R.T + t, near)
        if len(polygon) < 3:
            continue
        pixels = project(intrinsics, polygon)
        clipped = clip_to_image(pixels, image_rect)
        if clipped is not None:
            items.append(Planar(None, surface_level, R, t, clipped, pixels, 0.0))
    cells = TAG_CELLS + 2 * quiet_zone_cells
    for tag in tags:
        T = transform_world_to_camera @ tag.transform_tag_to_world
        R, t = T[:3, :3], T[:3, 3]
        if float(R[:, 2] @ t) >= 0.0:  # back face
            continue
        side = tag.size * cells / TAG_CELLS  # textured square incl. quiet zone [m]
        h = 0.5 * side
        local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        corners = local @ R.T + t
        if np.any(corners[:, 2] < near):  # partly behind the camera: skip
            continue
        pixels = project(intrinsics, corners)
        clipped = clip_to_image(pixels, image_rect)
        if clipped is not None:
            items.append(Planar(tag, 0.0, R, t, clipped, pixels, side))
    return items


def depth_at(item: Planar, pixel: np.ndarray, intrinsics: CameraIntrinsics) -> float:
    """Depth (optical z) of the item's plane on the ray through ``pixel`` [m]."""
    K = intrinsics
    ray = np.array([(pixel[0] - K.cx) / K.fx, (pixel[1] - K.cy) / K.fy, 1.0])
    n = item.R[:, 2]
    return float(n @ item.t) / float(n @ ray)


def painter_order(items: list[Planar], intrinsics: CameraIntrinsics) -> list[Planar]:
    """Back to front, from the depth order of each pair whose outlines overlap.

    Two convex plane polygons that do not cross in space keep one depth
    order over the whole of their overlap, so one depth comparison on a
    ray through the overlap decides which is drawn over the other. A tag
    wins the tie against the face it is printed on (1 mm). The order is a
    topological sort of these pairs; a cycle (three or more polygons
    overlapping each other in turn, impossible for disjoint convex
    pillars) is broken by the polygons' mean depth.
    """
    n = len(items)
    if n <= 1:
        return items
    behind: list[set[int]] = [set() for _ in range(n)]  # behind[i]: drawn before i
    boxes = [(p.polygon.min(axis=0), p.polygon.max(axis=0)) for p in items]
    for i in range(n):
        for j in range(i + 1, n):
            (lo_i, hi_i), (lo_j, hi_j) = boxes[i], boxes[j]
            if np.any(lo_i >= hi_j) or np.any(lo_j >= hi_i):
                continue
            area, overlap = cv2.intersectConvexConvex(items[i].polygon, items[j].polygon)
            if area <= 1e-3 or overlap is None:
                continue
            centre = overlap.reshape(-1, 2).mean(axis=0)
            zi = depth_at(items[i], centre, intrinsics)
            zj = depth_at(items[j], centre, intrinsics)
            bias_i = 1e-3 if items[i].tag is not None else 0.0
            bias_j = 1e-3 if items[j].tag is not None else 0.0
            if zi - bias_i < zj - bias_j:
                behind[i].add(j)
            else:
                behind[j].add(i)
    order, done = [], [False] * n
    while len(order) < n:
        ready = [i for i in range(n) if not done[i] and all(done[j] for j in behind[i])]
        if not ready:  # a cycle: take the farthest remaining polygon
            ready = [max((i for i in range(n) if not done[i]), key=lambda i: items[i].t[2])]
        for i in ready:
            done[i] = True
            order.append(items[i])
    return order
