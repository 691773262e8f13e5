"""Log review on synthetic logs with known content: the JSON reports exactly what was logged."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from cubix_mission.cli import main
from cubix_mission.errors import ConfigError
from cubix_mission.log import RunLogger, run_metadata
from cubix_mission.review import ReviewSettings
from cubix_mission.review.intervals import flag_intervals, flagged_time, sample_spans

# one xdist worker runs the whole module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("review")

ROOT = Path(__file__).resolve().parents[2]
DT = 0.01  # logging period of the synthetic robot topics [s]
WIRES = ("a", "b", "c", "d")
WINCHES = (1, 3, 5, 7)  # wire -> winch, deliberately not the identity
MISSION_TEXT = """\
name: synthetic
description: "known content for the review tests"
wires:
  - {name: a, winch: 1, anchor_position: [1, 1, 1]}
  - {name: b, winch: 3, anchor_position: [-1, 1, 1]}
  - {name: c, winch: 5, anchor_position: [-1, -1, 1]}
  - {name: d, winch: 7, anchor_position: [1, -1, 1]}
steps:
  - attach_anchor: {name: tie, wires: all}
  - move: {name: move_a, to: {position: [0, 0, 0.5]}, duration: 2.0}
  - move: {name: traverse, to: {position: [0, 0.3, 0.5]}, duration: 2.0}
  - hold: {name: rest, duration: 1.0}
"""
PILLAR = {"name": "p1", "position": [2.0, 0.0], "size": [0.35, 0.7], "z_bottom": 0.0}
PILLAR |= {"z_top": 3.0, "tags": []}


def _meta(mission_text: str = MISSION_TEXT, **extra) -> dict:
    return run_metadata(
        mission_file="synthetic.yaml",
        mission_text=mission_text,
        robot={"name": "test"},
        environment={"pillars": [PILLAR]},
        seed=3,
        mission_name="synthetic",
        backend="sim",
        **extra,
    )


def _step(log, t, index, name, kind, status, message=""):
    msg = {"t": t, "index": index, "name": name, "kind": kind, "status": status}
    log.write("/mission/step", t, msg | {"message": message, "attempt": 1})


def _robot_topics(log, k: int) -> None:
    """Tick k (t = k DT): move_a tracks with x error 3 mm and z error 4 mm sin(2 pi t);
    b and c on f_max for t in [3.00, 3.50); a on f_min for [1.00, 1.20); a 5 N residual
    force for [3.10, 3.40)."""
    t = k * DT
    ref = np.array([0.0, 0.1 * t, 0.5])
    err = np.zeros(3)
    if 0.5 <= t < 2.5:  # move_a
        err = np.array([0.003, 0.0, 0.004 * np.sin(2.0 * np.pi * t)])
    pos = ref + err
    log.write(
        "/cubix/state",
        t,
        {
            "t": t,
            "position": pos,
            "quat_xyzw": [0.0, 0.0, 0.0, 1.0],
            "rpy": [0.0, 0.0, 0.0],
            "linear_velocity": [0.0, 0.1, 0.0],
            "angular_velocity": [0.0, 0.0, 0.0],
            "wire_lengths": [1.0] * 8,
            "wire_speeds": [0.0] * 8,
            "odometry_ok": True,
        },
    )
    zero = [0.0] * 3
    log.write(
        "/cubix/reference",
        t,
        {
            "t": t,
            "position": ref,
            "rpy": zero,
            "quat_xyzw": [0.0, 0.0, 0.0, 1.0],
            "linear_velocity": zero,
            "angular_velocity": zero,
            "linear_acceleration": zero,
            "angular_acceleration": zero,
            "step": "move_a" if t < 2.5 else "traverse",
        },
    )
    high = [False, 3.0 <= t + 1e-9 < 3.5, 3.0 <= t + 1e-9 < 3.5, False]
    low = [1.0 <= t + 1e-9 < 1.2, False, False, False]
    final = [5.0 if low[0] else 20.0, 180.0 if high[1] else 30.0, 180.0 if high[2] else 40.0, 50.0]
    log.write(
        "/cubix/tension",
        t,
        {
            "t": t,
            "wires": list(WIRES),
            "reference": final,
            "final": final,
            "min": [5.0] * 4,
            "max": [180.0] * 4,
            "saturated_low": low,
            "saturated_high": high,
            "status": "optimal",
            "solve_time_us": float(10 + k % 50),
        },
    )
    residual = [5.0 if 3.1 <= t + 1e-9 < 3.4 else 1e-4, 0.0, 0.0, 0.0, 0.0, 0.0]
    log.write(
        "/cubix/wrench",
        t,
        {
            "t": t,
            "feedback": [0.0] * 6,
            "gravity": [0.0] * 6,
            "reference": [0.0] * 6,
            "achieved": [0.0] * 6,
            "residual": residual,
        },
    )
    true = np.zeros(8)
    true[list(WINCHES)] = [11.0 + t, 12.0, 13.0, 14.0 - t]
    log.write(
        "/sim/truth",
        t,
        {
            "t": t,
            "position": pos + np.array([0.001, 0.0, 0.0]),
            "quat_xyzw": [0.0, 0.0, 0.0, 1.0],
            "linear_velocity": zero,
            "angular_velocity": zero,
            "tensions": true,
            "unstretched_lengths": [1.0] * 8,
            "anchors": [{"x": 0.0, "y": 0.0, "z": 1.0}] * 8,
            "exit_points": [{"x": 0.0, "y": 0.0, "z": 0.5}] * 8,
            "attached": [True] * 8,
            "broken": [False] * 8,
            "payloads": [],
        },
    )


def write_failed_run(path: Path, stop_at: int = 400) -> Path:
    """A pose-controlled run whose step 'traverse' fails at t = 3.5 s (abort, safe stop)."""
    with RunLogger(path, metadata=_meta()) as log:
        _step(log, 0.0, 0, "tie", "attach_anchor", "started")
        _step(log, 0.0, 0, "tie", "attach_anchor", "succeeded", "tied")
        _step(log, 0.5, 1, "move_a", "move", "started")
        for k in range(stop_at):
            t = k * DT
            if k == 250:
                _step(log, t, 1, "move_a", "move", "succeeded", "reached")
                _step(log, t, 2, "traverse", "move", "started")
            if k == 350:
                fault = {"t": t, "kind": "wrench_unreachable", "source": "tension"}
                fault |= {"severity": "error", "message": "residual 5.0 N", "data": {}}
                log.write("/mission/fault", t, fault)
                _step(log, t, 2, "traverse", "move", "failed", "wrench not realisable")
                safe = fault | {"kind": "safe_stop", "source": "executor"}
                log.write("/mission/fault", t, safe | {"message": "safe stop: traverse failed"})
            _robot_topics(log, k)
    return path


@pytest.fixture(scope="module")
def failed_run(tmp_path_factory) -> Path:
    return write_failed_run(tmp_path_factory.mktemp("review") / "failed.mcap")


def review_json(capsys, path: Path, *extra: str, stderr: list | None = None) -> dict:
    code = main(["review", str(path), "--json", *extra])
    captured = capsys.readouterr()
    assert code == 0
    if stderr is not None:
        stderr.append(captured.err)
    return json.loads(captured.out)  # stdout is one JSON document and nothing else


# -- intervals -------------------------------------------------------------------------------


def test_flag_intervals_spans_runs_and_merges_small_gaps():
    t = np.arange(10) * 0.1
    flags = np.array([0, 1, 1, 0, 1, 0, 0, 0, 1, 1], dtype=bool)
    runs = flag_intervals(t, flags)
    np.testing.assert_allclose(runs, [(0.1, 0.3, 2), (0.4, 0.5, 1), (0.8, 1.0, 2)], atol=1e-12)
    merged = flag_intervals(t, flags, merge_gap=0.1)
    np.testing.assert_allclose(merged, [(0.1, 0.5, 3), (0.8, 1.0, 2)], atol=1e-12)
    assert flagged_time(t, flags) == pytest.approx(0.5)
    assert flag_intervals(t, np.zeros(10, dtype=bool)) == []


def test_sample_spans_cap_logging_pauses():
    t = np.array([0.0, 0.01, 0.02, 5.0, 5.01])
    assert sample_spans(t) == pytest.approx([0.01, 0.01, 0.02, 0.01, 0.01], abs=1e-12)


def test_settings_reject_bad_thresholds():
    with pytest.raises(ConfigError, match="residual_force must be a number > 0"):
        ReviewSettings(residual_force=0.0)
    with pytest.raises(ConfigError, match="merge_gap must be >= 0 s"):
        ReviewSettings(merge_gap=-1.0)


# -- the document on a known run -------------------------------------------------------------


def test_review_reports_the_known_saturation_interval(capsys, failed_run):
    doc = review_json(capsys, failed_run)
    high = [s for s in doc["saturation"] if s["bound"] == "f_max"]
    assert [(s["wire"], s["samples"]) for s in high] == [("b", 50), ("c", 50)]
    for s in high:
        assert s["start"] == pytest.approx(3.0, abs=1e-6)
        assert s["end"] == pytest.approx(3.5, abs=1e-6)
    low = [s for s in doc["saturation"] if s["bound"] == "f_min"]
    assert [(s["wire"], s["samples"]) for s in low] == [("a", 20)]
    assert (low[0]["start"], low[0]["end"]) == pytest.approx((1.0, 1.2), abs=1e-6)
    per_wire = {w["wire"]: w for w in doc["tensions"]["per_wire"]}
    assert per_wire["b"]["time_on_f_max"] == pytest.approx(0.5, abs=1e-6)
    assert per_wire["a"]["time_on_f_min"] == pytest.approx(0.2, abs=1e-6)
    assert per_wire["b"]["final_max"] == 180.0
    assert per_wire["b"]["final_min"] == 30.0


def test_review_reports_the_known_unrealised_wrench(capsys, failed_run):
    un = review_json(capsys, failed_run)["unrealised_wrench"]
    (iv,) = un["intervals"]
    assert (iv["start"], iv["end"]) == pytest.approx((3.1, 3.4), abs=1e-6)
    assert iv["max_residual_force"] == pytest.approx(5.0)
    assert iv["wires_on_f_max"] == ["b", "c"]
    assert un["max_residual_force"] == pytest.approx(5.0)
    # a higher threshold makes the interval disappear
    assert (
        review_json(capsys, failed_run, "--residual-force", "6")["unrealised_wrench"]["intervals"]
        == []
    )


def test_review_reports_the_known_tracking_error(capsys, failed_run):
    doc = review_json(capsys, failed_run)
    steps = {s["name"]: s for s in doc["steps"]}
    tr = steps["move_a"]["tracking"]
    assert tr["samples"] == 200  # t = 0.50 ... 2.49 at 100 Hz
    assert tr["rms"]["x"] == pytest.approx(0.003, rel=1e-9)
    assert tr["max"]["x"] == pytest.approx(0.003, rel=1e-9)
    t = np.arange(50, 250) * DT  # two full periods of the 1 Hz sine
    assert tr["rms"]["z"] == pytest.approx(np.sqrt(np.mean((0.004 * np.sin(2 * np.pi * t)) ** 2)))
    assert tr["rms"]["z"] == pytest.approx(0.004 / np.sqrt(2.0), rel=1e-6)
    assert tr["max"]["z"] == pytest.approx(0.004, rel=1e-6)
    assert tr["rms"]["y"] == 0.0 and tr["max"]["yaw"] == 0.0
    assert tr["max_position_error"] == pytest.approx(np.hypot(0.003, 0.004), rel=1e-6)
    assert steps["traverse"]["tracking"]["max"]["x"] == pytest.approx(0.0, abs=1e-12)
    true = steps["move_a"]["tracking_truth"]  # truth is the estimate + 1 mm in x
    assert true["rms"]["x"] == pytest.approx(0.004, rel=1e-9)
    assert true["rms"]["z"] == pytest.approx(tr["rms"]["z"], rel=1e-9)
    assert steps["traverse"]["tracking_truth"]["max"]["x"] == pytest.approx(0.001, rel=1e-9)
    est = doc["estimate_error"]
    assert est["position_max"] == pytest.approx(0.001, rel=1e-6)


def test_review_reports_outcome_steps_faults_and_true_tensions(capsys, failed_run):
    doc = review_json(capsys, failed_run)
    assert doc["review_format_version"] == 1
    assert doc["outcome"] == "failed"
    assert "safe stop" in doc["outcome_message"]
    assert not doc["log"]["truncated"]
    assert [(s["name"], s["status"]) for s in doc["steps"]] == [
        ("tie", "succeeded"),
        ("move_a", "succeeded"),
        ("traverse", "failed"),
        ("rest", "not_run"),
    ]
    traverse = doc["steps"][2]
    assert (traverse["start"], traverse["duration"]) == pytest.approx((2.5, 1.0), abs=1e-6)
    assert [f["kind"] for f in doc["faults"]] == ["wrench_unreachable", "safe_stop"]
    per_wire = {w["wire"]: w for w in doc["tensions"]["per_wire"]}
    assert [per_wire[w]["winch"] for w in WIRES] == list(WINCHES)
    assert per_wire["a"]["true_min"] == pytest.approx(11.0)  # 11 + t, read at winch 1
    assert per_wire["a"]["true_max"] == pytest.approx(11.0 + 399 * DT)
    assert per_wire["d"]["true_min"] == pytest.approx(14.0 - 399 * DT)
    assert per_wire["b"]["slack_time"] == 0.0
    solve = doc["timing"]["solve_time_us"]
    values = 10.0 + np.arange(400) % 50
    assert solve["median"] == pytest.approx(np.median(values))
    assert solve["p99"] == pytest.approx(np.percentile(values, 99))
    assert doc["timing"]["control_step_us"] is None
    assert doc["mission"]["name"] == "synthetic" and doc["mission"]["seed"] == 3


def test_text_summary_names_the_failure_and_saturated_wires(capsys, failed_run):
    assert main(["review", str(failed_run)]) == 0
    out = capsys.readouterr().out
    assert "synthetic: FAILED" in out
    assert "traverse" in out and "wrench not realisable" in out
    assert "3.100 -    3.400 s (0.30 s): max 5.00 N" in out
    assert "wires on f_max: b, c" in out


# -- truncated logs --------------------------------------------------------------------------


def test_cut_log_is_reviewed_as_truncated(capsys, tmp_path, failed_run):
    data = failed_run.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    err: list[str] = []
    doc = review_json(capsys, cut, stderr=err)
    assert doc["log"]["truncated"] is True
    assert doc["outcome"] == "truncated"
    assert 0.0 < doc["log"]["last_time"] < 4.0
    assert "is truncated; recovered up to t=" in err[0]
    assert main(["review", str(cut)]) == 0
    assert "TRUNCATED" in capsys.readouterr().out


# -- bad input -------------------------------------------------------------------------------


def _other_tool_mcap(path: Path) -> Path:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="some-other-tool")
        w.finish()
    return path


def _newer_version_mcap(path: Path) -> Path:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="cubix-mission 9.0")
        w.add_metadata(
            "cubix_mission",
            {
                "mission_file": "m.yaml",
                "log_format_version": "99",
                "json_keys": '["log_format_version"]',
            },
        )
        w.finish()
    return path


def _damaged_message_mcap(path: Path) -> Path:
    with RunLogger(path, metadata=_meta()) as log:
        log.write("/cubix/state", 0.0, {"t": 0.0, "rpy": [0, 0, 0]})  # no position
    return path


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p, "not found"),
        (lambda p: (p.write_text("name: not a log\n"), p)[1], "is not an MCAP file"),
        (_other_tool_mcap, "not a cubix-mission log.*some-other-tool"),
        (_newer_version_mcap, "log format version 99, newer than"),
    ],
    ids=["missing", "not-mcap", "other-tool", "newer-version"],
)
def test_bad_input_exits_2_with_a_clear_message(capsys, tmp_path, make, message):
    path = make(tmp_path / "bad.mcap")
    assert main(["review", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("error: ")
    assert "Traceback" not in captured.err
    assert re.search(message, captured.err), captured.err


def test_message_breaking_its_schema_is_listed_and_exits_2(capsys, tmp_path):
    path = _damaged_message_mcap(tmp_path / "bad.mcap")
    assert main(["review", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["outcome"] == "invalid"
    (problem,) = doc["validation"]["problems"]
    assert problem == {
        "topic": "/cubix/state",
        "t": 0.0,
        "field": "position",
        "message": "required field is missing; breaks the log's schema "
        "cubix_mission.CubixState (and 6 more)",
    }
    assert captured.err.startswith(f"error: {path} is invalid: 1 problem(s)")
    assert main(["review", str(path), "--lenient"]) == 0
    assert "log INVALID, reviewed with --lenient: 1 problem(s)" in capsys.readouterr().out


def test_bad_threshold_option_exits_2(capsys, failed_run):
    assert main(["review", str(failed_run), "--merge-gap", "-1"]) == 2
    assert "merge_gap must be >= 0 s" in capsys.readouterr().err


# -- drones ----------------------------------------------------------------------------------

TURNS = 1.25  # the drone circles pillar p1 1.25 times between t = 1 s and t = 6 s
RADIUS = 0.6


def _drone_position(t: float) -> np.ndarray:
    theta = 2.0 * np.pi * TURNS * (t - 1.0) / 5.0
    return np.array([2.0 + RADIUS * np.cos(theta), RADIUS * np.sin(theta), 1.5])


def write_drone_run(path: Path) -> Path:
    """Drone d1 circles p1 (state in world, 20 Hz); tags (10 Hz) seen from t = 2.0 s except
    in [4.0, 4.8); the tag estimate is 10 mm off in x; truth in /sim/truth.drones."""
    text = "name: drone\nsteps:\n  - deploy_anchor: {name: wrap_p1, drone: d1}\n"
    with RunLogger(path, metadata=_meta(text)) as log:
        _step(log, 1.0, 0, "wrap_p1", "deploy_anchor", "started")
        for k in range(100):
            t = 1.0 + k / 20
            p = _drone_position(t)
            state = {"t": t, "frame": "world", "position": p, "yaw": 0.0, "velocity": [0.0] * 3}
            log.write("/drone/d1/state", t, state | {"battery": 0.9, "flying": True})
            log.write(
                "/drone/d1/command", t, {"t": t, "velocity": [0.3, 0.0, 0.0], "yaw_rate": 0.1}
            )
            truth = {"t": t, "position": [0.0, 0.0, 0.13], "quat_xyzw": [0, 0, 0, 1]}
            truth |= {"linear_velocity": [0.0] * 3, "angular_velocity": [0.0] * 3}
            truth |= {"tensions": [0.0] * 8, "unstretched_lengths": [1.0] * 8}
            truth |= {"anchors": [], "exit_points": [], "attached": [False] * 8}
            truth |= {"broken": [False] * 8, "payloads": []}
            log.write(
                "/sim/truth", t, truth | {"drones": [{"name": "d1", "position": p, "yaw": 0.0}]}
            )
            if k % 2 == 0:
                seen = t >= 2.0 - 1e-9 and not (4.0 - 1e-9 <= t < 4.8 - 1e-9)
                est = p - np.array([2.0, 0.0, 0.0]) + np.array([0.01, 0.0, 0.0])
                detections = [
                    {
                        "id": 3,
                        "corners": [{"x": 1.0, "y": 2.0}] * 4,
                        "pose": {"position": [0.0, 0.0, 1.0], "quat_xyzw": [0, 0, 0, 1]},
                    }
                ]
                estimate = {"ok": seen, "frame": "pillar/p1", "position": est, "yaw": 0.0}
                tag = {"t": t, "detections": detections if seen else [], "estimate": estimate}
                log.write("/drone/d1/tag", t, tag)
        _step(log, 6.0, 0, "wrap_p1", "deploy_anchor", "succeeded")
    return path


def test_drone_metrics_on_a_known_circle(capsys, tmp_path):
    doc = review_json(capsys, write_drone_run(tmp_path / "drone.mcap"))
    (d,) = doc["drones"]
    assert d["name"] == "d1" and d["pillar"] == "p1"
    swept = 2.0 * np.pi * TURNS * (99 / 20) / 5.0  # last state sample at t = 5.95 s
    assert d["winding_angle"] == pytest.approx(swept, rel=1e-9)
    # independent: distance to the closest point of the box (projection by clipping)
    times = 1.0 + np.arange(100) / 20
    points = np.array([_drone_position(t) for t in times])
    half = np.array([0.175, 0.35, 1.5])
    centre = np.array([2.0, 0.0, 1.5])
    closest = np.clip(points - centre, -half, half) + centre
    dist = np.linalg.norm(points - closest, axis=1)
    assert d["closest_approach"] == pytest.approx(dist.min(), rel=1e-9)
    at = np.argmin(np.abs(times - d["closest_approach_t"]))  # two symmetric corners tie
    assert dist[at] == pytest.approx(dist.min(), rel=1e-9)
    assert RADIUS - np.hypot(0.175, 0.35) <= d["closest_approach"] < RADIUS - 0.35  # near a corner
    tag = d["tag"]
    assert tag["first_detection_t"] == pytest.approx(2.0)
    assert tag["longest_without_tag"] == pytest.approx(1.0)  # from t = 1.0 to the first tag
    assert tag["time_without_tag"] == pytest.approx(1.0 + 0.9)  # plus 3.9 -> 4.8
    assert d["estimate_error"]["position_max"] == pytest.approx(0.01, rel=1e-6)
    assert d["estimate_error"]["position_rms"] == pytest.approx(0.01, rel=1e-6)
    (step,) = doc["steps"]
    assert step["drones"]["d1"]["winding_angle"] == pytest.approx(swept, rel=1e-9)
    assert main(["review", str(tmp_path / "drone.mcap")]) == 0
    assert "drone d1: pillar p1; winding" in capsys.readouterr().out
