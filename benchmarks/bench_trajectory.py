"""Timing of the 1 kHz reference sampling and of the 200 Hz odometry filter.

``run(quick)`` returns one dict per measurement (benchmark protocol of the
project): ``name``, ``median_us``, ``p99_us``, ``goal``, ``note``.
Run alone with ``python -m benchmarks.bench_trajectory``.
"""

from __future__ import annotations

import numpy as np

from cubix_mission.odometry import OdometryFilter, OdometrySample
from cubix_mission.robot import load_robot
from cubix_mission.spatial import exp_so3, matrix_from_rpy, transform_from
from cubix_mission.trajectory import Pose, Trajectory, check_wire_speeds


def _time_us(fn, repeats: int) -> tuple[float, float]:
    """Median and 99th percentile of ``fn()`` wall time [us] (perf_counter_ns)."""
    import time

    for _ in range(min(100, repeats)):  # warm-up
        fn()
    samples = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter_ns()
        fn()
        samples[i] = time.perf_counter_ns() - start
    return float(np.median(samples)) / 1e3, float(np.percentile(samples, 99)) / 1e3


def _trajectory() -> Trajectory:
    return Trajectory.through(
        [
            Pose.from_rpy([0.0, 0.0, 0.45], [0.0, 0.0, 0.0]),
            Pose.from_rpy([0.1, -0.05, 0.55], [0.05, 0.0, 0.3]),
            Pose.from_rpy([0.05, 0.1, 0.6], [0.0, 0.1, -0.2]),
        ],
        3.0,
    )


def run(quick: bool = False) -> list[dict]:
    repeats = 2_000 if quick else 20_000
    results = []

    trajectory = _trajectory()
    rng = np.random.default_rng(0)
    times = iter(rng.uniform(0.0, trajectory.duration, 2 * repeats + 200))
    median, p99 = _time_us(lambda: trajectory.sample(next(times)), repeats)
    results.append(
        {
            "name": "trajectory_sample_us",
            "median_us": median,
            "p99_us": p99,
            "goal": "< 50 us (5 % of the 1 kHz control period)",
            "note": "Trajectory.sample on a 2-segment 6-DoF spline",
        }
    )

    robot = load_robot("cubix")
    exits = robot.exit_points_in_body
    anchors = np.array(
        [[0.5 * np.sign(x), 0.5 * np.sign(y), 1.0 if z > 0 else 0.0] for x, y, z in exits]
    )
    median, p99 = _time_us(
        lambda: check_wire_speeds(trajectory, exits, anchors), 5 if quick else 30
    )
    results.append(
        {
            "name": "check_wire_speeds_us",
            "median_us": median,
            "p99_us": p99,
            "goal": "< 100 ms (once per move, at planning time)",
            "note": "8 wires, 200 samples + golden-section refinement",
        }
    )

    camera_to_body = transform_from(matrix_from_rpy([0.0, 0.0, 0.0]), [0.0, 0.0, 0.14])
    odometry = OdometryFilter(camera_to_body)
    state = {"k": 0}

    def update() -> None:
        k = state["k"] = state["k"] + 1
        t = k / 200.0
        T = transform_from(exp_so3([0.0, 0.0, 0.3 * t]), [0.1 * t, 0.0, 0.5])
        odometry.update(OdometrySample(t, T, [0.1, 0.0, 0.0], [0.0, 0.0, 0.3]))

    n = repeats // 4
    median, p99 = _time_us(update, n)
    results.append(
        {
            "name": "odometry_filter_update_us",
            "median_us": median,
            "p99_us": p99,
            "goal": "< 500 us (10 % of the 200 Hz sample period)",
            "note": "OdometryFilter.update incl. sample construction and body_from_camera",
        }
    )
    median, p99 = _time_us(lambda: odometry.estimate(state["k"] / 200.0 + 0.003), repeats)
    results.append(
        {
            "name": "odometry_filter_estimate_us",
            "median_us": median,
            "p99_us": p99,
            "goal": "< 50 us (called every 1 kHz tick)",
            "note": "OdometryFilter.estimate with 3 ms forward prediction",
        }
    )
    return results


if __name__ == "__main__":
    for row in run(quick=False):
        print(row)
