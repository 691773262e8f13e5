"""Figures of pose-controlled runs (paper Fig. exp1_data): pose, tracking error, residual.

- ``pose``: x, y, z [m] and roll, pitch, yaw [deg] of the estimate (and the
  simulator's truth) against the reference, the commanded final tensions below;
- ``tracking_error``: ``q - q_ref`` in mm and deg per axis, estimate and truth,
  with each step's RMS drawn as a bar over the step (from the review document);
- ``residual``: norms of the residual force and torque ``w_ref - W f`` (log scale).

Intervals with a wire on ``f_max`` are shaded red, the unrealised wrench orange;
both appear in a legend only when they occur.
"""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Patch

from cubix_mission.review.data import RunData
from cubix_mission.review.figures_style import (
    SAT_HIGH,
    SAT_LOW,
    UNREAL,
    aligned,
    coinciding_groups,
    draw_step_band,
    legend,
    paper_figure,
    plain_axis,
    shade_steps,
    wire_colors,
)

__all__ = ["pose_figure", "tracking_error_figure", "residual_figure", "tracking_errors"]

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
_UNITS = ("mm",) * 3 + ("deg",) * 3


def _high(doc: dict) -> list[dict]:
    return [s for s in doc["saturation"] if s["bound"] == "f_max"]


def _unreal(doc: dict) -> list[dict]:
    return (doc.get("unrealised_wrench") or {}).get("intervals", [])


def _flag_shading(ax, doc: dict) -> list[tuple]:
    """Shade f_max and unrealised-wrench intervals; the legend entries of those that occur."""
    extra = []
    for intervals, color, label in (
        (_high(doc), SAT_HIGH, "a wire on f_max"),
        (_unreal(doc), UNREAL, "wrench not realised"),
    ):
        for iv in intervals:
            ax.axvspan(iv["start"], iv["end"], color=color, alpha=0.22, lw=0)
        if intervals:
            extra.append((Patch(color=color, alpha=0.3), label))
    return extra


def tracking_errors(run: RunData, source: str = "state") -> tuple[np.ndarray, np.ndarray]:
    """Times and errors ``q - q_ref`` (n, 6) of ``run.state`` or ``run.truth``.

    x, y, z in mm; roll, pitch, yaw in deg, wrapped to (-180, 180]; NaN where the
    reference has no sample at the same log time.
    """
    series = run.state if source == "state" else run.truth
    if len(series) == 0 or len(run.reference) == 0:
        return np.zeros(0), np.zeros((0, 6))
    ref_pos = aligned(series.t, run.reference, "position")
    ref_rpy = aligned(series.t, run.reference, "rpy")
    d_pos = 1e3 * (np.asarray(series["position"], dtype=float) - ref_pos)
    d_rpy = np.asarray(series["rpy"], dtype=float) - ref_rpy
    d_rpy = -(np.mod(-d_rpy + np.pi, 2.0 * np.pi) - np.pi)  # wrapped to (-pi, pi]
    return series.t, np.column_stack([d_pos, np.degrees(d_rpy)])


def _tension_panel(ax, run: RunData, doc: dict) -> None:
    """Commanded final tensions, coinciding wires drawn once; f_min dotted, f_max dashed."""
    ten = run.tension
    names = doc["tensions"]["wires"]
    final = np.asarray(ten["final"], dtype=float)
    f_min, f_max = doc["tensions"]["f_min"], doc["tensions"]["f_max"]
    colors = wire_colors(len(names))
    for group in coinciding_groups(final):
        label = " = ".join(names[i] for i in group)
        ax.plot(ten.t, final[:, group[0]], color=colors[group[0]], lw=0.9, label=label)
    ax.axhline(f_min, color=SAT_LOW, ls=":", lw=0.8, label=f"f_min {f_min:g} N")
    ax.axhline(f_max, color=SAT_HIGH, ls="--", lw=0.9, label=f"f_max {f_max:g} N")
    rows = 1 + (len(names) + 4) // 6  # legend rows, above the f_max line
    ax.set_ylim(0.0, (1.05 + 0.13 * rows) * max(f_max, float(np.nanmax(final, initial=0.0))))
    ax.set_ylabel("f_final [N]")
    extra = _flag_shading(ax, doc)
    legend(ax, extra=extra, ncol=6, loc="upper left")


def pose_figure(run: RunData, doc: dict):
    st = run.state
    fig, band, axes = paper_figure(7, row_height=1.0, height_ratios=[1] * 6 + [1.6])
    draw_step_band(band, doc)
    ref_pos = aligned(st.t, run.reference, "position")
    ref_rpy = aligned(st.t, run.reference, "rpy")
    has_truth = len(run.truth) > 0
    true_pos = aligned(st.t, run.truth, "position") if has_truth else None
    true_rpy = aligned(st.t, run.truth, "rpy") if has_truth else None
    for j, ax in enumerate(axes[:6]):
        if j < 3:
            est, want = st["position"][:, j], ref_pos[:, j]
            truth = true_pos[:, j] if has_truth else None
            ax.set_ylabel(f"{AXES[j]} [m]")
        else:
            k = j - 3
            est, want = np.degrees(st["rpy"][:, k]), np.degrees(ref_rpy[:, k])
            truth = np.degrees(true_rpy[:, k]) if has_truth else None
            ax.set_ylabel(f"{AXES[j]} [deg]")
        ax.plot(st.t, est, color="C0", lw=0.8, alpha=0.8, label="q (estimate)")
        if truth is not None:
            ax.plot(st.t, truth, color="C1", lw=0.8, label="q true (simulator)")
        ax.plot(st.t, want, color="k", lw=0.9, ls="--", label="q_ref")
        extra = _flag_shading(ax, doc)
        shade_steps(ax, doc)
        plain_axis(ax, 0.02 if j < 3 else 2.0)
        if j == 0:
            legend(ax, extra=extra, ncol=5, below=True)
    _tension_panel(axes[6], run, doc)
    shade_steps(axes[6], doc)
    fig.suptitle(f"{doc['mission']['name']}: pose q against the reference q_ref", fontsize=10)
    return fig


def _step_rms(ax, doc: dict, j: int, key: str, style: dict, label: str) -> None:
    """Bars at the per-step RMS of axis ``j`` over each step's span (one legend entry)."""
    scale = 1e3 if j < 3 else np.degrees(1.0)
    first = True
    for rec in doc["steps"]:
        tr = rec.get(key)
        if not tr or rec["start"] is None or rec["end"] is None:
            continue
        value = tr["rms"][AXES[j]]
        if value is None:
            continue
        ax.hlines(scale * value, rec["start"], rec["end"], label=label if first else None, **style)
        first = False


def tracking_error_figure(run: RunData, doc: dict):
    fig, band, axes = paper_figure(6, row_height=1.0)
    draw_step_band(band, doc)
    t_est, e_est = tracking_errors(run, "state")
    t_true, e_true = tracking_errors(run, "truth")
    for j, ax in enumerate(axes):
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.plot(t_est, e_est[:, j], color="C0", lw=0.7, alpha=0.8, label="estimate - q_ref")
        if len(t_true) and np.isfinite(e_true[:, j]).any():
            ax.plot(t_true, e_true[:, j], color="C1", lw=0.8, label="true - q_ref (simulator)")
        _step_rms(ax, doc, j, "tracking", {"color": "k", "lw": 1.6}, "RMS per step (estimate)")
        _step_rms(
            ax,
            doc,
            j,
            "tracking_truth",
            {"color": "C3", "lw": 1.4, "linestyles": (0, (3, 1.5))},
            "RMS per step (true)",
        )
        extra = _flag_shading(ax, doc)
        shade_steps(ax, doc)
        plain_axis(ax, 2.0 if j < 3 else 0.2)
        ax.set_ylabel(f"e {AXES[j]} [{_UNITS[j]}]")
        if j == 0:
            legend(ax, extra=extra, ncol=3, below=True)
    tr = doc.get("tracking")
    note = ""
    if tr:
        rms = tr["rms"]
        pos = " ".join(f"{1e3 * (rms[a] or 0.0):.1f}" for a in AXES[:3])
        rot = " ".join(f"{np.degrees(rms[a] or 0.0):.2f}" for a in AXES[3:])
        note = f"; RMS over all steps {pos} mm, {rot} deg"
    fig.suptitle(f"{doc['mission']['name']}: tracking error q - q_ref{note}", fontsize=10)
    return fig


def residual_figure(run: RunData, doc: dict):
    wr = run.wrench
    unreal = doc["unrealised_wrench"]
    fig, band, axes = paper_figure(2, row_height=1.5)
    draw_step_band(band, doc)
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
            threshold, color=UNREAL, ls="--", lw=1.0, label=f"threshold {threshold:g} {unit}"
        )
        extra = _flag_shading(ax, doc)
        shade_steps(ax, doc)
        ax.set_ylabel(f"|{what}| [{unit}]")
        ax.grid(alpha=0.3, which="both", lw=0.4)
        legend(ax, extra=extra, loc="upper left", ncol=3)
    fig.suptitle(f"{doc['mission']['name']}: residual wrench w_ref - W f (log scale)", fontsize=10)
    return fig
