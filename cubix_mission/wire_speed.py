"""Winch speed check of a pose trajectory (paper: winding speed 242 mm/s).

A winch winds at most ``winch.winding_speed`` [m/s]; a reference that asks a
wire to change length faster cannot be followed. :func:`check_wire_speeds`
samples a :class:`~cubix_mission.trajectory.Trajectory`, maps each reference
twist to wire length rates ``ldot = -W^T xi``
(:class:`cubix_mission.kinematics.WireGeometry`) and reports the peaks, the
wire and time of a violation, and the shortest duration of the same path that
stays within the limits. For a cubic spline traversed ``k`` times slower
(:meth:`Trajectory.time_scaled`, boundary twists scaled too) every speed scales
by ``1/k`` and every acceleration by ``1/k^2``, so

.. math:: T_{min} = T \\max\\left(\\frac{\\max|\\dot l|}{\\dot l_{max}},
          \\sqrt{\\frac{\\max|\\ddot l|}{\\ddot l_{max}}}\\right).

This module only needs an object with ``sample(t)``, ``start_time``,
``end_time``, ``duration`` and ``knot_times`` (a ``Trajectory``), so it does not
import :mod:`cubix_mission.trajectory`, which re-exports its names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cubix_mission.kinematics import WireGeometry

__all__ = ["SpeedCheck", "check_wire_speeds"]

Array = NDArray[np.float64]

#: Relative slack on the limits, so a path scaled to the limit counts as feasible.
_TOLERANCE = 1e-9


@dataclass(frozen=True)
class SpeedCheck:
    """Result of :func:`check_wire_speeds`.

    Attributes:
        max_speed: the winding-speed limit used [m/s].
        peak_speeds: (m,) max ``|ldot_i|`` over the trajectory [m/s].
        peak_times: (m,) when each peak occurs [s, absolute].
        worst_wire: index (into the given exit points) of the largest peak.
        feasible: every peak within its limit.
        exceeding: wires whose speed (or acceleration) exceeds the limit.
        first_violation_time: first sampled time a limit is exceeded [s], or None.
        shortest_feasible_duration: total duration [s] of the time-scaled path
            (:meth:`Trajectory.time_scaled`) whose peaks meet the limits exactly,
            ``T * max(peak / max_speed, sqrt(peak_acc / max_acceleration))``.
        peak_accelerations: (m,) max ``|lddot_i|`` [m/s^2].
        max_acceleration: acceleration limit used [m/s^2] or None (not checked).
    """

    max_speed: float
    peak_speeds: np.ndarray
    peak_times: np.ndarray
    worst_wire: int
    feasible: bool
    exceeding: tuple[int, ...]
    first_violation_time: float | None
    shortest_feasible_duration: float
    peak_accelerations: np.ndarray
    max_acceleration: float | None = None

    @property
    def peak_speed(self) -> float:
        return float(self.peak_speeds[self.worst_wire])


def _golden_max(f, lo: float, hi: float, iterations: int = 24) -> tuple[float, float]:
    """Maximise a unimodal ``f`` on ``[lo, hi]`` by golden-section search."""
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(iterations):
        if f1 >= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = f(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = f(x2)
    return (x1, f1) if f1 >= f2 else (x2, f2)


def _refine(values: Array, times: Array, f) -> tuple[Array, Array]:
    """Per column ``i`` of sampled ``values``, the peak of ``f(t, i)`` near the best sample."""
    m = values.shape[1]
    peaks, peak_times = values.max(axis=0), times[np.argmax(values, axis=0)]
    for i in range(m):
        k = int(np.argmax(values[:, i]))
        lo, hi = times[max(k - 1, 0)], times[min(k + 1, len(times) - 1)]
        t_star, v_star = _golden_max(lambda t, i=i: f(t, i), lo, hi)
        if v_star > peaks[i]:
            peaks[i], peak_times[i] = v_star, t_star
    return peaks, peak_times


def check_wire_speeds(
    trajectory: Any,
    exit_points_in_body: ArrayLike,
    anchors_in_world: ArrayLike,
    max_speed: float = 0.242,
    samples: int = 200,
    max_acceleration: float | None = None,
) -> SpeedCheck:
    """Check the wire winding speeds ``ldot = -W^T xi`` along a trajectory.

    Samples ``samples`` uniform times plus both sides of every knot, then
    refines each wire's speed peak (and acceleration peak, if
    ``max_acceleration`` is given; otherwise the sampled maximum is reported)
    by golden-section search between the neighbouring samples. The winch limit (paper: 242 mm/s)
    applies to winding in and paying out alike; a peak counts as exceeding
    when it is above the limit by more than a relative 1e-9.

    Args:
        trajectory: the path, a :class:`~cubix_mission.trajectory.Trajectory`.
        exit_points_in_body: (m, 3) exit points of the wires used [m].
        anchors_in_world: (m, 3) their anchors [m].
        max_speed: winding speed limit [m/s].
        samples: number of uniform samples (>= 2).
        max_acceleration: optional wire acceleration limit [m/s^2].

    Returns:
        A :class:`SpeedCheck`.
    """
    if not (math.isfinite(max_speed) and max_speed > 0.0):
        raise ValueError(f"max_speed must be finite and > 0 m/s, got {max_speed!r}")
    if max_acceleration is not None and not (
        math.isfinite(max_acceleration) and max_acceleration > 0.0
    ):
        raise ValueError(f"max_acceleration must be > 0 m/s^2 or None, got {max_acceleration!r}")
    if samples < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    geometry = WireGeometry(exit_points_in_body, anchors_in_world)

    def rates(t: float) -> tuple[Array, Array]:
        ref = trajectory.sample(t)
        geometry.update(ref.rotation, ref.position)
        xi, acc = ref.twist, ref.acceleration
        return geometry.length_rates(xi), geometry.accelerations(xi, acc)

    def speed(t: float, i: int) -> float:
        ref = trajectory.sample(t)
        geometry.update(ref.rotation, ref.position)
        return abs(float(geometry.length_rates(ref.twist)[i]))

    def acceleration(t: float, i: int) -> float:
        return abs(float(rates(t)[1][i]))

    # Accelerations jump at the knots (the spline is C1): sample both sides.
    knots = np.asarray(trajectory.knot_times, dtype=float)
    left_of_knots = knots[1:-1] - 1e-9 * trajectory.duration
    times = np.union1d(
        np.linspace(trajectory.start_time, trajectory.end_time, samples),
        np.concatenate([knots, left_of_knots]),
    )
    values = [rates(float(t)) for t in times]
    speeds = np.abs(np.array([v[0] for v in values]))
    accelerations = np.abs(np.array([v[1] for v in values]))
    peak_speeds, peak_times = _refine(speeds, times, speed)
    if max_acceleration is None:
        peak_accelerations = accelerations.max(axis=0)
    else:
        peak_accelerations, _ = _refine(accelerations, times, acceleration)
    over = speeds > max_speed
    if max_acceleration is not None:
        over |= accelerations > max_acceleration
    exceeding = peak_speeds > max_speed * (1.0 + _TOLERANCE)
    if max_acceleration is not None:
        exceeding |= peak_accelerations > max_acceleration * (1.0 + _TOLERANCE)
    rows = np.flatnonzero(over.any(axis=1))
    first = float(times[rows[0]]) if rows.size else None
    if first is None and exceeding.any():
        first = float(peak_times[np.flatnonzero(exceeding)].min())
    factor = float(peak_speeds.max()) / max_speed
    if max_acceleration is not None:
        factor = max(factor, math.sqrt(float(peak_accelerations.max()) / max_acceleration))
    return SpeedCheck(
        max_speed=float(max_speed),
        peak_speeds=peak_speeds,
        peak_times=peak_times,
        worst_wire=int(np.argmax(peak_speeds)),
        feasible=not bool(exceeding.any()),
        exceeding=tuple(int(i) for i in np.flatnonzero(exceeding)),
        first_violation_time=first,
        shortest_feasible_duration=trajectory.duration * factor,
        peak_accelerations=peak_accelerations,
        max_acceleration=max_acceleration,
    )
