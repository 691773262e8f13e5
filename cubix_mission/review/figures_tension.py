"""Figures of wires and winches: tensions per wire, direct-tension pose, winch signals.

- ``tensions``: small multiples, one panel per wire: commanded ``f_final``
  (solid blue), the solver's ``f_ref`` (thin green, drawn only where it differs
  from ``f_final``) and the simulator's true tension (orange, thinner, on top);
  time on ``f_min`` shaded blue and on ``f_max`` red, listed only when it occurs;
- ``position`` (direct-tension runs, paper Fig. exp2_data): x, y, z [m] and
  roll, pitch, yaw [deg] over time, estimate solid and truth dotted;
- ``winches``: commanded (and measured, where logged) motor currents [A], free
  wire lengths [m] and wire speeds [m/s] of the mission's wires; coinciding
  curves are drawn once and labelled together.
"""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Patch

from cubix_mission.review.data import RunData
from cubix_mission.review.figures_style import (
    SAT_HIGH,
    SAT_LOW,
    aligned,
    coinciding_groups,
    draw_step_band,
    legend,
    paper_figure,
    plain_axis,
    shade_steps,
    wire_colors,
)
from cubix_mission.review.intervals import flag_intervals

__all__ = ["tensions_figure", "position_figure", "winches_figure", "winch_labels"]


def tensions_figure(run: RunData, doc: dict, merge_gap: float):
    from matplotlib.figure import Figure

    ten = run.tension
    names = doc["tensions"]["wires"]
    n = len(names)
    ncols = 2 if n > 1 else 1
    nrows = int(np.ceil(n / ncols))
    fig = Figure(figsize=(7.2, 1.25 * nrows + 0.9), layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=True, sharey=True, squeeze=False).ravel()
    f_min, f_max = doc["tensions"]["f_min"], doc["tensions"]["f_max"]
    final = np.asarray(ten["final"], dtype=float)
    ref = np.asarray(ten["reference"], dtype=float)
    top = float(np.nanmax(final, initial=2.0 * f_min))
    seen: dict[str, tuple] = {}
    for i, name in enumerate(names):
        ax = axes[i]
        ax.plot(ten.t, final[:, i], color="C0", lw=1.1, label="commanded f_final")
        differs = np.abs(ref[:, i] - final[:, i]) > 0.005 * f_max
        if differs.any():
            ax.plot(ten.t, np.where(differs, ref[:, i], np.nan), color="C2", lw=0.6, label="f_ref")
        winch = run.wire_winch.get(name)
        if len(run.truth) and winch is not None and winch < run.truth["tensions"].shape[1]:
            f_true = run.truth["tensions"][:, winch]
            ax.plot(run.truth.t, f_true, color="C1", lw=0.6, alpha=0.9, label="true (simulator)")
            top = max(top, float(np.nanmax(f_true, initial=0.0)))
        for flags, color, alpha, label in (
            (ten["saturated_low"][:, i], SAT_LOW, 0.15, "on f_min"),
            (ten["saturated_high"][:, i], SAT_HIGH, 0.3, "on f_max"),
        ):
            intervals = flag_intervals(ten.t, flags, merge_gap)
            for start, end, _ in intervals:
                ax.axvspan(start, end, color=color, alpha=alpha, lw=0)
            if intervals:
                seen[label] = (Patch(color=color, alpha=alpha + 0.1), label)
        ax.axhline(f_min, color=SAT_LOW, ls=":", lw=0.8)
        ax.text(0.01, 0.97, name, transform=ax.transAxes, va="top", fontsize=8, weight="bold")
        ax.grid(alpha=0.3, lw=0.5)
        ax.tick_params(labelsize=7.5)
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(label, (handle, label))
    on_scale = f_max <= 1.3 * top
    for ax in axes[:n]:
        if on_scale:
            ax.axhline(f_max, color=SAT_HIGH, ls="--", lw=0.9)
    axes[0].set_ylim(0.0, 1.08 * (max(top, f_max) if on_scale else top))
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes[max(0, n - ncols) : n]:
        ax.set_xlabel("run time [s]", fontsize=8)
    for ax in axes[::ncols]:
        ax.set_ylabel("tension [N]", fontsize=8)
    bounds = f"f_min {f_min:g} N dotted, f_max {f_max:g} N" + (
        " dashed" if on_scale else " (off scale)"
    )
    fig.legend(
        [h for h, _ in seen.values()],
        list(seen),
        loc="outside lower center",
        ncol=min(len(seen), 5),
        fontsize=7,
    )
    fig.suptitle(f"{doc['mission']['name']}: wire tensions ({bounds})", fontsize=10)
    return fig


def position_figure(run: RunData, doc: dict):
    st = run.state
    fig, band, axes = paper_figure(2, row_height=1.6)
    draw_step_band(band, doc)
    true_pos = aligned(st.t, run.truth, "position") if len(run.truth) else None
    true_rpy = aligned(st.t, run.truth, "rpy") if len(run.truth) else None
    for j, name in enumerate("xyz"):
        axes[0].plot(st.t, st["position"][:, j], color=f"C{j}", lw=1.1, label=name)
        if true_pos is not None:
            axes[0].plot(st.t, true_pos[:, j], color=f"C{j}", lw=0.8, ls=":")
    for j, name in enumerate(("roll", "pitch", "yaw")):
        axes[1].plot(st.t, np.degrees(st["rpy"][:, j]), color=f"C{j}", lw=1.0, label=name)
        if true_rpy is not None:
            axes[1].plot(st.t, np.degrees(true_rpy[:, j]), color=f"C{j}", lw=0.8, ls=":")
    extra = []
    if true_pos is not None:
        from matplotlib.lines import Line2D

        extra = [
            (Line2D([], [], color="0.3", lw=1.1), "estimate"),
            (Line2D([], [], color="0.3", lw=0.8, ls=":"), "truth (simulator)"),
        ]
    axes[0].set_ylabel("position [m]")
    axes[1].set_ylabel("orientation [deg]")
    for ax in axes:
        shade_steps(ax, doc)
        plain_axis(ax)
        legend(ax, extra=extra, ncol=5, loc="best")
    fig.suptitle(
        f"{doc['mission']['name']}: pose q over time (direct tension control)", fontsize=10
    )
    return fig


def winch_labels(run: RunData, n_winches: int) -> dict[int, str]:
    """Winch index -> wire name for the mission's wires (all winches if it names none)."""
    named = {w: name for name, w in run.wire_winch.items() if 0 <= w < n_winches}
    return dict(sorted(named.items())) or {w: f"winch {w}" for w in range(n_winches)}


def _grouped(ax, t, columns, labels: dict[int, str], **style) -> None:
    winches = list(labels)
    colors = wire_colors(max(winches) + 1)
    data = columns[:, winches]
    for group in coinciding_groups(data):
        first = winches[group[0]]
        label = " = ".join(labels[winches[g]] for g in group)
        ax.plot(t, data[:, group[0]], color=colors[first], label=label, **style)


def winches_figure(run: RunData, doc: dict):
    st, cur = run.state, run.current
    lengths = np.asarray(st["wire_lengths"], dtype=float)
    labels = winch_labels(run, lengths.shape[1])
    has_current = len(cur) > 0 and np.asarray(cur["current"]).size > 0
    rows = 3 if has_current else 2
    fig, band, axes = paper_figure(rows, row_height=1.5)
    draw_step_band(band, doc)
    k = 0
    if has_current:
        ax = axes[0]
        current = np.full((len(cur), lengths.shape[1]), np.nan)
        for row, (winches, values) in enumerate(zip(cur["winches"], cur["current"], strict=True)):
            idx = np.asarray(winches, dtype=int)
            ok = (idx >= 0) & (idx < current.shape[1])
            current[row, idx[ok]] = np.asarray(values, dtype=float)[ok]
        _grouped(ax, cur.t, current, labels, lw=0.8)
        measured = np.asarray(st["winch_currents"], dtype=float)
        if measured.ndim == 2 and measured.shape[1] == lengths.shape[1]:
            colors = wire_colors(max(labels) + 1)
            for w in labels:
                ax.plot(st.t, measured[:, w], color=colors[w], lw=0.5, ls=":")
            ax.plot([], [], color="0.3", lw=0.5, ls=":", label="measured (dotted)")
        ax.set_ylabel("current [A]")
        k = 1
    _grouped(axes[k], st.t, lengths, labels, lw=1.0)
    axes[k].set_ylabel("free wire length [m]")
    _grouped(axes[k + 1], st.t, np.asarray(st["wire_speeds"], dtype=float), labels, lw=0.8)
    axes[k + 1].set_ylabel("wire speed [m/s]\n(+ paying out)")
    for ax in axes:
        shade_steps(ax, doc)
        plain_axis(ax)
        legend(ax, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=6.5)
    what = "commanded currents, " if has_current else ""
    fig.suptitle(f"{doc['mission']['name']}: winches ({what}wire lengths and speeds)", fontsize=10)
    return fig
