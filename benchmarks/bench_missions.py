"""Closed-loop real-time factor of each shipped mission (controller at 1 kHz, logging on),
on the plant ``cubix-mission run`` simulates by default (the mission's ``reality:``, else
``nominal``).

Run alone with ``python -m benchmarks.bench_missions [NAME ...]`` (shipped missions by
name, default all), which prints the rows as JSON lines."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from cubix_mission.backends import backend_for_mission
from cubix_mission.log import RunLogger, run_metadata
from cubix_mission.mission.executor import Executor
from cubix_mission.mission.schema import load_mission
from cubix_mission.mission.telemetry import Telemetry

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def _run(path: Path, log: Path | None) -> tuple[float, float, list[float]]:
    from cubix_mission.cli import default_plant

    mission = load_mission(path)
    backend, world = backend_for_mission(mission, reality=default_plant(mission))
    telemetry = None
    logger = None
    if log is not None:
        logger = RunLogger(
            log,
            metadata=run_metadata(
                mission_file=str(path),
                mission_text=mission.text,
                robot=mission.robot,
                environment=mission.environment,
                seed=mission.seed,
            ),
        )
        logger.open()
        telemetry = Telemetry.of_world(logger, mission, world)
    t0, c0 = time.perf_counter(), time.process_time()
    result = Executor(mission, backend, world, site=world, telemetry=telemetry).run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if logger is not None:
        logger.close()
    return result.duration, wall, cpu


def _median(values: list[float]) -> float:
    return sorted(values)[len(values) // 2]


def run(quick: bool = False, names: tuple[str, ...] = ()) -> list[dict]:
    """Per mission (``names``: these shipped missions only; ``quick``: outdoor_trees): one
    bare run first (it loads the cached compiled core, which a process pays once:
    docs/performance.md gives the start-up apart), then the median of 3 logged and 3
    bare runs (1 each for a mission that takes over 20 s)."""
    rows = []
    goals = {"frame_8wire": ">= 30x", "outdoor_trees": ">= 50x", "flying_anchors": ">= 5x"}
    names = ("outdoor_trees",) if quick else names
    for path in sorted(MISSIONS.glob("*.yaml")):
        if names and path.stem not in names:
            continue
        sim_bare, first_wall, first_cpu = _run(path, None)
        repeats = 1 if first_wall > 20.0 else 3
        logged: list[tuple[float, float, float]] = []
        bare = [] if repeats > 1 else [(sim_bare, first_wall, first_cpu)]
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as tmp:
                logged.append(_run(path, Path(tmp) / "run.mcap"))
            if repeats > 1:
                bare.append(_run(path, None))
        sim_logged = logged[0][0]
        wall_logged, cpu_logged = _median([r[1] for r in logged]), _median([r[2] for r in logged])
        wall_bare, cpu_bare = _median([r[1] for r in bare]), _median([r[2] for r in bare])
        rows.append(
            {
                "name": f"mission_{path.stem}_realtime_factor_per_cpu",
                "value": sim_logged / cpu_logged,
                "without_log": sim_bare / cpu_bare,
                "unit": "simulated s per CPU s",
                "goal": goals.get(path.stem, ""),
                "note": f"{sim_logged:.1f} s simulated in {cpu_logged:.2f} CPU s (process time: "
                f"stable on a shared machine), logging on; {sim_bare / cpu_bare:.1f}x "
                "without a log",
            }
        )
        rows.append(
            {
                "name": f"mission_{path.stem}_realtime_factor",
                "value": sim_logged / wall_logged,
                "unit": "x real time",
                "goal": "",
                "note": f"{sim_logged:.1f} s simulated in {wall_logged:.1f} s wall, logging on",
            }
        )
        rows.append(
            {
                "name": f"mission_{path.stem}_logging_overhead",
                "value": 100.0 * (wall_logged - wall_bare) / wall_bare,
                "unit": "% of wall time",
                "goal": "<= 10 %",
                "note": f"{wall_bare:.1f} s wall without a log",
            }
        )
    return rows


if __name__ == "__main__":
    import json
    import sys

    for row in run(names=tuple(sys.argv[1:])):
        print(json.dumps(row), flush=True)
