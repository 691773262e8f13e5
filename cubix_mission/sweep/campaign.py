"""A sweep from start to end: settings saved, missing runs run, rows written as they
finish, the merged table written (:func:`run_sweep`)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import pyarrow.compute as pc

from cubix_mission.sweep.progress import SweepProgress
from cubix_mission.sweep.runners import run_in_process, run_on_ray
from cubix_mission.sweep.spec import SweepSpec
from cubix_mission.sweep.table import done_indices, read_table, write_merged, write_row

__all__ = ["SweepOutcome", "run_sweep"]


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep did: rows in the table, how many ran now, succeeded, wall time [s]."""

    rows: int
    ran: int
    succeeded: int
    wall_time: float
    results: Path


def run_sweep(
    spec: SweepSpec,
    out_dir: Path,
    *,
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    csv: bool = False,
    strategy: str = "auto",
    stream=None,
) -> SweepOutcome:
    """Run the runs of ``spec`` that ``out_dir`` has no row for (all, for a new sweep).

    ``workers`` 1 runs here without Ray; else Ray (embedded on ``workers`` cores, all by
    default, or the cluster at ``address``). A KeyboardInterrupt propagates after the
    finished rows are written and Ray is shut down.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    spec.save(out_dir)
    done = done_indices(out_dir)
    todo = [i for i in range(spec.runs) if i not in done]
    succeeded = 0
    if done:
        table = read_table(out_dir)
        succeeded = int(pc.sum(pc.equal(table["outcome"], "succeeded")).as_py() or 0)
    bar = SweepProgress(spec.runs, len(done), succeeded, stream=stream, enabled=progress)
    t0 = time.perf_counter()

    def on_row(row: dict) -> None:
        write_row(out_dir, row)
        bar.update(row)

    try:
        if not todo:
            pass
        elif workers == 1 and address is None:
            run_in_process(spec, out_dir, todo, on_row, strategy)
        else:
            run_on_ray(spec, out_dir, todo, on_row, workers, address, strategy)
    finally:
        bar.close()
        if done_indices(out_dir):
            write_merged(out_dir, csv=csv)
    return SweepOutcome(
        rows=bar.done,
        ran=bar.done - len(done),
        succeeded=bar.succeeded,
        wall_time=time.perf_counter() - t0,
        results=out_dir / "results.parquet",
    )
