"""Segment-obstacle geometry against brute-force sampling."""

import numpy as np
import pytest

from cubix_mission.obstacles import segment_distance, segment_hits_box, segment_hits_cylinder


def sampled_points(p, q, n=4001):
    t = np.linspace(0, 1, n)[:, None]
    return p + t * (q - p)


@pytest.mark.parametrize("seed", range(150))
def test_box_and_cylinder_against_sampling(seed):
    rng = np.random.default_rng(seed)
    p, q = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    lo = rng.uniform(-0.5, 0.0, 3)
    hi = lo + rng.uniform(0.05, 0.6, 3)
    pts = sampled_points(p, q)
    inside = np.all((pts >= lo) & (pts <= hi), axis=1)
    # sampling can miss a corner graze: only compare when the sampled answer is clear
    margin_pts = np.all((pts >= lo + 1e-3) & (pts <= hi - 1e-3), axis=1)
    if margin_pts.any():
        assert segment_hits_box(p, q, lo, hi)
    elif not inside.any():
        near = np.all((pts >= lo - 1e-3) & (pts <= hi + 1e-3), axis=1)
        if not near.any():
            assert not segment_hits_box(p, q, lo, hi)
    c, r, z0, z1 = rng.uniform(-0.3, 0.3, 2), rng.uniform(0.05, 0.4), -0.5, rng.uniform(0, 0.8)
    rad = np.linalg.norm(pts[:, :2] - c, axis=1)
    zin = (pts[:, 2] >= z0) & (pts[:, 2] <= z1)
    if np.any((rad < r - 1e-3) & zin):
        assert segment_hits_cylinder(p, q, c, r, z0, z1)
    elif not np.any((rad < r + 1e-3) & (pts[:, 2] >= z0 - 1e-3) & (pts[:, 2] <= z1 + 1e-3)):
        assert not segment_hits_cylinder(p, q, c, r, z0, z1)


@pytest.mark.parametrize("seed", range(60))
def test_segment_distance_against_sampling(seed):
    rng = np.random.default_rng(1000 + seed)
    p1, q1, p2, q2 = (rng.uniform(-1, 1, 3) for _ in range(4))
    a, b = sampled_points(p1, q1, 801), sampled_points(p2, q2, 801)
    brute = np.min(np.linalg.norm(a[:, None] - b[None], axis=2))
    assert segment_distance(p1, q1, p2, q2) == pytest.approx(brute, abs=3e-3)
    assert segment_distance(p1, q1, p2, q2) <= brute + 1e-12
