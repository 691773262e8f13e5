"""Figures of flying anchors (paper Fig. exp3_data): top view and drone signals over time.

- ``drones_top``: top view of the pillars, the drone tracks and the CubiX track,
  coloured by run time (one colour bar); drone tracks dashed before the drone's
  first tag detection (a star at it); the wires (exit point, pillar contacts,
  anchor; ``/sim/truth``) at the last moment with the most wires attached;
- ``drones_time``: per drone over time: altitude [m], distance to its pillar's
  box [m], winding angle of its wire round the pillar [turns] (``/sim/truth``
  ``wraps``), a tag timeline (camera frames with a tag, without one) and the
  tag estimate's error against the true position [mm].

Drone positions are the simulator's truth where the log has it, else the
drone's own state (mapped to world, :func:`~cubix_mission.review.drones.world_positions`).
"""

from __future__ import annotations

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from cubix_mission.review.data import DroneData, RunData
from cubix_mission.review.drones import distance_to_pillar, pillars_of, world_positions
from cubix_mission.review.figures_style import draw_step_band, legend, paper_figure, shade_steps
from cubix_mission.review.intervals import flag_intervals

__all__ = ["drones_top_figure", "drones_time_figure", "drone_track", "winding_series"]


def drone_track(run: RunData, drone: DroneData, pillars: dict) -> tuple[np.ndarray, np.ndarray]:
    """Times and world positions (n, 3) of a drone: truth if logged, else its state."""
    if len(run.truth):
        times, rows = [], []
        for t, drones in zip(run.truth.t, run.truth["drones"], strict=True):
            for d in drones:
                if d.get("name") == drone.name and d.get("position") is not None:
                    times.append(t)
                    rows.append(d["position"])
        if len(times) >= 2:
            return np.asarray(times), np.asarray(rows, dtype=float).reshape(-1, 3)
    st = drone.state
    if len(st) == 0:
        return np.zeros(0), np.zeros((0, 3))
    return st.t, world_positions(st["position"], list(st["frame"]), pillars)


def winding_series(run: RunData, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Times and winding angles [rad] of the wire carried by drone ``name`` (``wraps``)."""
    times, values = [], []
    if len(run.truth):
        for t, wraps in zip(run.truth.t, run.truth["wraps"], strict=True):
            for w in wraps:
                if w.get("drone") == name and w.get("winding") is not None:
                    times.append(t)
                    values.append(float(w["winding"]))
    return np.asarray(times, dtype=float), np.asarray(values, dtype=float)


def _estimate_error(run: RunData, drone: DroneData, pillars: dict) -> tuple[np.ndarray, np.ndarray]:
    """Times and |tag estimate - true position| [m] of the valid estimates."""
    tag = drone.tag
    t_true, p_true = drone_track(run, drone, pillars) if len(run.truth) else (np.zeros(0), None)
    if len(tag) == 0 or len(t_true) < 2:
        return np.zeros(0), np.zeros(0)
    sel = np.nonzero(np.asarray(tag["ok"], dtype=bool))[0]
    sel = sel[(tag.t[sel] >= t_true[0]) & (tag.t[sel] <= t_true[-1])]
    est = world_positions(tag["position"][sel], [tag["frame"][k] for k in sel], pillars)
    ref = np.column_stack([np.interp(tag.t[sel], t_true, p_true[:, j]) for j in range(3)])
    return tag.t[sel], np.linalg.norm(est - ref, axis=1)


def _pillar_of(doc: dict, name: str) -> str | None:
    return next((d["pillar"] for d in doc["drones"] if d["name"] == name), None)


def drones_time_figure(run: RunData, doc: dict):
    pillars = pillars_of(run.metadata.get("environment") or {})
    names = list(run.drones)
    fig, band, axes = paper_figure(
        5, row_height=1.15, height_ratios=[1, 1, 1, 0.25 + 0.3 * len(names), 1]
    )
    draw_step_band(band, doc)
    alt, dist, wind, tags, err = axes
    for k, name in enumerate(names):
        drone = run.drones[name]
        color = f"C{k % 10}"
        t, points = drone_track(run, drone, pillars)
        if len(t):
            alt.plot(t, points[:, 2], color=color, lw=1.0, label=name)
            pillar = pillars.get(_pillar_of(doc, name) or "")
            if pillar is not None:
                ok = np.all(np.isfinite(points), axis=1)
                dist.plot(t[ok], distance_to_pillar(points[ok], pillar), color=color, lw=1.0)
        t_w, theta = winding_series(run, name)
        if len(t_w):
            wind.plot(t_w, theta / (2.0 * np.pi), color=color, lw=1.2)
        tag = drone.tag
        if len(tag):
            y = len(names) - 1 - k
            spans = [(s, e - s) for s, e, _ in flag_intervals(tag.t, np.ones(len(tag), bool), 0.3)]
            tags.broken_barh(spans, (y - 0.35, 0.7), color="0.85", lw=0)
            seen = np.asarray(tag["detections"]) > 0
            spans = [(s, e - s) for s, e, _ in flag_intervals(tag.t, seen, 0.0)]
            tags.broken_barh(spans, (y - 0.35, 0.7), color=color, lw=0)
        t_e, e = _estimate_error(run, drone, pillars)
        if len(t_e):
            err.plot(t_e, 1e3 * e, ".", color=color, ms=1.5)
    alt.set_ylabel("altitude [m]")
    dist.set_ylabel("to pillar [m]")
    dist.set_ylim(bottom=0.0)
    wind.set_ylabel("winding [turns]")
    tags.set_yticks(range(len(names)), names[::-1])
    tags.set_ylim(-0.6, len(names) - 0.4)
    tags.set_ylabel("tag")
    tags.grid(False, axis="y")
    err.set_ylabel("tag estimate\nerror [mm]")
    err.set_ylim(bottom=0.0)
    for ax in axes:
        shade_steps(ax, doc)
    extra = [
        (Rectangle((0, 0), 1, 1, color="0.85"), "camera frames, no tag"),
        (Rectangle((0, 0), 1, 1, color="0.4"), "tag detected (drone colour)"),
    ]
    legend(alt, extra=extra, ncol=len(names) + 2, below=True)
    fig.suptitle(f"{doc['mission']['name']}: flying anchors over time", fontsize=10)
    return fig


def _segments(points: np.ndarray) -> np.ndarray:
    return np.stack([points[:-1, :2], points[1:, :2]], axis=1)


def _wires(run: RunData, ax) -> float | None:
    """The wires (exit point, pillar contacts, anchor) at the last moment with the most
    attached; returns that time, None if none is drawn."""
    truth = run.truth
    if len(truth) == 0 or truth["anchors"].ndim != 3 or truth["exit_points"].ndim != 3:
        return None
    count = np.sum(np.asarray(truth["attached"], dtype=float) > 0.5, axis=1)
    if count.max(initial=0) == 0:
        return None
    k = len(count) - 1 - int(np.argmax(count[::-1]))
    anchors, exits = truth["anchors"][k], truth["exit_points"][k]
    attached = np.asarray(truth["attached"][k], dtype=float) > 0.5
    contacts = {w.get("winch"): w.get("contacts") or [] for w in truth["wraps"][k]}
    drawn = None
    for i in np.nonzero(attached[: min(len(anchors), len(exits))])[0]:
        path = [exits[i][:2], *[[c["x"], c["y"]] for c in contacts.get(int(i), [])], anchors[i][:2]]
        path = np.asarray(path, dtype=float)
        ax.plot(path[:, 0], path[:, 1], color="0.35", lw=0.7, zorder=2)
        ax.plot(*anchors[i][:2], "^", color="k", ms=5, zorder=5)
        drawn = float(truth.t[k])
    return drawn


def drones_top_figure(run: RunData, doc: dict):
    pillars = pillars_of(run.metadata.get("environment") or {})
    fig = Figure(figsize=(6.4, 6.0), layout="constrained")
    ax = fig.subplots()
    for name, p in pillars.items():
        c, s = p["center"], p["size"]
        ax.add_patch(Rectangle(c - s / 2, s[0], s[1], color="0.6", alpha=0.6, zorder=1))
        ax.text(c[0], c[1], name, ha="center", va="center", fontsize=7, zorder=6)
    t_end = doc["log"]["last_time"] or 1.0
    norm = Normalize(0.0, t_end)
    cmap = "viridis"
    first_seen = {d["name"]: (d.get("tag") or {}).get("first_detection_t") for d in doc["drones"]}
    extra: list[tuple] = []
    dashed = starred = False
    for name, drone in run.drones.items():
        t, points = drone_track(run, drone, pillars)
        ok = np.all(np.isfinite(points), axis=1)
        t, points = t[ok], points[ok]
        if len(t) < 2:
            continue
        t_seen = first_seen.get(name)
        before = t[:-1] < t_seen if t_seen is not None else np.ones(len(t) - 1, bool)
        segs = _segments(points)
        for mask, style in ((~before, "solid"), (before, (0, (3, 2)))):
            if mask.any():
                lc = LineCollection(segs[mask], cmap=cmap, norm=norm, lw=1.4, linestyles=style)
                lc.set_array(t[:-1][mask])
                ax.add_collection(lc)
        dashed |= bool(before.any())
        ax.annotate(name, points[0, :2], fontsize=8, xytext=(4, 4), textcoords="offset points")
        ax.plot(*points[0, :2], "o", color="k", ms=3.5, zorder=6)
        if t_seen is not None:
            seen = points[min(np.searchsorted(t, t_seen), len(t) - 1)]
            ax.plot(*seen[:2], "*", color="w", ms=11, mec="k", mew=0.7, zorder=7)
            starred = True
    body = run.truth if len(run.truth) else run.state
    if len(body) >= 2:
        xy = body["position"][:, :2]
        outline = LineCollection(_segments(xy), colors="k", lw=3.6, zorder=3)
        ax.add_collection(outline)
        lc = LineCollection(_segments(xy), cmap=cmap, norm=norm, lw=2.2, zorder=4)
        lc.set_array(body.t[:-1])
        ax.add_collection(lc)
        ax.annotate("CubiX", xy[0], fontsize=8, xytext=(6, -10), textcoords="offset points")
        extra.append((Line2D([], [], color="0.5", lw=2.4, mec="k"), "CubiX (outlined)"))
    extra.append((Line2D([], [], color="0.5", lw=1.4), "drone"))
    if dashed:
        extra.append((Line2D([], [], color="0.5", lw=1.4, ls=(0, (3, 2))), "before first tag"))
    if starred:
        extra.append(
            (
                Line2D([], [], marker="*", color="w", mec="k", ms=10, ls="none"),
                "first tag detection",
            )
        )
    extra.append((Line2D([], [], marker="o", color="k", ms=3.5, ls="none"), "start"))
    t_wires = _wires(run, ax)
    if t_wires is not None:
        extra.append((Line2D([], [], color="0.35", lw=0.7), f"wires at t = {t_wires:.0f} s"))
        extra.append((Line2D([], [], marker="^", color="k", ms=5, ls="none"), "anchor"))
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="run time [s]", shrink=0.8)
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m] (world)")
    ax.set_ylabel("y [m] (world)")
    ax.grid(alpha=0.3, lw=0.5)
    legend(ax, extra=extra, below=True, ncol=4)
    fig.suptitle(f"{doc['mission']['name']}: top view, coloured by run time", fontsize=10)
    return fig
