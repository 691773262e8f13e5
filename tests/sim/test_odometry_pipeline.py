"""The backend's robot-side odometry pipeline (filter + latency prediction) sees the
body better than the raw tracking-camera samples do."""

import numpy as np

from cubix_mission.environment import Environment
from cubix_mission.robot import load_robot
from sim import SimRobot, SimWorld


def test_filtered_odometry_is_closer_to_truth_than_raw_samples():
    robot = load_robot()
    world = SimWorld(robot, Environment(), seed=4, start_position=(0.0, 0.0, 3.0))
    raw, filtered = SimRobot(world, filter_odometry=False), SimRobot(world)
    err_raw, err_filtered = [], []
    for k in range(1, 400):  # 0.4 s of free fall: the latency matters at ~4 m/s
        world.sleep_until(k * 1e-3)
        truth = np.asarray(world.truth()["position_in_world"])
        a, b = raw.read(), filtered.read()
        if k > 100:  # after the filter has converged
            err_raw.append(np.linalg.norm(a.position_in_world - truth))
            err_filtered.append(np.linalg.norm(b.position_in_world - truth))
    rms_raw = np.sqrt(np.mean(np.square(err_raw)))
    rms_filtered = np.sqrt(np.mean(np.square(err_filtered)))
    print(
        f"odometry error vs truth in free fall: raw {rms_raw * 1000:.2f} mm, "
        f"filtered and predicted {rms_filtered * 1000:.2f} mm"
    )
    assert rms_filtered < 0.5 * rms_raw
