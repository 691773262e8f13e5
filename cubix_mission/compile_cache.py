"""Whether the compiled 1 kHz core is in numba's cache (and so, what a first run costs).

The kernels are compiled with ``cache=True``: the first run after an install
compiles them (tens of seconds on 2 cores, docs/performance.md) and stores the
machine code next to the modules (``__pycache__``); later runs load it in well
under a second. :func:`kernels_cached` looks for the cache index of the main
kernels without compiling anything, so the CLI can say what the wait is for.
"""

from __future__ import annotations

import os

__all__ = ["kernels_cached", "compile_notice"]


def _index_exists(dispatcher) -> bool:
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return bool(index) and os.path.exists(index)


def kernels_cached() -> bool:
    """True when the kernels a run calls first (controllers, trajectory, odometry) have
    a cache index: they were compiled on this machine before."""
    from cubix_mission import control_kernels, odometry_kernels, trajectory_kernel

    return all(
        _index_exists(d)
        for d in (
            control_kernels.pose_control_kernel,
            control_kernels.direct_tension_kernel,
            trajectory_kernel.sample_trajectory,
            odometry_kernels.odometry_filter_update,
        )
    )


def compile_notice() -> str:
    """One line for the console: cached, or what the first run will do."""
    if kernels_cached():
        return "compiled core: cached"
    return (
        "compiled core: not cached yet; this first run compiles it (about 30-60 s on "
        "2 cores) and caches it for later runs"
    )
