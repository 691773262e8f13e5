"""Time intervals of sampled boolean flags (saturated wires, unrealised wrench, slack).

A message at run time ``t_k`` stands for the span ``[t_k, t_k + dt_k)`` until the
next message, ``dt_k = t_{k+1} - t_k``, capped at twice the median spacing so
that a pause in logging (a topic written only in some control modes) does not
count as flagged time; the last message gets the median spacing.
"""

from __future__ import annotations

import numpy as np

__all__ = ["sample_spans", "flag_intervals", "flagged_time"]


def sample_spans(t: np.ndarray) -> np.ndarray:
    """Duration [s] each sample of the sorted times ``t`` [s] stands for (see module doc)."""
    t = np.asarray(t, dtype=float)
    if len(t) == 0:
        return np.zeros(0)
    if len(t) == 1:
        return np.zeros(1)
    gaps = np.diff(t)
    typical = float(np.median(gaps))
    return np.minimum(np.append(gaps, typical), 2.0 * typical)


def flag_intervals(
    t: np.ndarray, flags: np.ndarray, merge_gap: float = 0.0
) -> list[tuple[float, float, int]]:
    """Intervals where ``flags`` is set, as ``(start, end, samples)``.

    A run of consecutive flagged samples ``k0..k1`` spans ``[t_k0, t_k1 + dt_k1)``
    (:func:`sample_spans`). Runs whose gap (next start minus previous end) is at
    most ``merge_gap`` [s] are merged; ``samples`` counts the flagged samples.

    Args:
        t: (n,) sorted sample times [s].
        flags: (n,) booleans.
        merge_gap: largest gap [s] bridged between two runs.
    """
    t = np.asarray(t, dtype=float)
    flags = np.asarray(flags, dtype=bool)
    if len(t) == 0 or not flags.any():
        return []
    spans = sample_spans(t)
    edges = np.diff(np.concatenate(([0], flags.astype(np.int8), [0])))
    starts = np.nonzero(edges == 1)[0]
    stops = np.nonzero(edges == -1)[0] - 1  # last flagged sample of each run
    out: list[tuple[float, float, int]] = []
    for k0, k1 in zip(starts, stops, strict=True):
        start, end, n = float(t[k0]), float(t[k1] + spans[k1]), int(k1 - k0 + 1)
        if out and start - out[-1][1] <= merge_gap + 1e-9:
            prev = out.pop()
            start, n = prev[0], prev[2] + n
        out.append((start, end, n))
    return out


def flagged_time(t: np.ndarray, flags: np.ndarray) -> float:
    """Total time [s] the flag is set: the sum of the spans of the flagged samples."""
    flags = np.asarray(flags, dtype=bool)
    if len(flags) == 0:
        return 0.0
    return float(np.sum(sample_spans(t)[flags]))
