"""Performance harness: ``python -m benchmarks [--quick] [--json FILE] [--only NAME]``.

Each ``benchmarks/bench_*.py`` module exposes ``run(quick=False) -> list[dict]``;
rows have ``name`` and either ``median_us``/``p99_us`` or ``value``/``unit``,
optionally ``goal`` and ``note``. Timing goals live here, never in tests.
"""
