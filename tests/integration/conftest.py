"""Shared fixtures: run each shipped mission once per test session, read its log."""

from __future__ import annotations

from pathlib import Path

import pytest

from cubix_mission.cli import main
from cubix_mission.log import LogReader

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"


def run_mission(path: Path, log: Path, *extra: str) -> int:
    return main(["run", str(path), "--log", str(log), "--quiet", *extra])


@pytest.fixture(scope="session")
def mission_log(tmp_path_factory):
    """``mission_log(name) -> (exit_code, LogReader)``, each mission run once."""
    cache: dict[str, tuple[int, LogReader]] = {}

    def get(name: str):
        if name not in cache:
            log = tmp_path_factory.mktemp(name) / f"{name}.mcap"
            code = run_mission(MISSIONS / f"{name}.yaml", log)
            cache[name] = (code, LogReader(log))
        return cache[name]

    return get
