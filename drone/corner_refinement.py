"""Tag corner refinement by straight-edge fitting (refinement ``"edges"``).

aruco's SUBPIX refinement runs ``cv2.cornerSubPix`` on each corner. For the
L-shaped outer corner of a tag (a black square on a white quiet zone) that
estimate is biased along the corner's bisector, towards the inside, by an
amount that grows with blur: 0.1-0.4 px on the simulator's images, which
makes the tag look smaller and its distance ~0.5-1 % too long (see
docs/apriltag.md). The AprilTag library avoids this by fitting lines to the
tag's sides; :func:`refine_corners_by_edges` does the same, starting from the
SUBPIX corners, at a small fraction of the APRILTAG refinement's cost.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit

from drone.camera_model import CameraIntrinsics

__all__ = ["refine_corners_by_edges"]


def _line_intersection(p, d, q, e) -> np.ndarray | None:
    """Intersection of the lines p + a d and q + b e, None when (near) parallel."""
    det = d[0] * (-e[1]) - d[1] * (-e[0])
    if abs(det) < 1e-9:
        return None
    a = ((q[0] - p[0]) * (-e[1]) - (q[1] - p[1]) * (-e[0])) / det
    return p + a * d


@njit(cache=True)
def _linspace(start, stop, num):
    """``np.linspace(start, stop, num)`` to the bit (``i * step + start``, the last
    ``stop``), without its Python overhead (8 us of a 20 us side fit)."""
    out = np.empty(num)
    step = (stop - start) / (num - 1)
    for i in range(num):
        out[i] = i * step + start
    out[num - 1] = stop
    return out


@njit(cache=True)
def _bilinear(patch, x, y):
    """``patch`` at (x, y) [px], bilinear, the border replicated (cv2.BORDER_REPLICATE)."""
    h, w = patch.shape
    x = min(max(x, 0.0), w - 1.0)
    y = min(max(y, 0.0), h - 1.0)
    i, j = min(int(y), h - 2), min(int(x), w - 2)
    fy, fx = y - i, x - j
    top = patch[i, j] * (1.0 - fx) + patch[i, j + 1] * fx
    bottom = patch[i + 1, j] * (1.0 - fx) + patch[i + 1, j + 1] * fx
    return top * (1.0 - fy) + bottom * fy


@njit(cache=True)
def _edge_points(patch, a, b, outward, along, offsets, out):
    """The edge crossings of one side into ``out`` (count, 2) [px, patch frame]; returns
    how many rows found one. Per row ``k`` of ``along``, the profile across the side
    (at ``offsets`` along ``outward``) is levelled half-way between its ends; the edge
    is the rising zero crossing nearest the profile's middle, interpolated linearly;
    rows whose ends differ by 20 grey levels or less are skipped."""
    n = offsets.shape[0]
    profile = np.empty(n)
    found = 0
    middle = 0.5 * (n - 2)
    step = offsets[1] - offsets[0]
    for k in range(along.shape[0]):
        bx = a[0] + along[k] * (b[0] - a[0])
        by = a[1] + along[k] * (b[1] - a[1])
        for m in range(n):
            profile[m] = _bilinear(
                patch, bx + offsets[m] * outward[0], by + offsets[m] * outward[1]
            )
        low, high = profile[0], profile[n - 1]
        if not high - low > 20.0:
            continue
        half = 0.5 * (low + high)
        best, best_cost = -1, np.inf
        for m in range(n - 1):
            if profile[m] - half < 0.0 and profile[m + 1] - half >= 0.0:
                cost = abs(m - middle)
                if cost < best_cost:
                    best, best_cost = m, cost
        if best < 0:
            continue
        l0, l1 = profile[best] - half, profile[best + 1] - half
        edge = offsets[best] + l0 / (l0 - l1) * step
        out[found, 0] = bx + edge * outward[0]
        out[found, 1] = by + edge * outward[1]
        found += 1
    return found


def refine_corners_by_edges(
    grey: np.ndarray, corners: np.ndarray, intrinsics: CameraIntrinsics, passes: int = 2
) -> np.ndarray:
    """Refine tag corners as intersections of lines fitted to the tag's four edges.

    ``cornerSubPix`` locates an L-shaped corner (black square on white) with a
    bias along the corner's bisector that grows with blur (0.1-0.4 px here,
    see docs/apriltag.md). Straight edges have no such bias: along the normal
    of each side, at points away from the corners, the edge is where the
    intensity crosses half-way between the black border (inside) and the
    white quiet zone (outside); a symmetric blur leaves that crossing in
    place. Each side gets a Huber line fit through its edge points, and each
    corner is the intersection of its two sides. The profile reaches
    ``0.45`` of a cell across the edge (clipped to [0.75, 4] px) so it stays
    inside the one-cell border and quiet zone. With lens distortion, edge
    points are undistorted before the fit and corners distorted back.

    Args:
        grey: the image (uint8).
        corners: (4, 2) initial corners [px], aruco's order (clockwise).
        intrinsics: camera intrinsics.
        passes: re-centre the profiles on the refined edges this many times.

    Returns:
        (4, 2) refined corners [px]; the input corners when a side is too short
        (< 8 px) or too few edge points are found.
    """
    corners = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    K, dist = intrinsics.camera_matrix, intrinsics.dist_coeffs
    # Work on a float patch around the tag (profiles sample at most ~8 px outside).
    u0 = max(int(np.floor(corners[:, 0].min())) - 10, 0)
    v0 = max(int(np.floor(corners[:, 1].min())) - 10, 0)
    u1 = min(int(np.ceil(corners[:, 0].max())) + 11, grey.shape[1])
    v1 = min(int(np.ceil(corners[:, 1].max())) + 11, grey.shape[0])
    patch = grey[v0:v1, u0:u1].astype(np.float64)
    origin = np.array([u0, v0], dtype=np.float64)
    current = corners
    for _ in range(passes):
        lines = []
        xy = current.tolist()  # the per-side set-up on Python floats (8 sides per tag)
        for i in range(4):
            (ax, ay), (bx, by) = xy[i], xy[(i + 1) % 4]
            length = math.hypot(bx - ax, by - ay)
            if length < 8.0:
                return corners
            dx, dy = (bx - ax) / length, (by - ay) / length
            outward = np.array([dy, -dx])  # interior is on the right in image coordinates
            (cx, cy), (ex, ey) = xy[(i + 2) % 4], xy[(i + 3) % 4]
            # Distance from this side's midpoint to the opposite side: 8 cells.
            mx, my, wx, wy = 0.5 * (ax + bx) - cx, 0.5 * (ay + by) - cy, ex - cx, ey - cy
            across = abs(wx * my - wy * mx) / max(math.hypot(wx, wy), 1e-9)
            reach = min(max(0.45 * across / 8.0, 0.75), 4.0)
            trim = min(0.3, (reach + 1.5) / length)
            count = int(min(max(length / 1.5, 6), 60))
            a, b = current[i], current[(i + 1) % 4]
            along = _linspace(trim, 1.0 - trim, count)
            offsets = _linspace(-reach, reach, math.ceil(2 * reach / 0.25) + 1)
            points = np.empty((count, 2))
            found = _edge_points(patch, a - origin, b - origin, outward, along, offsets, points)
            if found < 4:
                return corners
            points = points[:found] + origin
            if intrinsics.has_distortion:
                points = cv2.undistortPoints(points.reshape(-1, 1, 2), K, dist, P=K).reshape(-1, 2)
            vx, vy, x0, y0 = cv2.fitLine(
                points.astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01
            ).reshape(4)
            lines.append((np.array([x0, y0], float), np.array([vx, vy], float)))
        refined = []
        for i in range(4):
            p, d = lines[(i - 1) % 4]
            q, e = lines[i]
            x = _line_intersection(p, d, q, e)
            if x is None:
                return corners
            refined.append(x)
        refined = np.array(refined)
        if intrinsics.has_distortion:
            normalised = cv2.undistortPoints(refined.reshape(-1, 1, 2), K, None).reshape(-1, 2)
            object_points = np.column_stack([normalised, np.ones(4)])
            refined, _ = cv2.projectPoints(object_points, np.zeros(3), np.zeros(3), K, dist)
            refined = refined.reshape(4, 2)
        if np.max(np.linalg.norm(refined - corners, axis=1)) > 3.0:
            return corners  # the fit wandered off: keep aruco's corners
        current = refined
    return current
