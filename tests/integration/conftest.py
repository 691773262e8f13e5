"""Shared fixtures: run each shipped mission once per test session, read its log.

Under pytest-xdist every worker asks for the same logs: the first one to ask runs
the mission (under a file lock in the session's shared temporary directory) and
the others wait and read its log, so a mission costs one run per session.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
from pathlib import Path

import pytest

from cubix_mission.cli import main
from cubix_mission.log import LogReader

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"


def run_mission(path: Path, log: Path, *extra: str, events: Path | None = None) -> int:
    """Run a mission; with ``events``, its ``run --json`` NDJSON events go to that file.
    On the ``ideal`` plant unless ``extra`` names one: these tests' figures are exact
    (``run``'s default is ``nominal``; tests/integration/test_nominal_plant.py)."""
    if "--reality" not in extra:
        extra = ("--reality", "ideal", *extra)
    if events is None:
        return main(["run", str(path), "--log", str(log), "--quiet", *extra])
    with open(events, "w") as out, contextlib.redirect_stdout(out):
        return main(["run", str(path), "--log", str(log), "--quiet", "--json", *extra])


@pytest.fixture(scope="session")
def shared_dir(tmp_path_factory, worker_id) -> Path:
    """A directory every xdist worker of this session sees (the session's base temp)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if worker_id != "master" else base
    path = root / "shared-missions"
    path.mkdir(exist_ok=True)
    return path


class SharedLogReader(LogReader):
    """A session's shared log: each topic is decoded once per worker (the 205 s
    flying_anchors log's ``/sim/truth`` alone costs about 2 CPU-s to decode, and
    several tests read it). Its messages are shared: tests only read them."""

    def read_topic(self, topic: str) -> list[tuple[float, dict]]:
        cache = self.__dict__.setdefault("_decoded_topics", {})
        if topic not in cache:
            cache[topic] = super().read_topic(topic)
        return cache[topic]


@pytest.fixture(scope="session")
def mission_log(shared_dir):
    """``mission_log(name) -> (exit_code, LogReader)``, each mission run once per session
    (a :class:`SharedLogReader`: read, never modify, its messages)."""
    cache: dict[str, tuple[int, LogReader]] = {}

    def get(name: str):
        if name not in cache:
            log = shared_dir / f"{name}.mcap"
            code_file = shared_dir / f"{name}.exit"
            with open(shared_dir / f"{name}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                try:
                    if not code_file.exists():
                        events = shared_dir / f"{name}.ndjson"
                        code = run_mission(MISSIONS / f"{name}.yaml", log, events=events)
                        code_file.write_text(str(code))
                finally:
                    fcntl.flock(lock, fcntl.LOCK_UN)
            cache[name] = (int(code_file.read_text()), SharedLogReader(log))
        return cache[name]

    return get


@pytest.fixture(scope="session")
def mission_finished(mission_log, shared_dir):
    """``mission_finished(name) -> dict``: the ``run_finished`` event of that mission's run."""

    def get(name: str) -> dict:
        mission_log(name)
        lines = (shared_dir / f"{name}.ndjson").read_text().splitlines()
        return next(e for e in map(json.loads, lines) if e["event"] == "run_finished")

    return get
