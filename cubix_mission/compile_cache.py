"""Whether the compiled 1 kHz core is in numba's cache (and so, what a first run costs),
and that no cached kernel is older than a kernel it calls.

The kernels are compiled with ``cache=True``: the first run after an install
compiles them (tens of seconds on 2 cores, docs/performance.md) and stores the
machine code next to the modules (``__pycache__``); later runs load it in well
under a second. :func:`kernels_cached` looks for the cache index of the main
kernels without compiling anything, so the CLI can say what the wait is for.

A function's cache entry is keyed by its own file only: a kernel that calls a
kernel of another module keeps the callee's machine code from when it was
compiled. Editing ``winch.py`` alone would leave ``control_kernels`` and
``sim.control_cycle`` running the old winch law with no error (an install rewrites
every file, so users never meet this; developers do). :func:`drop_stale_kernels`,
called when the package is imported, fingerprints every source file that holds a
compiled kernel and, when any of them changed since the caches were written,
removes all of their cache files, so the next run compiles them afresh.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["kernels_cached", "compile_notice", "drop_stale_kernels", "kernel_sources"]

#: the packages whose modules hold numba kernels (tests: kernels that call them)
_PACKAGES = ("cubix_mission", "sim", "drone", "tests")
_STAMP = "compiled-kernels.sha256"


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


def kernel_sources(root: Path | None = None) -> list[Path]:
    """The source files of the kernel packages that define numba kernels, sorted."""
    root = Path(__file__).resolve().parents[1] if root is None else root
    out = []
    for package in _PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            try:
                if b"njit" in path.read_bytes():
                    out.append(path)
            except OSError:
                continue
    return out


def drop_stale_kernels(root: Path | None = None) -> bool:
    """Remove every kernel cache file when a kernel source changed since the caches
    were stamped (module docstring); True when it removed anything. Never raises: a
    read-only install keeps its caches as they are."""
    root = Path(__file__).resolve().parents[1] if root is None else root
    try:
        sources = kernel_sources(root)
        digest = hashlib.sha256()
        for path in sources:
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
        fingerprint = digest.hexdigest()
        stamp = root / "cubix_mission" / "__pycache__" / _STAMP
        if stamp.is_file() and stamp.read_text().strip() == fingerprint:
            return False
        removed = False
        for path in sources:
            cache = path.parent / "__pycache__"
            for entry in cache.glob(f"{path.stem}.*.nb[ic]") if cache.is_dir() else ():
                entry.unlink(missing_ok=True)
                removed = True
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(fingerprint + "\n")
        return removed
    except OSError:
        return False
