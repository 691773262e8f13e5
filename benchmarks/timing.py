"""Timing helpers shared by the benchmark modules."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def time_calls(fn: Callable[[int], object], n: int, warmup: int = 50) -> np.ndarray:
    """Call ``fn(i)`` ``warmup + n`` times; return the last ``n`` durations [us]."""
    for i in range(warmup):
        fn(i)
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn(i)
        out[i] = (clock() - t0) * 1e-3
    return out


def row(name: str, samples_us: np.ndarray, goal: str = "", note: str = "") -> dict:
    return {
        "name": name,
        "median_us": float(np.median(samples_us)),
        "p99_us": float(np.percentile(samples_us, 99)),
        "samples": int(len(samples_us)),
        "goal": goal,
        "note": note,
    }
