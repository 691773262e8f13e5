"""Shared look of the review figures: paper style, step bands, legends of what occurs, saving.

- :func:`paper_figure`: a :class:`~matplotlib.figure.Figure` (no pyplot) with a thin
  step-band axis on top and ``rows`` data axes below, all sharing the time axis;
- :func:`draw_step_band`: the mission steps as alternating shaded spans with
  horizontal labels: the name where the span is wide enough, else the step's
  number (listed in the band's title), else nothing; :func:`shade_steps` repeats
  the alternating spans faintly behind the data;
- :func:`legend`: a legend of the labelled artists only (a label is added when
  its data is drawn, so the legend lists only what occurs);
- :func:`coinciding_groups`: curves that lie on top of each other, to be drawn
  once and labelled together (``w0 = w3``);
- :func:`save`: the figure in every requested format.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import ScalarFormatter

__all__ = [
    "SAT_HIGH",
    "SAT_LOW",
    "UNREAL",
    "paper_figure",
    "draw_step_band",
    "shade_steps",
    "legend",
    "coinciding_groups",
    "plain_axis",
    "wire_colors",
    "aligned",
    "save",
]

SAT_HIGH, SAT_LOW, UNREAL = "#d62728", "#1f77b4", "#ff7f0e"
_BAND = ("#e8e8e8", "#d0d0d0")
_RC = {"font.size": 8.0, "axes.titlesize": 9.0, "axes.labelsize": 8.0, "legend.fontsize": 7.0}


def paper_figure(
    rows: int, width: float = 7.2, row_height: float = 1.35, height_ratios: Sequence[float] = ()
) -> tuple[Figure, object, list]:
    """A figure with a step band on top and ``rows`` data axes sharing x.

    Returns:
        ``(figure, band_axis, data_axes)``.
    """
    ratios = [0.22, *(height_ratios or [1.0] * rows)]
    fig = Figure(figsize=(width, 0.55 + row_height * sum(ratios)), layout="constrained")
    fig.get_layout_engine().set(h_pad=0.02, hspace=0.01)
    axes = fig.subplots(rows + 1, 1, sharex=True, height_ratios=ratios, squeeze=False)[:, 0]
    for ax in axes:
        ax.tick_params(labelsize=7.5)
        ax.grid(alpha=0.3, lw=0.5)
    band = axes[0]
    band.grid(False)
    axes[-1].set_xlabel("run time [s]", fontsize=8)
    return fig, band, list(axes[1:])


def _spans(doc: dict) -> list[tuple[float, float, dict]]:
    end_of_run = doc["log"]["last_time"] or 0.0
    out = []
    for rec in doc["steps"]:
        if rec["start"] is None:
            continue
        end = rec["end"] if rec["end"] is not None else end_of_run
        if end > rec["start"]:
            out.append((float(rec["start"]), float(end), rec))
    return out


def draw_step_band(band, doc: dict, fontsize: float = 7.0) -> None:
    """Steps as alternating grey spans on ``band`` with labels that fit (see module doc)."""
    spans = _spans(doc)
    band.set_yticks([])
    band.set_ylim(0.0, 1.0)
    for side in ("top", "right", "left"):
        band.spines[side].set_visible(False)
    band.tick_params(axis="x", which="both", bottom=False, labelbottom=False)
    if not spans:
        return
    t0 = 0.0
    t1 = max(e for _, e, _ in spans)
    band.set_xlim(t0, t1 if t1 > t0 else t0 + 1.0)
    fig = band.get_figure()
    width_pt = 0.92 * band.get_position().width * fig.get_figwidth() * 72.0
    pt_per_s = width_pt / max(t1 - t0, 1e-9)
    char_pt = 0.56 * fontsize
    keyed = []
    for k, (start, end, rec) in enumerate(spans):
        band.axvspan(start, end, color=_BAND[k % 2], lw=0)
        room = (end - start) * pt_per_s
        name, number = str(rec["name"]), str(rec["index"] + 1)
        if len(name) * char_pt + 4 <= room:
            text = name
        elif len(number) * char_pt + 2 <= room:
            text = number
            keyed.append(f"{number} {name}")
        else:
            keyed.append(f"{number} {name}")
            continue
        band.text(
            0.5 * (start + end),
            0.5,
            text,
            ha="center",
            va="center",
            fontsize=fontsize,
            color="0.15",
            clip_on=True,
        )
    if keyed:
        key = "steps: " + ", ".join(dict.fromkeys(keyed))
        band.set_title(
            "\n".join(textwrap.wrap(key, width=int(width_pt / (0.5 * 6.5)))),
            fontsize=6.5,
            loc="left",
            color="0.3",
        )


def shade_steps(ax, doc: dict) -> None:
    """Faint alternating spans of the steps behind the data of ``ax``."""
    for k, (start, end, _) in enumerate(_spans(doc)):
        if k % 2:
            ax.axvspan(start, end, color="0.93", lw=0, zorder=-10)


def legend(ax, *, extra: Sequence[tuple] = (), below: bool = False, **kwargs) -> None:
    """Legend of the labelled artists of ``ax`` plus ``extra`` (handle, label) pairs.

    With ``below`` it is the figure's legend, under the x axis label.
    Nothing is drawn when there is nothing to list.
    """
    handles, labels = ax.get_legend_handles_labels()
    for handle, label in extra:
        handles.append(handle)
        labels.append(label)
    if handles:
        kwargs.setdefault("fontsize", 7)
        kwargs.setdefault("framealpha", 0.85)
        if below:
            kwargs.pop("loc", None)
            ax.get_figure().legend(handles, labels, loc="outside lower center", **kwargs)
        else:
            ax.legend(handles, labels, **kwargs)


def coinciding_groups(columns: np.ndarray, fraction: float = 0.015) -> list[list[int]]:
    """Indices of the columns of ``columns`` (n, m) grouped by coinciding curves.

    Two columns coincide when they are NaN at the same samples and the 99th
    percentile of their absolute difference is at most ``fraction`` of the range
    of all columns (about one line width on a panel). Columns that are all NaN
    are left out.
    """
    finite = columns[np.isfinite(columns)]
    span = float(finite.max() - finite.min()) if finite.size else 0.0
    tolerance = fraction * span
    groups: list[list[int]] = []
    for j in range(columns.shape[1]):
        col = columns[:, j]
        if not np.isfinite(col).any():
            continue
        for g in groups:
            ref = columns[:, g[0]]
            if not np.array_equal(np.isnan(ref), np.isnan(col)):
                continue
            ok = np.isfinite(col)
            if np.percentile(np.abs(col[ok] - ref[ok]), 99) <= tolerance:
                g.append(j)
                break
        else:
            groups.append([j])
    return groups


def plain_axis(ax, minimum_span: float | None = None) -> None:
    """No offset or scientific notation on y; the y range at least ``minimum_span`` wide."""
    fmt = ScalarFormatter(useOffset=False)
    fmt.set_scientific(False)
    ax.yaxis.set_major_formatter(fmt)
    if minimum_span is not None:
        lo, hi = ax.get_ylim()
        if hi - lo < minimum_span:
            mid = 0.5 * (lo + hi)
            ax.set_ylim(mid - 0.5 * minimum_span, mid + 0.5 * minimum_span)


def wire_colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def aligned(target_t: np.ndarray, source, key: str) -> np.ndarray:
    """``source[key]`` at the times ``target_t``, NaN where ``source`` has no sample."""
    values = np.asarray(source[key], dtype=float)
    out = np.full((len(target_t), values.shape[1]), np.nan)
    if len(source) == 0:
        return out
    idx = np.clip(np.searchsorted(source.t, target_t - 1e-6), 0, len(source) - 1)
    hit = np.abs(source.t[idx] - target_t) <= 1e-6
    out[hit] = values[idx[hit]]
    return out


def save(fig: Figure, directory: Path, stem: str, formats: Sequence[str], dpi: int) -> list[Path]:
    """Write ``fig`` as ``directory/stem.<format>`` for each format; returns the paths."""
    out = []
    for fmt in formats:
        path = directory / f"{stem}.{fmt}"
        fig.savefig(path, dpi=dpi, format=fmt, bbox_inches="tight", pad_inches=0.05)
        out.append(path)
    return out


def rc_context():
    """Matplotlib settings of the review figures (a context manager)."""
    from matplotlib import rc_context as _rc

    return _rc(_RC)
