"""Sweep throughput (issue 17): runs of outdoor_trees per CPU-second, the 1000-run sweep's
wall time on this machine extrapolated, and the cheaper way to keep failed runs' logs.

Each run's CPU time is the worker's process time (the row's ``cpu_time``); the sweep's
wall time is measured with embedded Ray on 2 workers and includes Ray's start-up.
The log strategies of ``--keep-logs failed`` (:data:`cubix_mission.sweep.worker.
LOG_STRATEGIES`) are timed in-process on the same runs: ``rerun`` (no log; a failed
run again with its log), ``delete`` (every run logged; the successes' deleted) and
``auto`` (the default: each worker picks the cheaper of the two from its runs' costs
and failures), once on the benchmark's sweep, where most runs fail, and once on the
ideal plant, where none does.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path

from cubix_mission.sweep.campaign import run_sweep
from cubix_mission.sweep.spec import SweepSpec
from cubix_mission.sweep.table import read_table

MISSION = Path(__file__).resolve().parents[1] / "missions" / "outdoor_trees.yaml"
#: the issue's case: the nominal plant with randomized anchors (and the drum-radius law
#: off, as in docs/campaigns.md's figures: before the controller modelled the drum, every
#: nominal run failed at lift_off with it on)
VARY = (("reality.winch_drum_growth", "0"), ("reality.anchor_offset_tree", "uniform(0,0.12)"))


def _spec(runs: int, keep_logs: str) -> SweepSpec:
    return SweepSpec(
        str(MISSION), MISSION.read_text(), str(MISSION.parent), runs, seed=5, vary=VARY,
        reality="nominal", keep_logs=keep_logs,
    )  # fmt: skip


def _cpu(directory: Path) -> tuple[float, int, int]:
    table = read_table(directory).to_pylist()
    ok = sum(r["outcome"] == "succeeded" for r in table)
    return sum(r["cpu_time"] for r in table), len(table), ok


def run(quick: bool = False) -> list[dict]:
    runs = 6 if quick else 20
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_sweep(_spec(runs, "none"), Path(tmp) / "ray", workers=2, progress=False)
        wall = time.perf_counter() - t0
        cpu, n, ok = _cpu(Path(tmp) / "ray")
        per_cpu = n / cpu
        rows.append(
            {
                "name": "sweep_outdoor_trees_runs_per_cpu",
                "value": per_cpu,
                "unit": "runs per CPU s",
                "goal": ">= 0.83 (1000 runs in 10 min on 2 cores)",
                "note": f"{n} runs ({ok} succeeded), {cpu:.1f} CPU s in the workers, no logs",
            }
        )
        rows.append(
            {
                "name": "sweep_outdoor_trees_1000_runs_wall",
                "value": 1000.0 / per_cpu / 2.0 + wall - cpu / 2.0,
                "unit": "s (extrapolated, 2 cores)",
                "goal": "<= 600 s",
                "note": f"{n} runs took {wall:.1f} s wall with embedded Ray on 2 workers "
                "(start-up included); 1000 runs at the same CPU per run on 2 free cores",
            }
        )
        for case, reality in (("most_fail", "nominal"), ("none_fail", "ideal")):
            costs = {}
            for strategy in ("auto", "rerun", "delete"):
                out = Path(tmp) / f"{case}-{strategy}"
                spec = replace(_spec(runs, "failed"), reality=reality)
                run_sweep(spec, out, workers=1, progress=False, strategy=strategy)
                costs[strategy] = _cpu(out)[0]
                ok = _cpu(out)[2]
            best = min(costs["rerun"], costs["delete"])
            rows.append(
                {
                    "name": f"sweep_keep_failed_logs_auto_{case}",
                    "value": costs["auto"] / best,
                    "unit": "CPU ratio to the cheaper fixed strategy",
                    "goal": "<= 1.1",
                    "note": f"auto {costs['auto']:.1f}, rerun {costs['rerun']:.1f}, delete "
                    f"{costs['delete']:.1f} CPU s ({ok}/{runs} runs succeeded, {reality} "
                    "plant)",
                }
            )
    return rows
