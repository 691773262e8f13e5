"""One run of a sweep: draw, build, simulate, measure; the same in this process or in
a Ray worker, so a row depends only on the sweep's settings and the run's index.

Logs (``--keep-logs failed``, the default), by one of :data:`LOG_STRATEGIES`:

- ``rerun``: a run goes without a log, and a run that did not succeed is run again
  with its log (the simulation is deterministic: the same seed gives the same run;
  the row says whether the logged run ended the same way);
- ``delete``: every run is logged and the successes' logs are deleted;
- ``auto`` (the default): each worker process measures what a run costs it with and
  without a log and how many of its runs fail, and takes the cheaper of the two for
  the next run (:class:`LogCosts`). A log costs about as much again as the run
  (outdoor_trees), so rerunning is cheaper while fewer than about half the runs fail.

benchmarks/bench_sweep.py measures the three.
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from cubix_mission.errors import CubixError, MissionError, SafetyStop, SolverError
from cubix_mission.sweep.spec import RunPlan, SweepSpec

__all__ = ["run_one", "LOG_STRATEGIES", "LogCosts", "log_name", "EXIT_OF"]

LOG_STRATEGIES = ("auto", "rerun", "delete")
#: outcome -> exit code, as ``cubix-mission run`` would end (invalid: bad input)
EXIT_OF = {"succeeded": 0, "failed": 1, "error": 1, "invalid": 2, "stopped": 130}


class LogCosts:
    """What runs have cost this process (CPU seconds, without and with a log) and how
    many failed; :meth:`choose` picks the strategy with the lower expected cost per
    run: ``rerun`` costs ``bare + f * logged``, ``delete`` costs ``logged``, ``f`` the
    share of failures (a prior of one failure in two runs until there are runs)."""

    def __init__(self) -> None:
        self.bare = [0.0, 0]  # CPU seconds, runs
        self.logged = [0.0, 0]
        self.failed, self.runs = 1.0, 2.0

    def add(self, cpu: float, logged: bool) -> None:
        cost = self.logged if logged else self.bare
        cost[0] += cpu
        cost[1] += 1

    def outcome(self, failed: bool) -> None:
        self.failed += float(failed)
        self.runs += 1.0

    def choose(self) -> str:
        if not (self.bare[1] and self.logged[1]):
            return "rerun"  # it measures both: a bare run, and a logged one per failure
        bare, logged = self.bare[0] / self.bare[1], self.logged[0] / self.logged[1]
        share = self.failed / self.runs
        return "delete" if logged < bare + share * logged else "rerun"


#: this process's costs per sweep (its mission text, seed and variations), for ``auto``
_COSTS: dict[int, LogCosts] = {}


def _costs(spec: SweepSpec) -> LogCosts:
    key = hash((spec.mission_text, spec.seed, tuple(spec.vary), spec.reality))
    return _COSTS.setdefault(key, LogCosts())


def log_name(index: int, seed: int) -> str:
    return f"logs/run-{index:06d}-seed{seed}.mcap"


def _reality(spec: SweepSpec, mission, plan: RunPlan):
    """The plant spec: ``--reality`` or the mission's, with the drawn plant fields."""
    from cubix_mission.mission.reality_schema import (
        FIELDS,
        Draw,
        RealitySpec,
        reality_from_argument,
    )

    base = mission.reality
    if spec.reality is not None:
        base = reality_from_argument(spec.reality, Path(spec.base_dir))
    drawn = {}
    for k in spec.keys:
        if k.field is not None:
            _, lo, hi, _ = FIELDS[k.field]
            drawn[k.field] = Draw(float(np.clip(plan.values[k.key], lo, hi)))
    if not drawn:
        return base
    base = base if base is not None else RealitySpec("ideal")
    return replace(base, overrides=tuple((dict(base.overrides) | drawn).items()))


def _plant_columns(world, mission) -> dict[str, Any]:
    """The true plant of the run (``plant.<field>``, per wire ``plant.<field>.<wire>``,
    per axis ``plant.com_offset.x``)."""
    plant = getattr(world, "plant", None)
    if plant is None:
        return {}
    out: dict[str, Any] = {}
    for name, value in plant.values.items():
        if name.startswith("_"):
            continue
        v = np.asarray(value, dtype=float)
        if v.ndim == 0:
            out[f"plant.{name}"] = float(v)
        elif name == "com_offset":
            out |= {f"plant.{name}.{a}": float(x) for a, x in zip("xyz", v, strict=True)}
        else:
            out |= {f"plant.{name}.{w.name}": float(v[w.winch]) for w in mission.wires}
    return out


def _simulate(spec: SweepSpec, mission, reality, plan: RunPlan, log: Path | None) -> dict:
    from cubix_mission.backends import backend_for_mission
    from cubix_mission.faults import parse_inject
    from cubix_mission.interfaces import TruthSource
    from cubix_mission.log import RunLogger, run_metadata
    from cubix_mission.mission.drones import create_drone_links
    from cubix_mission.mission.executor import Executor
    from cubix_mission.mission.telemetry import Telemetry
    from cubix_mission.sweep.metrics import RunMetrics

    wires = [w.name for w in mission.wires]
    drones = [d.name for d in mission.drones]
    faults = [*mission.faults, *(parse_inject(t, wires, drones) for t in plan.faults)]
    backend, world = backend_for_mission(mission, faults=faults, reality=reality)
    truth = world.truth if isinstance(world, TruthSource) else None
    metrics = RunMetrics(truth, {w.winch: w.name for w in mission.wires})
    logger = telemetry = None
    if log is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
        log.unlink(missing_ok=True)  # a run killed before its row was written
        metadata = run_metadata(
            mission_file=spec.mission_file,
            mission_text=mission.text,
            robot=mission.robot,
            environment=mission.environment,
            seed=mission.seed,
            command_line=["cubix-mission", "sweep", f"(run {plan.index})"],
            backend=mission.backend,
            mission_name=mission.name,
            sweep_run={"index": plan.index, "seed": plan.seed, "drawn": plan.values},
        )
        logger = RunLogger(log, metadata=metadata).open()
        telemetry = Telemetry.of_world(logger, mission, world)
    executor = Executor(
        mission,
        backend,
        world,
        site=world,
        telemetry=telemetry,
        drones=create_drone_links(mission, world),
        observer=metrics,
    )
    metrics.bind(executor.ctx)
    try:
        result = executor.run()
    finally:
        if logger is not None:
            logger.close()
    return {"result": result, "metrics": metrics.row(), "plant": _plant_columns(world, mission)}


def _outcome(result) -> dict[str, Any]:
    failed = next((s for s in result.steps if s.get("status") == "failed"), None)
    cause = next((f for f in result.faults if f.kind != "safe_stop"), None)
    outcome = result.outcome.value
    step = failed["name"] if failed is not None else None
    mode = None
    if outcome != "succeeded":
        mode = f"{step or 'run'}: {cause.kind if cause is not None else 'step failed'}"
    return {
        "outcome": outcome,
        "exit_code": EXIT_OF[outcome],
        "message": result.message,
        "failed_step": step,
        "fault_kind": cause.kind if cause is not None else None,
        "fault_time": float(cause.t) if cause is not None else math.nan,
        "failure_mode": mode,
        "duration": float(result.duration),
        "steps_succeeded": sum(s.get("status") == "succeeded" for s in result.steps),
    }


def _error_row(outcome: str, message: str) -> dict[str, Any]:
    return {
        "outcome": outcome,
        "exit_code": EXIT_OF[outcome],
        "message": message,
        "failed_step": None,
        "fault_kind": None,
        "fault_time": math.nan,
        "failure_mode": f"run: {outcome}",
        "duration": math.nan,
        "steps_succeeded": 0,
    }


def run_one(spec: SweepSpec, index: int, out_dir: Path, strategy: str = "auto") -> dict:
    """Run ``index`` of ``spec`` and return its table row (logs under ``out_dir``)."""
    if strategy not in LOG_STRATEGIES:
        raise ValueError(f"log strategy {strategy!r}: choose {', '.join(LOG_STRATEGIES)}")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    plan = spec.plan(index)
    row: dict[str, Any] = {"index": index, "seed": plan.seed, **plan.values}
    log_rel = log_name(index, plan.seed)
    log_path = Path(out_dir) / log_rel
    try:
        mission = replace(spec.mission(plan.values), seed=plan.seed)
        reality = _reality(spec, mission, plan)
        costs = _costs(spec)
        if strategy == "auto":
            strategy = costs.choose() if spec.keep_logs == "failed" else "rerun"
        logged = spec.keep_logs == "all" or (spec.keep_logs == "failed" and strategy == "delete")
        c0 = time.process_time()
        run = _simulate(spec, mission, reality, plan, log_path if logged else None)
        costs.add(time.process_time() - c0, logged)
        row |= _outcome(run["result"]) | run["metrics"] | run["plant"]
        costs.outcome(row["outcome"] != "succeeded")
        kept = logged
        if spec.keep_logs == "failed" and row["outcome"] != "succeeded":
            if logged:  # the log is of this very run
                row["log_matches"] = True
            elif strategy == "rerun":
                c0 = time.process_time()
                again = _outcome(_simulate(spec, mission, reality, plan, log_path)["result"])
                costs.add(time.process_time() - c0, True)
                row["log_matches"] = all(again[k] == row[k] for k in ("outcome", "message"))
                kept = True
        elif spec.keep_logs == "failed":
            log_path.unlink(missing_ok=True)
            kept = False
        row["log"] = log_rel if kept else None
    except MissionError as e:  # a drawn value the mission refuses
        row |= _error_row("invalid", str(e))
    except (SolverError, SafetyStop) as e:
        row |= _error_row("failed", str(e))
    except CubixError as e:
        row |= _error_row("invalid", str(e))
    except Exception as e:  # a bug: the row keeps the traceback's last lines
        tail = "".join(traceback.format_exception(e)[-3:])
        row |= _error_row("error", f"{type(e).__name__}: {e}\n{tail}")
    row["wall_time"] = time.perf_counter() - wall0
    row["cpu_time"] = time.process_time() - cpu0
    return row
