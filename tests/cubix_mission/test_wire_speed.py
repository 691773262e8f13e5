"""Tests of the winch speed check against brute-force wire-length differences."""

from __future__ import annotations

import numpy as np
import pytest

from cubix_mission.kinematics import wire_lengths
from cubix_mission.robot import load_robot
from cubix_mission.trajectory import Pose, Trajectory, check_wire_speeds

ROBOT = load_robot("cubix")
EXITS = ROBOT.exit_points_in_body
# 1 m cube frame, each exit point tied to the frame corner on its side.
ANCHORS = np.array(
    [[0.5 * np.sign(x), 0.5 * np.sign(y), 1.0 if z > 0 else 0.0] for x, y, z in EXITS]
)


def brute_force(trajectory: Trajectory, n: int = 4001, h: float = 1e-6):
    """Times, |dl/dt| and |d2l/dt2| from central differences of wire lengths.

    Independent of ``W``: only :func:`wire_lengths` of sampled poses.
    """
    knots = np.asarray(trajectory.knot_times[1:-1])
    times = np.sort(
        np.concatenate(
            [
                np.linspace(trajectory.start_time + h, trajectory.end_time - h, n),
                knots - 1.5 * h,  # the acceleration jumps at a knot: stencils on one side
                knots + 1.5 * h,
            ]
        )
    )

    def lengths(t):
        return wire_lengths(trajectory.sample(t).transform, EXITS, ANCHORS)

    speeds, accelerations = [], []
    for t in times:
        minus, mid, plus = lengths(t - h), lengths(t), lengths(t + h)
        speeds.append((plus - minus) / (2 * h))
        accelerations.append((plus - 2 * mid + minus) / h**2)
    return times, np.abs(np.array(speeds)), np.abs(np.array(accelerations))


def move(duration: float) -> Trajectory:
    return Trajectory.through(
        [
            Pose.from_rpy([0.0, 0.0, 0.45], [0.0, 0.0, 0.0]),
            Pose.from_rpy([0.1, -0.05, 0.55], [0.05, 0.0, 0.3]),
            Pose.from_rpy([0.05, 0.1, 0.6], [0.0, 0.1, -0.2]),
        ],
        duration,
        start_time=3.0,
    )


def test_peaks_match_brute_force_differences():
    trajectory = move(2.0)
    check = check_wire_speeds(trajectory, EXITS, ANCHORS, max_speed=1.0)
    times, speeds, _ = brute_force(trajectory)
    np.testing.assert_allclose(check.peak_speeds, speeds.max(axis=0), rtol=1e-5)
    np.testing.assert_allclose(check.peak_times, times[np.argmax(speeds, axis=0)], atol=2e-3)
    assert check.worst_wire == int(np.argmax(speeds.max(axis=0)))
    assert check.peak_speed == pytest.approx(speeds.max(), rel=1e-5)
    assert check.feasible and check.exceeding == () and check.first_violation_time is None


def test_too_fast_move_is_flagged_with_wire_and_time():
    trajectory = move(0.6)
    check = check_wire_speeds(trajectory, EXITS, ANCHORS)  # paper limit 0.242 m/s
    times, speeds, _ = brute_force(trajectory)
    over = speeds > 0.242
    assert not check.feasible
    assert check.exceeding == tuple(np.flatnonzero(over.any(axis=0)))
    first = times[np.flatnonzero(over.any(axis=1))[0]]
    assert check.first_violation_time == pytest.approx(first, abs=trajectory.duration / 199)


def test_shortest_feasible_duration_brings_the_peak_to_the_limit():
    trajectory = move(0.6)
    check = check_wire_speeds(trajectory, EXITS, ANCHORS, max_speed=0.242)
    assert check.shortest_feasible_duration > trajectory.duration
    factor = check.shortest_feasible_duration / trajectory.duration
    recheck = check_wire_speeds(trajectory.time_scaled(factor), EXITS, ANCHORS, max_speed=0.242)
    assert recheck.feasible
    assert recheck.peak_speed == pytest.approx(0.242, rel=1e-6)
    _, speeds, _ = brute_force(trajectory.time_scaled(factor))
    assert speeds.max() <= 0.242 * (1 + 1e-5)
    faster = check_wire_speeds(trajectory.time_scaled(0.98 * factor), EXITS, ANCHORS)
    assert not faster.feasible


def test_acceleration_limit():
    trajectory = move(1.5)
    check = check_wire_speeds(trajectory, EXITS, ANCHORS, max_speed=10.0, max_acceleration=0.05)
    _, _, accelerations = brute_force(trajectory, n=1001, h=1e-4)
    np.testing.assert_allclose(check.peak_accelerations, accelerations.max(axis=0), rtol=2e-3)
    assert not check.feasible and check.max_acceleration == 0.05
    factor = check.shortest_feasible_duration / trajectory.duration
    assert factor == pytest.approx(np.sqrt(check.peak_accelerations.max() / 0.05))
    recheck = check_wire_speeds(
        trajectory.time_scaled(factor), EXITS, ANCHORS, max_speed=10.0, max_acceleration=0.05
    )
    assert recheck.peak_accelerations.max() == pytest.approx(0.05, rel=1e-9)


def test_check_rejects_bad_limits():
    trajectory = move(1.0)
    with pytest.raises(ValueError, match="max_speed must be finite and > 0 m/s, got 0.0"):
        check_wire_speeds(trajectory, EXITS, ANCHORS, max_speed=0.0)
    with pytest.raises(ValueError, match="max_acceleration must be > 0 m/s"):
        check_wire_speeds(trajectory, EXITS, ANCHORS, max_acceleration=-1.0)
    with pytest.raises(ValueError, match="samples must be >= 2, got 1"):
        check_wire_speeds(trajectory, EXITS, ANCHORS, samples=1)
    with pytest.raises(ValueError, match="one anchor per exit point"):
        check_wire_speeds(trajectory, EXITS, ANCHORS[:4])
