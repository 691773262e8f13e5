"""Cost of run logging: one ``RunLogger.write`` of a ``/cubix/state`` message, the JSON
encoding alone, a dynamic ``/scene`` update, and a 1 kHz six-topic control-loop mix.

Run alone with ``python -m benchmarks.bench_log`` (``--quick`` for a short run).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cubix_mission.environment import Environment
from cubix_mission.log import RunLogger, encode_message, run_metadata
from cubix_mission.robot import load_robot
from cubix_mission.scene import WireView, scene_update
from cubix_mission.schemas import topics
from cubix_mission.schemas.encoding import encode_message_stdlib
from cubix_mission.spatial import matrix_from_rpy, transform_from


def _state(rng: np.random.Generator, t: float, as_numpy: bool) -> dict:
    def v(n):
        x = rng.normal(size=n)
        return x if as_numpy else x.tolist()

    return {
        "t": t,
        "position": v(3),
        "quat_xyzw": v(4),
        "rpy": v(3),
        "linear_velocity": v(3),
        "angular_velocity": v(3),
        "wire_lengths": v(8),
        "wire_speeds": v(8),
        "odometry_ok": True,
    }


def _time_us(fn, repeats: int) -> tuple[float, float]:
    samples = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter_ns()
        fn(i)
        samples[i] = time.perf_counter_ns() - start
    return float(np.median(samples)) * 1e-3, float(np.percentile(samples, 99)) * 1e-3


def _row(name: str, timing: tuple[float, float], goal: str = "", note: str = "") -> dict:
    return {"name": name, "median_us": timing[0], "p99_us": timing[1], "goal": goal, "note": note}


def _mix(directory: Path, seconds: float) -> list[dict]:
    """Six topics at 1 kHz of run time, written as fast as possible."""
    rng = np.random.default_rng(1)
    meta = run_metadata(mission_file="bench", mission_text="", robot={}, environment={}, seed=1)
    path = directory / "mix.mcap"
    vec6 = rng.normal(size=6).tolist()
    n = 8
    steps = int(seconds * 1000)
    start = time.perf_counter_ns()
    with RunLogger(path, metadata=meta) as log:
        for i in range(steps):
            t = i * 1e-3
            log.write(topics.STATE, t, _state(rng, t, as_numpy=False))
            log.write(topics.REFERENCE, t, {"t": t, "position": vec6[:3], "rpy": vec6[3:],
                      "quat_xyzw": [0, 0, 0, 1.0], "linear_velocity": vec6[:3],
                      "angular_velocity": vec6[3:], "linear_acceleration": vec6[:3],
                      "angular_acceleration": vec6[3:], "step": "move"})  # fmt: skip
            log.write(topics.WRENCH, t, {"t": t, "feedback": vec6, "gravity": vec6,
                      "reference": vec6, "achieved": vec6, "residual": vec6})  # fmt: skip
            f = (20.0 + rng.normal(size=n)).tolist()
            log.write(topics.TENSION, t, {"t": t, "wires": [f"w{k}" for k in range(n)],
                      "reference": f, "final": f, "min": [5.0] * n, "max": [180.0] * n,
                      "saturated_low": [False] * n, "saturated_high": [False] * n,
                      "status": "solved", "solve_time_us": 80.0})  # fmt: skip
            log.write(topics.CURRENT, t, {"t": t, "winches": list(range(n)), "current": f,
                      "clamped": [False] * n, "modes": ["CURRENT"] * n})  # fmt: skip
            log.write(topics.TRUTH, t, {"t": t, "position": vec6[:3], "quat_xyzw": [0, 0, 0, 1.0],
                      "linear_velocity": vec6[:3], "angular_velocity": vec6[3:], "tensions": f,
                      "unstretched_lengths": f, "anchors": [{"x": 1.0, "y": 1.0, "z": 2.0}] * n,
                      "exit_points": [{"x": 0.1, "y": 0.1, "z": 0.6}] * n,
                      "attached": [True] * n, "broken": [False] * n, "payloads": []})  # fmt: skip
    elapsed = (time.perf_counter_ns() - start) * 1e-9
    size = path.stat().st_size
    return [
        {
            "name": "log_mix_6_topics_1khz_wall_per_run_s",
            "value": elapsed / seconds,
            "unit": "s/s",
            "goal": "< 0.1 (logging uses under 10% of real time at 1 kHz)",
            "note": f"{steps * 6} messages incl. building the dicts, zstd chunks",
        },
        {
            "name": "log_mix_6_topics_1khz_file_rate",
            "value": size / seconds / 1e6,
            "unit": "MB per run second",
            "note": "zstd-compressed JSON",
        },
    ]


def run(quick: bool = False) -> list[dict]:
    repeats = 2000 if quick else 20000
    rng = np.random.default_rng(0)
    lists = _state(rng, 1.234, as_numpy=False)
    arrays = _state(rng, 1.234, as_numpy=True)
    rows = [
        _row(
            "log_encode_state_us",
            _time_us(lambda i: encode_message(lists), repeats),
            note="orjson path when installed",
        ),  # fmt: skip
        _row(
            "log_encode_state_numpy_us",
            _time_us(lambda i: encode_message(arrays), repeats),
            note="numpy arrays passed straight in",
        ),  # fmt: skip
        _row(
            "log_encode_state_stdlib_us",
            _time_us(lambda i: encode_message_stdlib(lists), repeats),
            note="standard-library json fallback",
        ),  # fmt: skip
    ]
    meta = run_metadata(mission_file="bench", mission_text="", robot={}, environment={}, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        with RunLogger(Path(tmp) / "state.mcap", metadata=meta) as log:
            timing = _time_us(lambda i: log.write(topics.STATE, i * 1e-3, lists), repeats)
        rows.append(_row("log_write_state_us", timing, goal="< 20 us median",
                         note="encode + MCAP write + flush policy"))  # fmt: skip
        with RunLogger(Path(tmp) / "tick.mcap", metadata=meta) as log:
            tick = [(topic, lists) for topic in (topics.STATE,) * 6]
            timing = _time_us(lambda i: log.write_many(i * 1e-3, tick), repeats // 6)
        rows.append(_row("log_write_many_6_state_us", timing,
                         note="six /cubix/state messages in one call"))  # fmt: skip
        rows += _mix(Path(tmp), 0.5 if quick else 3.0)

    robot = load_robot()
    T = transform_from(matrix_from_rpy(np.array([0.1, 0.0, 0.3])), np.array([0.0, 0.0, 0.6]))
    exits = (T[:3, :3] @ robot.exit_points_in_body.T).T + T[:3, 3]
    wires = [WireView(f"w{i}", exits[i], [1.0, 1.0, 2.0], 40.0, robot.f_max) for i in range(8)]
    env = Environment()

    def scene(i):
        msg = scene_update(i * 0.05, robot=robot, transform_body_to_world=T, wires=wires,
                           environment=env, payload_poses={}, include_static=False)  # fmt: skip
        encode_message(msg)

    rows.append(_row("log_scene_update_us", _time_us(scene, repeats // 10),
                     goal="< 1000 us (20 Hz uses < 2% of a core)",
                     note="build + encode, 8 wires, dynamic part only"))  # fmt: skip

    def scene_log(i):  # as the telemetry builds it: wires filled into JSON templates
        msg = scene_update(i * 0.05, robot=robot, transform_body_to_world=T, wires=wires,
                           environment=env, payload_poses={}, include_static=False,
                           encoded_wires=True)  # fmt: skip
        encode_message(msg)

    rows.append(_row("log_scene_update_encoded_us", _time_us(scene_log, repeats // 10),
                     note="the same bytes, the telemetry's path (encoded_wires)"))  # fmt: skip
    return rows


if __name__ == "__main__":
    for row in run(quick="--quick" in sys.argv):
        print(row)
