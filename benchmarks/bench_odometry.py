"""Per-tick sensor and odometry path of the simulator backend (issue 12).

``SimRobot.read`` at 1 kHz with the world stepped between reads (a new camera
sample every 5th tick), ``SimRobot.command``, and the compiled pieces alone.
Before the compiled path (numpy sensors, filterpy filter, commit 64970e7):
read ~80 us mean, command ~15 us median on the reference machine.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.timing import row, time_calls
from cubix_mission.environment import Environment
from cubix_mission.interfaces import WinchCommand, WinchMode
from cubix_mission.robot import load_robot
from sim import SimRobot, SimWorld


def _world() -> SimWorld:
    robot = load_robot()
    world = SimWorld(robot, Environment(), seed=1, start_position=(0.0, 0.0, 0.5))
    return world


def run(quick: bool = False) -> list[dict]:
    n = 1000 if quick else 5000
    world = _world()
    backend = SimRobot(world)
    for _ in range(50):  # compile and warm up
        world.step()
        backend.read()
    reads = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        world.step()
        t0 = clock()
        backend.read()
        reads[i] = (clock() - t0) * 1e-3
    mean = {"name": "simrobot_read_mean", "value": float(np.mean(reads)), "unit": "us",
            "note": "mean over ticks, filter update every 5th"}  # fmt: skip
    cmd = WinchCommand(np.zeros(8), np.full(8, int(WinchMode.BRAKE)))
    command = time_calls(lambda i: backend.command(cmd), n)
    validate = time_calls(lambda i: backend._command_checked(cmd), n)
    odometry = world.odometry
    R, zero = np.eye(3), np.zeros(3)
    sample = time_calls(lambda i: odometry.sample(1.0 + i * 0.005, R, zero, zero, zero), n)
    filt = backend.filter
    s = odometry.latest_array.copy()

    def update(i: int) -> None:
        s[0] = 10.0 + i * 0.005
        filt.update_from_array(s)

    updates = time_calls(update, n)
    body = np.empty(23)
    estimates = time_calls(lambda i: filt.estimate_into(10.0 + i * 1e-3, body), n)
    currents = world.winches.currents
    current = time_calls(lambda i: world.current_sensor.measure(currents), n)
    encoders = time_calls(lambda i: world.encoder_readings(), n)
    return [
        row("simrobot_read", reads, "", "1 kHz, world stepped between reads"),
        mean,
        row("simrobot_command", command, "", "fast path; includes the winches' set_command"),
        row("simrobot_command_checked", validate, "", "general path with messages"),
        row("odometry_sensor_sample", sample, "", "njit kernel, block noise"),
        row("odometry_filter_update", updates, "", "njit closed-form Kalman"),
        row("odometry_filter_estimate", estimates, "", "njit prediction + quaternion"),
        row("current_sensor_measure", current, "", "8 winches"),
        row("encoder_readings", encoders, "", "8 winches"),
    ]
