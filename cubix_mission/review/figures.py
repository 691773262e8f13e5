"""Review figures (matplotlib, Agg, PNG), after the paper's Figs. exp1_data to exp3_data.

:func:`write_figures` draws what the log supports:

- ``pose.png`` (pose-controlled runs): x, y, z and roll, pitch, yaw against the
  reference in six panels, the final tensions below them with ``f_max`` marked;
  intervals with a wire on ``f_max`` shaded red, unrealised wrench orange;
- ``position.png`` (direct-tension runs): position and orientation over time
  with the commanded and true tensions;
- ``tensions.png``: one panel per wire, commanded, solver and true tension,
  time on ``f_min`` shaded blue and on ``f_max`` red;
- ``residual.png`` (pose control): norms of the residual force and torque
  ``w_ref - W f`` on a log scale with the review thresholds;
- ``drones_top.png`` (drone topics): top view of pillars, drone tracks (dashed
  before the first tag detection) and the CubiX track.

Figures are built with :class:`matplotlib.figure.Figure` (no pyplot, no global
backend switch), so drawing never opens a window or needs a display.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch, Rectangle

from cubix_mission.review.data import RunData, Series
from cubix_mission.review.drones import pillars_of, world_positions
from cubix_mission.review.intervals import flag_intervals

__all__ = ["write_figures", "FIGURE_NAMES"]

#: Every figure file the review may write.
FIGURE_NAMES = ("pose.png", "position.png", "tensions.png", "residual.png", "drones_top.png")

_DPI = 110
_SAT_HIGH, _SAT_LOW, _UNREAL = "#d62728", "#1f77b4", "#ff7f0e"
_POS_LABELS = ("x [m]", "y [m]", "z [m]")
_ROT_LABELS = ("roll [deg]", "pitch [deg]", "yaw [deg]")


def _aligned(target_t: np.ndarray, source: Series, key: str) -> np.ndarray:
    """``source[key]`` at the times ``target_t``, NaN where ``source`` has no sample."""
    values = np.asarray(source[key], dtype=float)
    out = np.full((len(target_t), values.shape[1]), np.nan)
    if len(source) == 0:
        return out
    idx = np.clip(np.searchsorted(source.t, target_t - 1e-6), 0, len(source) - 1)
    hit = np.abs(source.t[idx] - target_t) <= 1e-6
    out[hit] = values[idx[hit]]
    return out


def _shade(ax, intervals: list[dict], color: str, alpha: float = 0.22) -> None:
    for iv in intervals:
        ax.axvspan(iv["start"], iv["end"], color=color, alpha=alpha, lw=0)


def _step_lines(ax, doc: dict, labels: bool = False) -> None:
    """Grey lines at step starts; names (of steps longer than 2 % of the run) if ``labels``."""
    span = doc["log"]["last_time"] or 0.0
    for rec in doc["steps"]:
        if rec["start"] is None:
            continue
        ax.axvline(rec["start"], color="0.75", lw=0.6, zorder=0)
        if labels and (rec["duration"] or 0.0) >= 0.02 * span:
            label = ax.text(
                rec["start"],
                1.0,
                f" {rec['name']}",
                transform=ax.get_xaxis_transform(),
                rotation=90,
                va="top",
                ha="left",
                fontsize=6.5,
                color="0.35",
            )
            label.set_in_layout(False)  # inside the axes: no room needed


def _high_intervals(doc: dict) -> list[dict]:
    return [s for s in doc["saturation"] if s["bound"] == "f_max"]


def _unreal_intervals(doc: dict) -> list[dict]:
    unreal = doc.get("unrealised_wrench") or {}
    return unreal.get("intervals", [])


def _wire_colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _tension_panel(ax, run: RunData, doc: dict, *, true: bool, always_f_max: bool) -> None:
    """Final tensions per wire (and true ones, dotted); ``f_max`` dashed, ``f_min`` dotted.

    With ``always_f_max`` the axis reaches ``f_max`` (the paper's figure); otherwise
    only when the tensions come within 1/1.3 of it.
    """
    ten = run.tension
    names = doc["tensions"]["wires"]
    colors = _wire_colors(len(names))
    top = 0.0
    for i, name in enumerate(names):
        ax.plot(ten.t, ten["final"][:, i], color=colors[i], lw=0.9, label=name)
        top = max(top, float(np.nanmax(ten["final"][:, i])))
        winch = run.wire_winch.get(name)
        if true and len(run.truth) and winch is not None:
            f_true = run.truth["tensions"][:, winch]
            ax.plot(run.truth.t, f_true, color=colors[i], lw=0.7, ls=":")
            top = max(top, float(np.nanmax(f_true)))
    f_min, f_max = doc["tensions"]["f_min"], doc["tensions"]["f_max"]
    ax.axhline(f_min, color=_SAT_LOW, ls=":", lw=0.8)
    limit = 1.1 * max(top, 2.0 * f_min)
    if always_f_max or 1.3 * top >= f_max:
        ax.axhline(f_max, color=_SAT_HIGH, ls="--", lw=1.0)
        ax.text(
            1.0,
            f_max,
            f"f_max = {f_max:g} N ",
            transform=ax.get_yaxis_transform(),
            ha="right",
            va="bottom",
            fontsize=7,
            color=_SAT_HIGH,
        )
        limit = 1.3 * max(f_max, top)  # room for the legend above the f_max line
    else:
        ax.text(
            1.0,
            1.0,
            f"f_max = {f_max:g} N (off scale) ",
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=7,
            color=_SAT_HIGH,
        )
    ax.set_ylim(0.0, limit)
    ax.set_ylabel("tension [N]")
    handles, labels = ax.get_legend_handles_labels()
    handles += [Patch(color=_SAT_HIGH, alpha=0.3), Patch(color=_UNREAL, alpha=0.3)]
    labels += ["wire on f_max", "wrench not realised"]
    ax.legend(handles, labels, ncol=min(len(labels), 6), fontsize=7, loc="upper left")


def _pose_figure(run: RunData, doc: dict, path: Path) -> None:
    st, ref = run.state, run.reference
    fig = Figure(figsize=(11.0, 10.5), layout="constrained")
    gs = fig.add_gridspec(4, 2, height_ratios=[1, 1, 1, 1.4])
    ref_pos = _aligned(st.t, ref, "position")
    ref_rpy = _aligned(st.t, ref, "rpy")
    true_pos = _aligned(st.t, run.truth, "position") if len(run.truth) else None
    true_rpy = _aligned(st.t, run.truth, "rpy") if len(run.truth) else None
    first = None
    for j in range(6):
        ax = fig.add_subplot(gs[j % 3, j // 3], sharex=first)
        first = first or ax
        if j < 3:
            est, want, label = st["position"][:, j], ref_pos[:, j], _POS_LABELS[j]
            truth = true_pos[:, j] if true_pos is not None else None
        else:
            k = j - 3
            est, want, label = (
                np.degrees(st["rpy"][:, k]),
                np.degrees(ref_rpy[:, k]),
                _ROT_LABELS[k],
            )
            truth = np.degrees(true_rpy[:, k]) if true_rpy is not None else None
        ax.plot(st.t, est, color="C0", lw=0.8, alpha=0.75, label="q (estimate)")
        if truth is not None:
            ax.plot(st.t, truth, color="C1", lw=0.8, label="true q (simulator)")
        ax.plot(st.t, want, color="k", lw=1.0, ls="--", label="q_ref")
        _shade(ax, _high_intervals(doc), _SAT_HIGH)
        _shade(ax, _unreal_intervals(doc), _UNREAL)
        _step_lines(ax, doc, labels=j in (0, 3))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=7, loc="lower right")
    ax = fig.add_subplot(gs[3, :], sharex=first)
    _tension_panel(ax, run, doc, true=False, always_f_max=True)
    _shade(ax, _high_intervals(doc), _SAT_HIGH)
    _shade(ax, _unreal_intervals(doc), _UNREAL)
    _step_lines(ax, doc)
    ax.set_xlabel("run time [s]")
    ax.set_title("final tensions f_final (commanded)", fontsize=9)
    fig.suptitle(f"{doc['mission']['name']}: pose q against reference q_ref")
    fig.savefig(path, dpi=_DPI, bbox_inches="tight", pad_inches=0.08)


def _position_figure(run: RunData, doc: dict, path: Path) -> None:
    st = run.state
    fig = Figure(figsize=(11.0, 8.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True, height_ratios=[1.2, 1, 1.2])
    true_pos = _aligned(st.t, run.truth, "position") if len(run.truth) else None
    for j, name in enumerate("xyz"):
        axes[0].plot(st.t, st["position"][:, j], color=f"C{j}", lw=1.1, label=f"{name} (estimate)")
        if true_pos is not None:
            axes[0].plot(
                st.t, true_pos[:, j], color=f"C{j}", lw=0.7, ls=":", label=f"{name} (truth)"
            )
    axes[0].set_ylabel("position [m]")
    axes[0].legend(ncol=3, fontsize=7, loc="best")
    for j, name in enumerate(("roll", "pitch", "yaw")):
        axes[1].plot(st.t, np.degrees(st["rpy"][:, j]), color=f"C{j}", lw=1.0, label=name)
    axes[1].set_ylabel("orientation [deg]")
    axes[1].legend(ncol=3, fontsize=7, loc="best")
    if len(run.tension):
        _tension_panel(axes[2], run, doc, true=True, always_f_max=False)
        axes[2].set_title("commanded tensions (solid) and true tensions (dotted)", fontsize=9)
    for k, ax in enumerate(axes):
        _step_lines(ax, doc, labels=k == 0)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("run time [s]")
    fig.suptitle(f"{doc['mission']['name']}: position over time")
    fig.savefig(path, dpi=_DPI, bbox_inches="tight", pad_inches=0.08)


def _tensions_figure(run: RunData, doc: dict, path: Path, merge_gap: float) -> None:
    ten = run.tension
    names = doc["tensions"]["wires"]
    n = len(names)
    ncols = 2 if n > 1 else 1
    nrows = int(np.ceil(n / ncols))
    fig = Figure(figsize=(11.0, 1.9 * nrows + 1.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, sharex=True, squeeze=False)).ravel()
    f_min, f_max = doc["tensions"]["f_min"], doc["tensions"]["f_max"]
    for i, name in enumerate(names):
        ax = axes[i]
        ax.plot(ten.t, ten["final"][:, i], color="C0", lw=0.9, label="f_final")
        ax.plot(ten.t, ten["reference"][:, i], color="C2", lw=0.6, alpha=0.8, label="f_ref")
        top = float(np.nanmax([np.nanmax(ten["final"][:, i]), np.nanmax(ten["reference"][:, i])]))
        winch = run.wire_winch.get(name)
        if len(run.truth) and winch is not None:
            ax.plot(
                run.truth.t,
                run.truth["tensions"][:, winch],
                color="0.3",
                lw=0.6,
                ls=":",
                label="true",
            )
            top = max(top, float(np.nanmax(run.truth["tensions"][:, winch])))
        for start, end, _ in flag_intervals(ten.t, ten["saturated_low"][:, i], merge_gap):
            ax.axvspan(start, end, color=_SAT_LOW, alpha=0.15, lw=0)
        for start, end, _ in flag_intervals(ten.t, ten["saturated_high"][:, i], merge_gap):
            ax.axvspan(start, end, color=_SAT_HIGH, alpha=0.3, lw=0)
        ax.axhline(f_min, color=_SAT_LOW, ls=":", lw=0.8)
        limit = 1.1 * max(top, 2.0 * f_min)
        if f_max <= 1.3 * limit:
            ax.axhline(f_max, color=_SAT_HIGH, ls="--", lw=0.9)
            limit = max(limit, 1.05 * f_max)
        ax.set_ylim(0.0, limit)
        ax.set_ylabel(f"{name} [N]")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(ncol=3, fontsize=7, loc="upper right")
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes[max(0, n - ncols) : n]:
        ax.set_xlabel("run time [s]")
    fig.suptitle(
        f"{doc['mission']['name']}: wire tensions (f_min {f_min:g} N dotted, f_max {f_max:g} N; "
        "shaded: on f_min blue, on f_max red)",
        fontsize=10,
    )
    fig.savefig(path, dpi=_DPI, bbox_inches="tight", pad_inches=0.08)


def _residual_figure(run: RunData, doc: dict, path: Path) -> None:
    wr = run.wrench
    unreal = doc["unrealised_wrench"]
    fig = Figure(figsize=(11.0, 5.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    parts = (
        (np.linalg.norm(wr["residual"][:, :3], axis=1), unreal["threshold_force"], "N", "force"),
        (
            np.linalg.norm(wr["residual"][:, 3:], axis=1),
            unreal["threshold_torque"],
            "N m",
            "torque",
        ),
    )
    for ax, (values, threshold, unit, what) in zip(axes, parts, strict=True):
        ax.semilogy(wr.t, np.maximum(values, 1e-9), color="C0", lw=0.8, label=f"|residual {what}|")
        ax.axhline(
            threshold, color=_UNREAL, ls="--", lw=1.0, label=f"threshold {threshold:g} {unit}"
        )
        label = f"|{what}| [{unit}]"
        _shade(ax, unreal["intervals"], _UNREAL, 0.3)
        _step_lines(ax, doc, labels=ax is axes[0])
        ax.set_ylabel(f"residual {label}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("run time [s]")
    fig.suptitle(f"{doc['mission']['name']}: residual wrench w_ref - W f (log scale)")
    fig.savefig(path, dpi=_DPI, bbox_inches="tight", pad_inches=0.08)


def _drones_figure(run: RunData, doc: dict, path: Path) -> None:
    pillars = pillars_of(run.metadata.get("environment") or {})
    fig = Figure(figsize=(8.0, 7.5), layout="constrained")
    ax = fig.subplots()
    for name, p in pillars.items():
        c, s = p["center"], p["size"]
        ax.add_patch(Rectangle(c - s / 2, s[0], s[1], color="0.6", alpha=0.6))
        ax.text(c[0], c[1], name, ha="center", va="center", fontsize=8)
    first_seen = {d["name"]: (d.get("tag") or {}).get("first_detection_t") for d in doc["drones"]}
    for k, (name, drone) in enumerate(run.drones.items()):
        st = drone.state
        if len(st) == 0:
            continue
        points = world_positions(st["position"], list(st["frame"]), pillars)
        t_seen = first_seen.get(name)
        before = st.t <= t_seen if t_seen is not None else np.ones(len(st), dtype=bool)
        color = f"C{k % 10}"
        ax.plot(points[~before, 0], points[~before, 1], color=color, lw=1.3, label=f"drone {name}")
        ax.plot(points[before, 0], points[before, 1], color=color, ls="--", lw=1.0, zorder=3)
        ax.plot(points[0, 0], points[0, 1], "o", color=color, ms=5)
        ax.plot(points[-1, 0], points[-1, 1], "x", color=color, ms=7)
        if t_seen is not None and (~before).any():
            seen = points[np.argmax(~before)]
            ax.plot(seen[0], seen[1], "*", color=color, ms=10, mec="k", mew=0.5, zorder=4)
    body = run.truth if len(run.truth) else run.state
    if len(body):
        xy = body["position"][:, :2]
        ax.plot(xy[:, 0], xy[:, 1], color="k", lw=1.4, label="CubiX")
        ax.plot(xy[0, 0], xy[0, 1], "o", color="k", ms=5)
        ax.plot(xy[-1, 0], xy[-1, 1], "x", color="k", ms=7)
    ax.plot([], [], color="0.4", ls="--", label="before the first tag detection")
    ax.plot(
        [], [], "*", color="0.4", mec="k", mew=0.5, ms=10, ls="none", label="first tag detection"
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m] (world)")
    ax.set_ylabel("y [m] (world)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(
        f"{doc['mission']['name']}: top view of drones and CubiX (o start, x end)", fontsize=10
    )
    fig.savefig(path, dpi=_DPI, bbox_inches="tight", pad_inches=0.08)


def write_figures(run: RunData, doc: dict[str, Any], directory: str | Path) -> list[Path]:
    """Draw the figures the log supports into ``directory`` (created); returns their paths.

    Args:
        run: the loaded log.
        doc: its review document (:func:`~cubix_mission.review.summary.summarize`).
        directory: output directory.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    direct = len(run.tension) > 0 and any(s == "direct" for s in run.tension["status"])
    merge_gap = float(doc["settings"]["merge_gap"])
    jobs = [
        ("pose.png", len(run.reference) > 0 and len(run.state) > 0, _pose_figure),
        (
            "position.png",
            direct and len(run.reference) == 0 and len(run.state) > 0,
            _position_figure,
        ),
        (
            "tensions.png",
            doc["tensions"] is not None,
            lambda r, d, p: _tensions_figure(r, d, p, merge_gap),
        ),
        ("residual.png", doc["unrealised_wrench"] is not None, _residual_figure),
        ("drones_top.png", bool(run.drones), _drones_figure),
    ]
    for name, wanted, draw in jobs:
        if wanted:
            path = directory / name
            draw(run, doc, path)
            written.append(path)
    return written
