"""Where a sweep's runs execute: this process (``--workers 1``) or Ray.

Ray (https://docs.ray.io) runs the runs as tasks, one CPU each: embedded by
default (a local Ray started for the sweep on all cores, or ``--workers K``
cores, and stopped at its end), or a running cluster with ``--address``
(``ray start --head`` on one machine, ``ray start --address=HEAD:PORT`` on the
others). The embedded Ray binds the loopback interface only: its node address is
127.0.0.1 and, through Ray's ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (the local-only
mode it uses on macOS and Windows), every Ray server listens on 127.0.0.1; no
dashboard. At most ``2 x workers`` tasks are in flight, rows are written by this
process as tasks finish, and Ctrl-C shuts Ray down (ending the tasks in flight):
finished rows stay.
"""

from __future__ import annotations

import os
import signal
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from cubix_mission.errors import CubixError
from cubix_mission.sweep.spec import SweepSpec
from cubix_mission.sweep.worker import run_one

__all__ = ["run_in_process", "run_on_ray", "STALL_TIMEOUT_S"]

#: a sweep with no run finishing for this long is given up [s]
STALL_TIMEOUT_S = 1800.0
#: how long one wait for a finished task lasts [s] (the loop's tick)
WAIT_S = 1.0
LOOPBACK = "127.0.0.1"


def run_in_process(
    spec: SweepSpec,
    out_dir: Path,
    indices: Iterable[int],
    on_row: Callable[[dict], None],
    strategy: str = "auto",
) -> None:
    """Run each index here, one after the other."""
    for index in indices:
        on_row(run_one(spec, index, out_dir, strategy))


def _remote_run(spec: SweepSpec, index: int, strategy: str) -> tuple[dict, bytes | None]:
    """A Ray task: the run in a scratch directory of the worker's node; the row and its
    kept log's bytes go back to the driver (a cluster's nodes share no disk)."""
    with tempfile.TemporaryDirectory(prefix="cubix-sweep-") as tmp:
        row = run_one(spec, index, Path(tmp), strategy)
        data = (Path(tmp) / row["log"]).read_bytes() if row.get("log") else None
    return row, data


def _init_ray(workers: int | None, address: str | None):
    if address is None:  # embedded: local-only mode (a cluster needs Ray's cluster mode)
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    previous = signal.getsignal(signal.SIGTERM)  # ray.init takes SIGTERM over: give it back
    kwargs = {"include_dashboard": False, "log_to_driver": False, "logging_level": "warning"}
    if address is None:
        ray.init(address="local", num_cpus=workers, _node_ip_address=LOOPBACK, **kwargs)
    else:
        ray.init(address=address, log_to_driver=False, logging_level="warning")
    signal.signal(signal.SIGTERM, previous)
    return ray


def run_on_ray(
    spec: SweepSpec,
    out_dir: Path,
    indices: Iterable[int],
    on_row: Callable[[dict], None],
    workers: int | None = None,
    address: str | None = None,
    strategy: str = "auto",
) -> None:
    """Run the indices as Ray tasks (see the module doc); rows reach ``on_row`` in the
    order they finish."""
    try:
        ray = _init_ray(workers, address)
    except Exception as e:  # Ray's own errors: connection, start-up
        raise CubixError(f"cannot start or reach Ray ({address or 'embedded'}): {e}") from e
    pending: list = []
    try:
        task = ray.remote(num_cpus=1)(_remote_run)
        spec_ref = ray.put(spec)
        window = 2 * max(1, workers or int(ray.cluster_resources().get("CPU", 1)))
        todo = list(indices)[::-1]
        last_progress = time.monotonic()
        while todo or pending:
            while todo and len(pending) < window:
                pending.append(task.remote(spec_ref, todo.pop(), strategy))
            ready, pending = ray.wait(pending, num_returns=1, timeout=WAIT_S)
            for ref in ready:
                row, data = ray.get(ref)
                if data is not None:
                    path = out_dir / row["log"]
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_bytes(data)
                on_row(row)
                last_progress = time.monotonic()
            if time.monotonic() - last_progress > STALL_TIMEOUT_S:
                raise CubixError(f"no run finished for {STALL_TIMEOUT_S:.0f} s; giving up")
    finally:
        # no ray.cancel of what is in flight: cancelling tasks that are finishing can
        # abort the driver inside Ray (seen with Ray 2.61); shutting down ends the job
        # and its workers (the embedded Ray stops altogether)
        ray.shutdown()
