"""Suite-wide collection order: the long simulated missions start first.

The README's test line runs on pytest-xdist workers (``-n auto --dist load`` in
pyproject.toml, which hands the first tests out round robin); handing the few
long mission tests out first spreads them over the workers and lets the many
short tests fill the gaps, instead of leaving one mission running alone at the end.
"""

from __future__ import annotations


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: 0 if item.get_closest_marker("slow") else 1)
