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
