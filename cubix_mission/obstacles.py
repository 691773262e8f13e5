"""Geometry of wires against obstacles: straight segments vs boxes, cylinders, segments.

Used by the preflight check. A wire is a straight segment from its exit point to
its anchor; an obstacle is an axis-aligned box (platform tops, pillars) or a
vertical cylinder (tree trunks). Distances in [m], world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cubix_mission.environment import Environment

__all__ = [
    "Obstacle",
    "obstacles_of",
    "segment_hits_box",
    "segment_hits_cylinder",
    "segment_distance",
]

#: thickness given to a platform's top when checking wires against it [m]
PLATFORM_THICKNESS = 0.05


@dataclass(frozen=True)
class Obstacle:
    """A named obstacle: ``kind`` ``"box"`` (``lo``, ``hi`` corners) or
    ``"cylinder"`` (vertical axis through ``lo[:2]``, radius ``radius``, z from
    ``lo[2]`` to ``hi[2]``)."""

    name: str
    kind: str
    lo: np.ndarray
    hi: np.ndarray
    radius: float = 0.0

    def hit_by(self, p: np.ndarray, q: np.ndarray, margin: float = 0.0) -> bool:
        if self.kind == "box":
            return segment_hits_box(p, q, self.lo - margin, self.hi + margin)
        return segment_hits_cylinder(
            p, q, self.lo[:2], self.radius + margin, self.lo[2], self.hi[2]
        )


def obstacles_of(environment: Environment) -> list[Obstacle]:
    """Platform tops (as slabs), pillars (boxes) and tree trunks (cylinders)."""
    out = []
    for p in environment.platforms:
        c, s = np.asarray(p.center, float), np.asarray(p.size, float)
        out.append(
            Obstacle(
                p.name,
                "box",
                np.array([c[0] - s[0] / 2, c[1] - s[1] / 2, c[2] - PLATFORM_THICKNESS]),
                np.array([c[0] + s[0] / 2, c[1] + s[1] / 2, c[2]]),
            )
        )
    for p in environment.pillars:
        c, s = np.asarray(p.position, float), np.asarray(p.size, float)
        out.append(
            Obstacle(
                p.name,
                "box",
                np.array([c[0] - s[0] / 2, c[1] - s[1] / 2, p.z_bottom]),
                np.array([c[0] + s[0] / 2, c[1] + s[1] / 2, p.z_top]),
            )
        )
    for t in environment.trees:
        c = np.asarray(t.position, float)
        out.append(
            Obstacle(
                t.name,
                "cylinder",
                np.array([c[0], c[1], 0.0]),
                np.array([c[0], c[1], t.height]),
                float(t.radius),
            )
        )
    return out


def segment_hits_box(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Does the closed segment p-q intersect the box [lo, hi]? (slab method)"""
    d = q - p
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if p[k] < lo[k] or p[k] > hi[k]:
                return False
            continue
        a, b = (lo[k] - p[k]) / d[k], (hi[k] - p[k]) / d[k]
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
        if t0 > t1:
            return False
    return True


def segment_hits_cylinder(p, q, axis_xy, radius, z_lo, z_hi) -> bool:
    """Does the segment p-q pass within ``radius`` of a vertical axis between z_lo, z_hi?"""
    p, q = np.asarray(p, float), np.asarray(q, float)
    d = q - p
    c = np.asarray(axis_xy, float)
    # minimise |(p + t d)_xy - c|^2 over t in [0, 1] with the z range clipped
    t_lo, t_hi = 0.0, 1.0
    if abs(d[2]) > 1e-12:
        a, b = (z_lo - p[2]) / d[2], (z_hi - p[2]) / d[2]
        a, b = min(a, b), max(a, b)
        t_lo, t_hi = max(t_lo, a), min(t_hi, b)
        if t_lo > t_hi:
            return False
    elif not z_lo <= p[2] <= z_hi:
        return False
    dxy = d[:2]
    denom = float(dxy @ dxy)
    t = 0.0 if denom < 1e-15 else float(np.clip((c - p[:2]) @ dxy / denom, t_lo, t_hi))
    return float(np.linalg.norm(p[:2] + t * dxy - c)) < radius


def segment_distance(p1, q1, p2, q2) -> float:
    """Smallest distance between two segments (closed form, clamped)."""
    p1, q1, p2, q2 = (np.asarray(x, float) for x in (p1, q1, p2, q2))
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    c, b = d1 @ r, d1 @ d2
    denom = a * e - b * b
    s = float(np.clip((b * f - c * e) / denom, 0.0, 1.0)) if denom > 1e-12 else 0.0
    t = (b * s + f) / e if e > 1e-12 else 0.0
    if t < 0.0:
        t, s = 0.0, float(np.clip(-c / a, 0.0, 1.0)) if a > 1e-12 else 0.0
    elif t > 1.0:
        t, s = 1.0, float(np.clip((b - c) / a, 0.0, 1.0)) if a > 1e-12 else 0.0
    return float(np.linalg.norm(p1 + s * d1 - (p2 + t * d2)))
