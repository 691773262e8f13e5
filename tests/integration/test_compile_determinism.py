"""Same mission and seed, bit-identical log (wall-clock fields masked), whether the
compiled core was loaded from numba's cache or compiled afresh (a first run after
an install): compilation must not change a single number (no fastmath), and the
cache must not hold code older than the sources (numba's cache does not notice
edits to a kernel's callees in other modules; a stale entry shows up here as a
difference).

The cold run is the one tests/conftest.py makes before the workers start when the
cache is cold (a new machine, or the first session after a kernel source changed:
the cache is keyed by the kernel sources, cubix_mission.compile_cache): compiling
twice would cost the suite another 35 CPU-seconds. With a warm cache there is no
cold run to compare with."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.conftest import COLD_LOG_ENV, run_short_mission
from tests.integration.test_run_behaviour import contents

pytestmark = pytest.mark.slow


@pytest.mark.skipif(
    not os.environ.get(COLD_LOG_ENV),
    reason="the compiled core was cached: the cold-compile run happens on a new machine "
    "or in the first test session after a kernel source changed",
)
def test_a_cold_compile_gives_the_same_log_as_the_cache(tmp_path):
    cold = Path(os.environ[COLD_LOG_ENV])
    warm = tmp_path / "warm.mcap"
    assert run_short_mission(warm) == 0
    a, b = contents(cold), contents(warm)
    assert len(a) > 1000
    assert a == b
