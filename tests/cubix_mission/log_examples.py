"""One valid example message per project topic, and run metadata, for the log tests."""

from __future__ import annotations

import numpy as np

from cubix_mission.environment import Environment, Tree
from cubix_mission.log import run_metadata
from cubix_mission.robot import load_robot

V3 = [0.1, -0.2, 0.3]
Q = [0.0, 0.0, 0.0, 1.0]
EXAMPLES = {
    "/sim/event": {
        "t": 0.25,
        "kind": "anchor_slip",
        "data": {"winch": 0, "slip_length": 0.012},
    },
    "/cubix/state": {
        "t": 0.0,
        "position": [0.0, 0.0, 0.5],
        "quat_xyzw": Q,
        "rpy": [0.0, 0.0, 0.0],
        "linear_velocity": V3,
        "angular_velocity": V3,
        "wire_lengths": [1.0] * 8,
        "wire_speeds": [0.01] * 8,
        "odometry_ok": True,
        "winch_currents": [0.4] * 8,
    },
    "/cubix/reference": {
        "t": 0.0,
        "position": V3,
        "rpy": V3,
        "quat_xyzw": Q,
        "linear_velocity": V3,
        "angular_velocity": V3,
        "linear_acceleration": V3,
        "angular_acceleration": V3,
        "step": "lift",
    },
    "/cubix/wrench": {
        "t": 0.0,
        **{k: [1.0, 2.0, -9.8, 0.1, 0.2, 0.3] for k in ("feedback", "gravity", "reference")},
        "achieved": [1.0, 2.0, -9.8, 0.1, 0.2, 0.3],
        "residual": [0.0] * 6,
    },
    "/cubix/tension": {
        "t": 0.0,
        "wires": ["w0", "w1"],
        "reference": [20.0, 30.0],
        "final": [20.0, 30.0],
        "min": [5.0, 5.0],
        "max": [180.0, 180.0],
        "saturated_low": [False, False],
        "saturated_high": [False, True],
        "status": "solved",
        "solve_time_us": 85.0,
    },
    "/cubix/current": {
        "t": 0.0,
        "winches": [0, 1],
        "current": [0.5, 0.7],
        "clamped": [False, False],
        "modes": ["CURRENT", "BRAKE"],
    },
    "/mission/step": {
        "t": 0.0,
        "index": 2,
        "name": "lift",
        "kind": "move",
        "status": "started",
        "message": "",
        "attempt": 1,
    },
    "/mission/fault": {
        "t": 0.0,
        "kind": "tension_saturated",
        "source": "controller",
        "severity": "warning",
        "message": "w1 at f_max",
        "data": {"wire": "w1", "tension_N": 180.0},
    },
    "/mission/command": {
        "t": 3.2,
        "command": "pause",
        "source": "mavlink",
        "accepted": True,
        "message": "paused lift",
        "step": "lift",
    },
    "/cubix/calibration": {
        "t": 12.5,
        "step": "calibrate",
        "status": "calibrated",
        "message": "1 anchors from 13 poses: largest correction 61.2 mm (w0)",
        "num_poses": 13,
        "wires": [
            {
                "name": "w0",
                "anchor": [0.52, 0.47, 0.03],
                "anchor_nominal": [0.5, 0.5, 0.0],
                "anchor_sigma": [0.001, 0.0012, 0.0011],
                "anchor_sigma_max": 0.0015,
                "offset": 0.0,
                "offset_estimated": False,
                "offset_sigma": 0.0,
                "residual_rms": 0.0001,
                "residual_max": 0.0003,
                "rank": 3,
            }
        ],
    },
    "/sim/truth": {
        "t": 0.0,
        "position": V3,
        "quat_xyzw": Q,
        "linear_velocity": V3,
        "angular_velocity": V3,
        "tensions": [10.0, 12.0],
        "unstretched_lengths": [1.0, 1.1],
        "anchors": [{"x": 1.0, "y": 1.0, "z": 1.0}, {"x": -1.0, "y": 1.0, "z": 1.0}],
        "exit_points": [{"x": 0.1, "y": 0.1, "z": 0.6}, {"x": -0.1, "y": 0.1, "z": 0.6}],
        "attached": [True, True],
        "broken": [False, False],
        "payloads": [{"name": "box", "position": V3, "quat_xyzw": Q, "attached": False}],
    },
    "/drone/d1/state": {
        "t": 0.0,
        "frame": "pillar/p1",
        "position": V3,
        "yaw": 0.2,
        "velocity": V3,
        "battery": 0.8,
        "flying": True,
    },
    "/drone/d1/command": {"t": 0.0, "velocity": V3, "yaw_rate": 0.1, "mode": "wrap"},
    "/drone/d1/tag": {
        "t": 0.0,
        "detections": [
            {
                "id": 3,
                "corners": [{"x": 10.0, "y": 20.0}] * 4,
                "pose": {"position": [0.0, 0.0, 1.2], "quat_xyzw": Q},
                "reprojection_error": 0.3,
            }
        ],
        "estimate": {"ok": True, "frame": "pillar/p1", "position": V3, "yaw": 0.1},
    },
}


def meta(**extra):
    env = Environment(trees=(Tree("oak", np.array([1.0, 2.0]), 0.2, 6.0),))
    return run_metadata(
        mission_file="missions/test.yaml",
        mission_text="name: test\nsteps: []\n",
        robot=load_robot(),
        environment=env,
        seed=42,
        command_line=["cubix-mission", "run", "missions/test.yaml"],
        **extra,
    )


def at(topic: str, t: float) -> dict:
    return {**EXAMPLES[topic], "t": t}
