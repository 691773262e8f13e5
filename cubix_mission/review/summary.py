"""The review of one run as a plain, JSON-ready dict (the ``--json`` document).

:func:`summarize` computes every number of the summary from the raw topics of
:class:`~cubix_mission.review.data.RunData`; the terminal report and the JSON
output are both printed from its result, so they always agree. The document's
fields are the contract of ``docs/reviewing-runs.md`` (``review_format_version``).

Tracking error is the controller's view: the pose estimate ``/cubix/state``
against the reference ``/cubix/reference`` at the same tick; per axis
``e = q - q_ref`` (roll, pitch and yaw differences wrapped to ``(-pi, pi]``).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from typing import Any

import numpy as np

from cubix_mission.errors import ConfigError
from cubix_mission.review.data import RunData, Series
from cubix_mission.review.drones import drone_summary, pillars_of
from cubix_mission.review.summary_wires import (
    calibration_summary,
    saturation_intervals,
    tension_summary,
    unrealised_wrench,
)
from cubix_mission.review.summary_wires import finite_or_none as _f

__all__ = [
    "REVIEW_FORMAT_VERSION",
    "AXES",
    "ReviewSettings",
    "summarize",
    "invalid_document",
    "step_records",
]

#: Version of the JSON document; bumped when a field changes meaning or disappears.
REVIEW_FORMAT_VERSION = 1
#: Pose axes of the tracking statistics: metres, then radians.
AXES = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class ReviewSettings:
    """Thresholds of the review.

    Attributes:
        residual_force: residual force norm above which the reference wrench counts
            as not realised [N] (the executor's safety monitor uses 2 N).
        residual_torque: residual torque norm above which it counts as not realised [N m].
        merge_gap: intervals closer than this are reported as one [s].
        tag_gap: a drone without a tag detection for longer than this counts as
            "without tag" for the whole gap [s].
        slack_tension: an attached wire whose true tension falls below this after it
            was taut counts as slack [N].
    """

    residual_force: float = 2.0
    residual_torque: float = 0.25
    merge_gap: float = 0.1
    tag_gap: float = 0.5
    slack_tension: float = 0.5

    def __post_init__(self) -> None:
        for name in ("residual_force", "residual_torque", "tag_gap", "slack_tension"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ConfigError(f"review setting {name} must be a number > 0, got {value!r}")
        if not (np.isfinite(self.merge_gap) and self.merge_gap >= 0.0):
            raise ConfigError(f"review setting merge_gap must be >= 0 s, got {self.merge_gap!r}")


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def _rotation_angle(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation between unit quaternions (rows), 2 acos(|q_a . q_b|)."""
    dot = np.abs(np.sum(q_a * q_b, axis=1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def _match(a: Series, t: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Indices into ``a`` of the samples at times ``t`` (within ``tol``) and the mask of hits."""
    if len(a) == 0 or len(t) == 0:
        return np.zeros(len(t), dtype=int), np.zeros(len(t), dtype=bool)
    idx = np.clip(np.searchsorted(a.t, t - tol), 0, len(a) - 1)
    return idx, np.abs(a.t[idx] - t) <= tol


# -- steps and outcome -----------------------------------------------------------------------


def _planned_steps(mission: dict[str, Any] | None) -> list[tuple[str, str]] | None:
    """(name, kind) of the mission's top-level steps, None if unknown or nested."""
    try:
        steps = (mission or {}).get("steps") or []
        out = []
        for index, item in enumerate(steps):
            ((kind, body),) = item.items()
            if kind == "parallel":
                return None  # nested steps are flattened; the indices are the executor's
            out.append((str((body or {}).get("name", f"{kind}_{index}")), str(kind)))
        return out
    except Exception:
        return None


def step_records(run: RunData) -> list[dict[str, Any]]:
    """One record per step attempt from the ``/mission/step`` events (see the docs)."""
    last = run.reader.last_time or 0.0
    records: list[dict[str, Any]] = []
    running: dict[tuple[int, int], dict[str, Any]] = {}
    for t, m in run.steps:
        key = (int(m["index"]), int(m.get("attempt", 1)))
        status = m["status"]
        if status == "retrying" or "parent" in m:  # nested steps: their group is the record
            continue
        if status == "started" or key not in running:
            rec = {
                "index": key[0],
                "name": m["name"],
                "kind": m["kind"],
                "attempt": key[1],
                "status": "running",
                "start": t,
                "end": None,
                "duration": None,
                "message": "",
            }
            records.append(rec)
            running[key] = rec
            if status == "started":
                continue
        rec = running.pop(key)
        rec.update(status=status, end=t, duration=t - rec["start"], message=m.get("message", ""))
    for rec in running.values():  # still running when the log ends
        rec.update(end=last, duration=last - rec["start"])
    planned = _planned_steps(run.mission)
    if planned is not None:
        seen = {r["index"] for r in records}
        for index, (name, kind) in enumerate(planned):
            if index not in seen:
                records.append(
                    {
                        "index": index,
                        "name": name,
                        "kind": kind,
                        "attempt": 0,
                        "status": "not_run",
                        "start": None,
                        "end": None,
                        "duration": None,
                        "message": "",
                    }
                )
    return records


def _outcome(run: RunData, records: list[dict[str, Any]]) -> tuple[str, str]:
    reader = run.reader
    unfinished = [r for r in records if r["status"] == "running"]
    if reader.truncated:
        where = f" during step {unfinished[-1]['name']}" if unfinished else ""
        return "truncated", (
            f"the log ends at t={reader.last_time or 0.0:.3f} s{where}: the run was killed or "
            "crashed; everything up to then was recovered"
        )
    safe_stops = [m for _, m in run.faults if m.get("kind") == "safe_stop"]
    if safe_stops:
        last = safe_stops[-1]
        kind = "stopped" if last.get("severity") == "warning" else "failed"
        return kind, str(last.get("message", ""))
    if unfinished or any(r["status"] == "aborted" for r in records):
        return "stopped", "the run ended before its steps finished"
    failed = [r["name"] for r in records if r["status"] == "failed"]
    if failed:
        return "succeeded", f"required steps succeeded; failures allowed to continue: {failed}"
    return "succeeded", "all steps succeeded"


# -- tracking --------------------------------------------------------------------------------


def _tracking(
    run: RunData, t0: float, t1: float, source: str = "estimate"
) -> dict[str, Any] | None:
    """Tracking statistics of the pose-control ticks in ``[t0, t1)``, None if there are none.

    Args:
        source: ``"estimate"`` (``/cubix/state``, what the controller saw) or ``"truth"``
            (``/sim/truth``, where the body really was).
    """
    ref = run.reference
    pose = run.state if source == "estimate" else run.truth
    mask = ref.window(t0, t1)
    idx, hit = _match(pose, ref.t[mask])
    if not hit.any():
        return None
    sel = np.nonzero(mask)[0][hit]
    k = idx[hit]
    e_pos = pose["position"][k] - ref["position"][sel]
    e_rot = _wrap(pose["rpy"][k] - ref["rpy"][sel])
    err = np.hstack([e_pos, e_rot])
    rms = np.sqrt(np.nanmean(err**2, axis=0))
    peak = np.nanmax(np.abs(err), axis=0)
    pos_norm = np.linalg.norm(e_pos, axis=1)
    rot = _rotation_angle(pose["quat_xyzw"][k], ref["quat_xyzw"][sel])
    worst = int(np.nanargmax(pos_norm)) if np.isfinite(pos_norm).any() else 0
    return {
        "samples": int(len(k)),
        "rms": {a: _f(v) for a, v in zip(AXES, rms, strict=True)},
        "max": {a: _f(v) for a, v in zip(AXES, peak, strict=True)},
        "max_position_error": _f(pos_norm[worst]),
        "max_position_error_t": _f(ref.t[sel][worst]),
        "max_rotation_error": _f(np.nanmax(rot)),
    }


def _estimate_error(run: RunData) -> dict[str, Any] | None:
    """Pose estimate against simulator truth at the same ticks, None without truth."""
    idx, hit = _match(run.truth, run.state.t)
    if not hit.any():
        return None
    k = idx[hit]
    e = np.linalg.norm(run.state["position"][hit] - run.truth["position"][k], axis=1)
    rot = _rotation_angle(run.state["quat_xyzw"][hit], run.truth["quat_xyzw"][k])
    return {
        "samples": int(hit.sum()),
        "position_rms": _f(np.sqrt(np.nanmean(e**2))),
        "position_max": _f(np.nanmax(e)),
        "rotation_max": _f(np.nanmax(rot)),
    }


# -- tensions and wrench ---------------------------------------------------------------------


# -- timing ----------------------------------------------------------------------------------


def _timing(run: RunData) -> dict[str, Any]:
    ten = run.tension
    solved = np.array([s != "direct" for s in ten["status"]], dtype=bool) if len(ten) else []
    solve = ten["solve_time_us"][solved] if len(ten) else np.zeros(0)
    out: dict[str, Any] = {
        "control_step_us": None,  # from /cubix/current.control_step_us (logged rate)
        "solve_time_us": None,
        "wall_time": None,
        "real_time_factor": None,
    }
    steps = run.control_step_us
    if len(steps):
        out["control_step_us"] = {
            "samples": int(len(steps)),
            "median": _f(np.median(steps)),
            "p99": _f(np.percentile(steps, 99)),
            "max": _f(np.max(steps)),
        }
    if len(solve):
        out["solve_time_us"] = {
            "samples": int(len(solve)),
            "median": _f(np.median(solve)),
            "p99": _f(np.percentile(solve, 99)),
            "max": _f(np.max(solve)),
        }
    try:  # end of the run ~ the file's last write (approximate: a copy changes it)
        start = _dt.datetime.fromisoformat(str(run.metadata["start_wall_time"])).timestamp()
        wall = run.path.stat().st_mtime - start
    except (KeyError, ValueError, OSError):
        wall = float("nan")
    last = run.reader.last_time
    if np.isfinite(wall) and wall > 0.0 and last:
        out["wall_time"] = wall
        out["real_time_factor"] = last / wall
    return out


# -- the document ----------------------------------------------------------------------------


def _header(run: RunData) -> dict[str, Any]:
    """The fields every review document has: version, log, mission and validation."""
    meta, reader = run.metadata, run.reader
    return {
        "review_format_version": REVIEW_FORMAT_VERSION,
        "log": {
            "path": str(run.path),
            "truncated": reader.truncated,
            "last_time": reader.last_time,
            "recovery_note": reader.recovery_note,
            "log_format_version": meta.get("log_format_version"),
            "message_counts": dict(sorted(reader.message_counts().items())),
        },
        "mission": {
            "name": meta.get("mission_name") or "",
            "description": str((run.mission or {}).get("description", "")),
            "file": meta.get("mission_file"),
            "backend": meta.get("backend"),
            "seed": meta.get("seed"),
            "reality": _plant(meta.get("reality")),
            "software_version": meta.get("software_version"),
            "start_wall_time": meta.get("start_wall_time"),
        },
        "validation": run.validation.to_dict(),
    }


def _plant(record) -> str | None:
    """The simulated plant the metadata names (``nominal``, ``ideal (+2 fields)``, or
    None: not recorded, a log from before ``run`` wrote it, or a backend that is its
    own plant)."""
    if not isinstance(record, dict) or not isinstance(record.get("preset"), str):
        return None
    overrides = record.get("overrides")
    n = len(overrides) if isinstance(overrides, dict) else 0
    return record["preset"] + (f" (+{n} field{'s' if n != 1 else ''})" if n else "")


def invalid_document(run: RunData) -> dict[str, Any]:
    """The document of a log that breaks its schemas, reviewed without ``--lenient``.

    It has the header fields only (version, log, mission, validation) and the
    outcome ``invalid``: nothing in an invalid log is trusted.
    """
    v = run.validation
    first = v.problems[0] if v.problems else None
    return {
        **_header(run),
        "outcome": "invalid",
        "outcome_message": (
            f"{v.count} problem(s): the log breaks its schemas (first: {first}); "
            "not reviewed (--lenient reviews the messages that validate)"
        ),
    }


def summarize(run: RunData, settings: ReviewSettings | None = None) -> dict[str, Any]:
    """The review document of one run (fields documented in ``docs/reviewing-runs.md``)."""
    settings = settings or ReviewSettings()
    meta = run.metadata
    records = step_records(run)
    outcome, message = _outcome(run, records)
    pillars = pillars_of(meta.get("environment") or {})
    for rec in records:
        if rec["start"] is None:
            rec["tracking"] = rec["tracking_truth"] = None
            continue
        rec["tracking"] = _tracking(run, rec["start"], rec["end"])
        rec["tracking_truth"] = _tracking(run, rec["start"], rec["end"], "truth")
        if rec["kind"] == "deploy_anchor":
            rec["drones"] = {
                name: drone_summary(
                    d, pillars, run.truth, rec["start"], rec["end"], settings.tag_gap
                )
                for name, d in run.drones.items()
                if d.state.window(rec["start"], rec["end"]).any()
            }
    last = run.reader.last_time
    return {
        **_header(run),
        "outcome": outcome,
        "outcome_message": message,
        "duration": last,
        "steps": sorted(records, key=lambda r: (r["index"], r["attempt"])),
        "faults": [
            {
                "t": t,
                "kind": m.get("kind"),
                "source": m.get("source"),
                "severity": m.get("severity"),
                "message": m.get("message"),
                "data": m.get("data") or {},
            }
            for t, m in run.faults
        ],
        "tracking": _tracking(run, -np.inf, np.inf),
        "tracking_truth": _tracking(run, -np.inf, np.inf, "truth"),
        "estimate_error": _estimate_error(run),
        "calibration": calibration_summary(run),
        "tensions": tension_summary(run, settings),
        "saturation": saturation_intervals(run, settings) if len(run.tension) else [],
        "unrealised_wrench": unrealised_wrench(run, settings),
        "drones": [
            drone_summary(d, pillars, run.truth, -np.inf, np.inf, settings.tag_gap)
            for d in run.drones.values()
        ],
        "timing": _timing(run),
        "settings": {
            "residual_force": settings.residual_force,
            "residual_torque": settings.residual_torque,
            "merge_gap": settings.merge_gap,
            "tag_gap": settings.tag_gap,
            "slack_tension": settings.slack_tension,
        },
    }
