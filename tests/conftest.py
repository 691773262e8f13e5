"""Suite-wide collection order: the long simulated missions start first.

The README's test line runs on pytest-xdist workers (``-n auto --dist loadgroup``
in pyproject.toml: tests go out one at a time to whichever worker is free, in
collection order). Handing the few long mission tests out first spreads them
over the workers and lets the many short tests fill the gaps, instead of leaving
one mission running alone at the end (measured: 2 min 01 s against 3 min 35 s
with ``--dist load``, which hands out contiguous chunks).
"""

from __future__ import annotations

import os


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: 0 if item.get_closest_marker("slow") else 1)


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker more than the cores. The protocol-link tests run on
    wall time (paced, mostly waiting on sockets), so a spare worker keeps the
    cores busy meanwhile."""
    return (os.cpu_count() or 1) + 1


def pytest_configure(config):
    """Before the xdist workers start, compile the 1 kHz core once if numba's cache is
    cold (the first run after an install): otherwise every worker compiles the same
    kernels at the same time, several times the CPU."""
    if os.environ.get("PYTEST_XDIST_WORKER") or not getattr(config.option, "numprocesses", None):
        return
    from cubix_mission.compile_cache import kernels_cached

    if not kernels_cached():
        _run_a_short_mission()


def _run_a_short_mission() -> None:
    """frame_8wire up to its first move: direct tension, pose control, the compiled
    cycle, the sensors and the physics all run (and are compiled and cached)."""
    import tempfile
    from pathlib import Path

    from cubix_mission.backends import create_backend
    from cubix_mission.mission.executor import Executor
    from cubix_mission.mission.schema import load_mission

    path = Path(__file__).resolve().parents[1] / "missions" / "frame_8wire.yaml"
    text = path.read_text().split("  - move:\n      name: over_the_box")[0]
    with tempfile.TemporaryDirectory() as tmp:
        short = Path(tmp) / "warm_up.yaml"
        short.write_text(text)
        mission = load_mission(short)
    backend, world = create_backend(
        "sim",
        mission.robot,
        mission.environment,
        seed=0,
        start_position=mission.start.position,
        start_rpy=mission.start.rpy,
    )
    Executor(mission, backend, world, site=world).run()
