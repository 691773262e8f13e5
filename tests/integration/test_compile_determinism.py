"""Same mission and seed, bit-identical log (wall-clock fields masked), whether the
compiled core was loaded from numba's cache or compiled afresh (a first run after
an install): compilation must not change a single number (no fastmath), and the
cache must not hold code older than the sources (numba's cache does not notice
edits to a kernel's callees in other modules; a stale entry shows up here as a
difference)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cubix_mission.cli import main
from tests.integration.test_run_behaviour import contents

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def test_a_cold_compile_gives_the_same_log_as_the_cache(tmp_path):
    text = (ROOT / "missions" / "frame_8wire.yaml").read_text()
    text = text.split("  - move:\n      name: over_the_box")[0]  # tension-up and a lift
    mission = tmp_path / "lift.yaml"
    mission.write_text(text.replace("name: frame_8wire", "name: lift"))
    warm, cold = tmp_path / "warm.mcap", tmp_path / "cold.mcap"
    assert main(["run", str(mission), "--log", str(warm), "--quiet"]) == 0
    cache = tmp_path / "numba-cache"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    proc = subprocess.run(
        [sys.executable, "-m", "cubix_mission.launcher", "run", str(mission)]
        + ["--log", str(cold), "--quiet"],
        capture_output=True,
        text=True,
        env=env,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr
    assert "compiles it" in proc.stderr  # it did start from an empty cache
    assert list(cache.rglob("*.nbc"))  # and compiled into it
    a, b = contents(warm), contents(cold)
    assert len(a) > 1000
    assert a == b
