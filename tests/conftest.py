"""Suite-wide collection order: the long simulated missions start first.

The README's test line runs on pytest-xdist workers (``-n auto --dist loadgroup``
in pyproject.toml: tests go out one at a time to whichever worker is free, in
collection order). Handing the few long mission tests out first spreads them
over the workers and lets the many short tests fill the gaps, instead of leaving
one mission running alone at the end (measured: 2 min 01 s against 3 min 35 s
with ``--dist load``, which hands out contiguous chunks).
"""

from __future__ import annotations

import gc
import os
import resource
from pathlib import Path

import cv2
import pytest

import cubix_mission  # noqa: F401  (first: its kernel cache is in place before any kernel loads)

# The suite's workers fill the cores already: OpenCV's own thread pool (the simulated
# drones' tag detection, camera remaps) only adds spinning on top (measured on a
# flying_anchors deploy: 21.6 CPU-s with its 2 threads, 20.1 with 1, the same log).
cv2.setNumThreads(1)


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: 0 if item.get_closest_marker("slow") else 1)


def pytest_collection_finish(session):
    """Each worker holds what it imported and collected (and, later, decoded shared logs)
    for the whole session: frozen out of the collector's generations, and with young
    collections 14x rarer, the cyclic GC costs the suite about 8 CPU-s instead of 16
    (measured with ``gc.callbacks`` on the 3 workers of a full run)."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(10_000, 10, 10)


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker more than the cores. The protocol-link tests run on
    wall time (paced, mostly waiting on sockets), so a spare worker keeps the
    cores busy meanwhile."""
    return (os.cpu_count() or 1) + 1


#: a directory: each test's CPU time (its worker's own and its subprocesses') is
#: appended to ``<dir>/cpu-<worker>.tsv`` (the suite's CPU budget, test by test;
#: ``python -m tests.cpu_report DIR`` ranks them)
CPU_REPORT_ENV = "CUBIX_TEST_CPU_REPORT"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    directory = os.environ.get(CPU_REPORT_ENV)
    if not directory:
        yield
        return
    before = _cpu_seconds()
    yield
    used = _cpu_seconds() - before
    worker = os.environ.get("PYTEST_XDIST_WORKER", "master")
    Path(directory).mkdir(parents=True, exist_ok=True)
    with open(Path(directory) / f"cpu-{worker}.tsv", "a") as out:
        out.write(f"{used:.3f}\t{item.nodeid}\n")


def _cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)  # waited-for subprocesses
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


#: set when this session compiled the core from a cold cache: the log of that run
COLD_LOG_ENV = "CUBIX_TEST_COLD_COMPILE_LOG"


def pytest_configure(config):
    """Before the xdist workers start, compile the 1 kHz core once if the kernel cache is
    cold (a new machine, or changed kernel sources): otherwise every worker compiles the same
    kernels at the same time, several times the CPU. The run's log is kept for
    ``tests/integration/test_compile_determinism.py`` (workers inherit the path)."""
    if os.environ.get("PYTEST_XDIST_WORKER") or not getattr(config.option, "numprocesses", None):
        return
    from cubix_mission.compile_cache import dispatcher_cached, kernels_cached
    from sim.control_cycle import control_cycle

    # the simulator's cycle too: the longest to compile (a cache that holds only the
    # controllers, from a test of them, would leave it to every worker)
    if not (kernels_cached() and dispatcher_cached(control_cycle)):
        import tempfile

        log = Path(tempfile.mkdtemp(prefix="cubix-cold-")) / "cold.mcap"
        run_short_mission(log)
        os.environ[COLD_LOG_ENV] = str(log)
        _compile_the_rest()


def _compile_the_rest() -> None:
    """The compiled kernels the short mission does not reach: the planner's (a ``plan``
    of frame_8wire, about 11 CPU-s to compile) and the tags' edge refinement."""
    import contextlib
    import io

    import numpy as np

    from cubix_mission.cli import main
    from drone.corner_refinement import _edge_points

    mission = Path(__file__).resolve().parents[1] / "missions" / "frame_8wire.yaml"
    with contextlib.redirect_stdout(io.StringIO()):
        main(["plan", str(mission), "--json"])
    patch = np.zeros((12, 12))
    patch[:, 6:] = 255.0
    line = np.array([6.0, 2.0]), np.array([6.0, 10.0]), np.array([-1.0, 0.0])
    _edge_points(patch, *line, np.linspace(0.2, 0.8, 6), np.linspace(-2, 2, 17), np.zeros((6, 2)))


def short_mission_file(directory) -> Path:
    """frame_8wire up to its first move (tension-up, then a lift): direct tension, pose
    control, the compiled cycle, the sensors and the physics all run."""
    path = Path(__file__).resolve().parents[1] / "missions" / "frame_8wire.yaml"
    text = path.read_text().split("  - move:\n      name: over_the_box")[0]
    short = Path(directory) / "lift.yaml"
    short.write_text(text.replace("name: frame_8wire", "name: lift"))
    return short


def run_short_mission(log) -> int:
    """Run :func:`short_mission_file` through the CLI on the ``ideal`` plant, logging to
    ``log``."""
    from cubix_mission.cli import main

    args = ["run", str(short_mission_file(log.parent)), "--log", str(log), "--quiet"]
    return main([*args, "--reality", "ideal"])
