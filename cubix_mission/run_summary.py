"""The start and end of a run on the console: its first line, the summary lines and
``run --json``'s ``run_finished`` event (docs/cli.md)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["started_line", "finished_event", "print_summary"]


def started_line(mission: str, steps: int, backend: str, seed: int, log) -> str:
    """The line ``run`` prints before the first step (``run --json``: ``run_started``)."""
    return f"running {mission} ({steps} steps) on {backend}, seed {seed}; log: {log}"


def finished_event(result, code: int, path: Path) -> dict:
    """The fields of the ``run_finished`` event (docs/cli.md)."""
    import numpy as np

    timing = np.asarray(result.control_step_us) if result.control_step_us else None
    rtf = result.duration / result.wall_time if result.wall_time > 0 else None
    return {
        "outcome": result.outcome.value,
        "message": result.message,
        "exit_code": code,
        "duration": result.duration,
        "wall_time": result.wall_time,
        "real_time_factor": rtf,
        "control_step_us": None
        if timing is None
        else {"median": float(np.median(timing)), "p99": float(np.percentile(timing, 99))},
        "steps": {
            status: sum(r["status"] == status for r in result.steps)
            for status in ("succeeded", "failed", "aborted")
        },
        "faults": len(result.faults),
        "drones": result.drones,
        "log": str(path),
    }


def print_summary(result, path: Path, stream) -> None:
    """Outcome, run and wall time, control-step timing, log path (the steps and faults
    were printed as they happened)."""
    import numpy as np

    timing = np.asarray(result.control_step_us) if result.control_step_us else np.zeros(1)
    rtf = result.duration / result.wall_time if result.wall_time > 0 else float("nan")
    print(f"{result.outcome.value}: {result.message}", file=stream)
    print(
        f"simulated {result.duration:.1f} s in {result.wall_time:.1f} s wall "
        f"({rtf:.1f}x real time); control step median {np.median(timing):.0f} us, "
        f"p99 {np.percentile(timing, 99):.0f} us",
        file=stream,
    )
    for name, m in result.drones.items():
        wraps = ", ".join(
            f"{w['wire']} round {w['pillar']} {w['winding_deg']:.0f} deg" for w in m["wraps"]
        )
        approach = m["closest_approach_m"]
        print(
            f"drone {name}: {m['tag_detections']} tag detections in {m['frames_with_tags']} of "
            f"{m['frames']} frames; closest to "
            + (f"{m['pillar']} {approach:.2f} m" if approach is not None else "a pillar: -")
            + (f"; wrapped {wraps}" if wraps else ""),
            file=stream,
        )
    print(f"log: {path}", file=stream, flush=True)
