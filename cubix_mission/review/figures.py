"""Review figures (matplotlib, no pyplot), after the paper's Figs. exp1_data to exp3_data.

:func:`write_figures` draws what the log supports, one file per figure kind
and format (``docs/reviewing-runs.md`` shows and explains each):

======================  ===============================================  =======================
kind                    content                                          when
======================  ===============================================  =======================
``pose``                q and q_ref per axis, final tensions             pose control
``tracking_error``      q - q_ref in mm and deg, RMS per step            pose control
``position``            q over time                                      direct tension only
``tensions``            per wire: commanded, solver and true tension     ``/cubix/tension``
``residual``            residual force and torque norms                  pose control
``winches``             currents, free wire lengths, wire speeds         wire lengths logged
``drones_time``         altitude, distance to pillar, winding, tags,     drone topics
                        tag estimate error per drone
``drones_top``          top view coloured by time, wires, anchors        drone topics
======================  ===============================================  =======================

Modules: :mod:`.figures_style` (step band, legends, saving),
:mod:`.figures_pose`, :mod:`.figures_tension`, :mod:`.figures_drones`.
Figures are :class:`matplotlib.figure.Figure` objects (no global backend
switch), so drawing never opens a window or needs a display.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cubix_mission.errors import ConfigError
from cubix_mission.review.data import RunData

__all__ = ["write_figures", "FIGURE_KINDS", "FIGURE_NAMES", "FORMATS", "DEFAULT_DPI"]

#: Every figure kind (file stem) the review may write, in drawing order.
FIGURE_KINDS = (
    "pose",
    "tracking_error",
    "position",
    "tensions",
    "residual",
    "winches",
    "drones_time",
    "drones_top",
)
#: The PNG file names of the figure kinds.
FIGURE_NAMES = tuple(f"{k}.png" for k in FIGURE_KINDS)
#: Output formats ``--format`` accepts.
FORMATS = ("png", "svg")
DEFAULT_DPI = 150


def _wanted(run: RunData, doc: dict) -> dict[str, bool]:
    """Figure kind -> whether the log has its data."""
    direct = len(run.tension) > 0 and any(s == "direct" for s in run.tension["status"])
    pose = len(run.reference) > 0 and len(run.state) > 0
    lengths = np.asarray(run.state["wire_lengths"]) if len(run.state) else np.zeros((0, 0))
    return {
        "pose": pose,
        "tracking_error": pose,
        "position": direct and len(run.reference) == 0 and len(run.state) > 0,
        "tensions": doc["tensions"] is not None,
        "residual": doc["unrealised_wrench"] is not None,
        "winches": lengths.ndim == 2 and lengths.shape[1] > 0 and np.isfinite(lengths).any(),
        "drones_time": bool(run.drones),
        "drones_top": bool(run.drones),
    }


def _draw(kind: str, run: RunData, doc: dict):
    from cubix_mission.review import figures_drones, figures_pose, figures_tension

    if kind == "pose":
        return figures_pose.pose_figure(run, doc)
    if kind == "tracking_error":
        return figures_pose.tracking_error_figure(run, doc)
    if kind == "residual":
        return figures_pose.residual_figure(run, doc)
    if kind == "position":
        return figures_tension.position_figure(run, doc)
    if kind == "tensions":
        return figures_tension.tensions_figure(run, doc, float(doc["settings"]["merge_gap"]))
    if kind == "winches":
        return figures_tension.winches_figure(run, doc)
    if kind == "drones_time":
        return figures_drones.drones_time_figure(run, doc)
    return figures_drones.drones_top_figure(run, doc)


def write_figures(
    run: RunData,
    doc: dict[str, Any],
    directory: str | Path,
    formats: Sequence[str] = ("png",),
    dpi: int = DEFAULT_DPI,
) -> list[Path]:
    """Draw the figures the log supports into ``directory`` (created); returns their paths.

    Args:
        run: the loaded log.
        doc: its review document (:func:`~cubix_mission.review.summary.summarize`).
        directory: output directory.
        formats: file formats, each of :data:`FORMATS`.
        dpi: resolution of raster formats [dots per inch], > 0.

    Raises:
        ConfigError: an unknown format or a dpi that is not a positive integer.
    """
    from cubix_mission.review.figures_style import rc_context, save

    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ConfigError(f"figure format {bad or formats!r}: choose from {', '.join(FORMATS)}")
    if isinstance(dpi, bool) or not isinstance(dpi, int) or dpi <= 0:
        raise ConfigError(f"figure dpi {dpi!r}: must be an integer > 0, e.g. {DEFAULT_DPI}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    formats = list(dict.fromkeys(formats))
    written: list[Path] = []
    with rc_context():
        for kind, wanted in _wanted(run, doc).items():
            if wanted:
                written += save(_draw(kind, run, doc), directory, kind, formats, dpi)
    return written
