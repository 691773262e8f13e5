"""Drone (flying-anchor) metrics of the review, from ``/drone/<name>/{state,tag}``.

Frames: a pillar frame ``pillar/<name>`` has the world's axes and its origin on
the pillar's axis at world height 0 (``environment.AprilTagPlacement``: "pillar
frame = world axes"; tag heights are world z), so
``p_world = p_pillar + [x_pillar, y_pillar, 0]``.

- winding angle: the angle the drone swept about the pillar axis (seen from
  above, counter-clockwise positive), ``theta = unwrap(atan2(y - y_p, x - x_p))``,
  ``theta_end - theta_start`` [rad];
- closest approach: the smallest distance from the drone position to the
  pillar's box [m] (0 inside);
- tag coverage: over the drone's time window, the gaps between camera frames
  with at least one detection (window ends included); gaps longer than
  ``tag_gap`` count fully as time without a tag;
- estimate error: the tag estimate (pillar frame, mapped to world) against the
  drone's true position where the log has one (``/sim/truth.drones[]`` with
  ``name`` and ``position``, interpolated in time).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cubix_mission.review.data import DroneData, Series

__all__ = ["pillars_of", "world_positions", "distance_to_pillar", "drone_summary"]


def pillars_of(environment: dict) -> dict[str, dict[str, Any]]:
    """Pillar name -> ``center`` (x, y) [m], ``size`` (x, y) [m], ``z_bottom``, ``z_top`` [m]."""
    out = {}
    for p in environment.get("pillars") or []:
        out[str(p["name"])] = {
            "center": np.asarray(p["position"], dtype=float)[:2],
            "size": np.asarray(p["size"], dtype=float)[:2],
            "z_bottom": np.nan if p["z_bottom"] is None else float(p["z_bottom"]),
            "z_top": np.nan if p["z_top"] is None else float(p["z_top"]),
        }
    return out


def world_positions(positions: np.ndarray, frames: list[str], pillars: dict) -> np.ndarray:
    """Positions (n, 3) given in ``frames`` (``world`` or ``pillar/<name>``) in world [m].

    A row in an unknown frame becomes NaN.
    """
    out = np.full((len(frames), 3), np.nan)
    for k, frame in enumerate(frames):
        if frame == "world":
            out[k] = positions[k]
        elif frame.startswith("pillar/") and frame[7:] in pillars:
            c = pillars[frame[7:]]["center"]
            out[k] = positions[k] + np.array([c[0], c[1], 0.0])
    return out


def distance_to_pillar(points: np.ndarray, pillar: dict) -> np.ndarray:
    """Distance [m] of each point (n, 3) to the pillar's box, 0 inside."""
    c = np.array([*pillar["center"], 0.5 * (pillar["z_bottom"] + pillar["z_top"])])
    half = np.array([*(0.5 * pillar["size"]), 0.5 * (pillar["z_top"] - pillar["z_bottom"])])
    outside = np.maximum(np.abs(np.asarray(points) - c) - half, 0.0)
    return np.linalg.norm(outside, axis=1)


def _pillar_name(drone: DroneData, points: np.ndarray, pillars: dict) -> str | None:
    """The pillar named by the drone's frames, else the one it came closest to."""
    named = [f[7:] for f in [*drone.tag["frame"], *drone.state["frame"]] if f.startswith("pillar/")]
    named = [n for n in named if n in pillars]
    if named:
        return max(set(named), key=named.count)
    finite = points[np.all(np.isfinite(points), axis=1)]
    if not pillars or len(finite) == 0:
        return None
    return min(pillars, key=lambda n: float(np.min(distance_to_pillar(finite, pillars[n]))))


def _truth_track(truth: Series, name: str) -> tuple[np.ndarray, np.ndarray]:
    """True drone positions from ``/sim/truth.drones[]`` (empty if the log has none)."""
    if len(truth) == 0:
        return np.zeros(0), np.zeros((0, 3))
    times, rows = [], []
    for t, drones in zip(truth.t, truth["drones"], strict=True):
        for d in drones:
            if d.get("name") == name and d.get("position") is not None:
                times.append(t)
                rows.append(d["position"])
    return np.asarray(times, dtype=float), np.asarray(rows, dtype=float).reshape(-1, 3)


def _tag_coverage(
    tag: Series, t0: float, t1: float, window: tuple[float, float], tag_gap: float
) -> dict[str, Any] | None:
    mask = tag.window(t0, t1)
    if not mask.any():
        return None
    seen = tag.t[mask][tag["detections"][mask] > 0]
    edges = np.concatenate(([window[0]], seen, [window[1]]))
    gaps = np.diff(edges)
    return {
        "frames": int(mask.sum()),
        "frames_with_tag": int(len(seen)),
        "first_detection_t": float(seen[0]) if len(seen) else None,
        "longest_without_tag": float(gaps.max()) if len(gaps) else 0.0,
        "time_without_tag": float(gaps[gaps > tag_gap].sum()),
    }


def _estimate_error(
    drone: DroneData, pillars: dict, truth: Series, t0: float, t1: float
) -> dict[str, Any] | None:
    t_true, p_true = _truth_track(truth, drone.name)
    tag = drone.tag
    mask = tag.window(t0, t1) & np.asarray(tag["ok"], dtype=bool) if len(tag) else []
    if len(t_true) < 2 or not np.any(mask):
        return None
    sel = np.nonzero(mask)[0]
    sel = sel[(tag.t[sel] >= t_true[0]) & (tag.t[sel] <= t_true[-1])]
    if len(sel) == 0:
        return None
    est = world_positions(tag["position"][sel], [tag["frame"][k] for k in sel], pillars)
    ref = np.column_stack([np.interp(tag.t[sel], t_true, p_true[:, j]) for j in range(3)])
    err = np.linalg.norm(est - ref, axis=1)
    err = err[np.isfinite(err)]
    if len(err) == 0:
        return None
    return {
        "samples": int(len(err)),
        "position_rms": float(np.sqrt(np.mean(err**2))),
        "position_max": float(np.max(err)),
    }


def drone_summary(
    drone: DroneData, pillars: dict, truth: Series, t0: float, t1: float, tag_gap: float
) -> dict[str, Any]:
    """Metrics of one drone over ``[t0, t1)`` (see the module docstring for definitions)."""
    st = drone.state
    mask = st.window(t0, t1)
    frames = [f for f, m in zip(st["frame"], mask, strict=True) if m] if len(st) else []
    points = world_positions(st["position"][mask], frames, pillars) if len(st) else np.zeros((0, 3))
    times = st.t[mask]
    ok = np.all(np.isfinite(points), axis=1)
    out: dict[str, Any] = {
        "name": drone.name,
        "pillar": _pillar_name(drone, points, pillars),
        "samples": int(len(times)),
        "start": float(times[0]) if len(times) else None,
        "end": float(times[-1]) if len(times) else None,
        "path_length": float(np.sum(np.linalg.norm(np.diff(points[ok], axis=0), axis=1))),
        "winding_angle": None,
        "turns": None,
        "closest_approach": None,
        "closest_approach_t": None,
        "tag": None,
        "estimate_error": None,
    }
    pillar = pillars.get(out["pillar"]) if out["pillar"] else None
    if pillar is not None and ok.sum() >= 2:
        rel = points[ok, :2] - pillar["center"]
        theta = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
        out["winding_angle"] = float(theta[-1] - theta[0])
        out["turns"] = out["winding_angle"] / (2.0 * np.pi)
        dist = distance_to_pillar(points[ok], pillar)
        k = int(np.argmin(dist))
        out["closest_approach"] = float(dist[k])
        out["closest_approach_t"] = float(times[ok][k])
    tag_mask = drone.tag.window(t0, t1)
    if tag_mask.any() or len(times):
        spans = [*drone.tag.t[tag_mask], *times]
        out["tag"] = _tag_coverage(drone.tag, t0, t1, (min(spans), max(spans)), tag_gap)
    out["estimate_error"] = _estimate_error(drone, pillars, truth, t0, t1)
    return out
