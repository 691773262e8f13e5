"""Shared fixtures: run each shipped mission once per test session, read its log.

Under pytest-xdist every worker asks for the same logs: the first one to ask runs
the mission (under a file lock in the session's shared temporary directory) and
the others wait and read its log, so a mission costs one run per session.
"""

from __future__ import annotations

import fcntl
from pathlib import Path

import pytest

from cubix_mission.cli import main
from cubix_mission.log import LogReader

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"


def run_mission(path: Path, log: Path, *extra: str) -> int:
    return main(["run", str(path), "--log", str(log), "--quiet", *extra])


@pytest.fixture(scope="session")
def shared_dir(tmp_path_factory, worker_id) -> Path:
    """A directory every xdist worker of this session sees (the session's base temp)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if worker_id != "master" else base
    path = root / "shared-missions"
    path.mkdir(exist_ok=True)
    return path


@pytest.fixture(scope="session")
def mission_log(shared_dir):
    """``mission_log(name) -> (exit_code, LogReader)``, each mission run once per session."""
    cache: dict[str, tuple[int, LogReader]] = {}

    def get(name: str):
        if name not in cache:
            log = shared_dir / f"{name}.mcap"
            code_file = shared_dir / f"{name}.exit"
            with open(shared_dir / f"{name}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                try:
                    if not code_file.exists():
                        code = run_mission(MISSIONS / f"{name}.yaml", log)
                        code_file.write_text(str(code))
                finally:
                    fcntl.flock(lock, fcntl.LOCK_UN)
            cache[name] = (int(code_file.read_text()), LogReader(log))
        return cache[name]

    return get
