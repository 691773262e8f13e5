"""Flying-anchor costs: camera frames, tag detection, one guidance tick, the wire model.

Run: ``python -m benchmarks.bench_flying_anchor`` (or ``python -m benchmarks --only
flying_anchor``). A drone hovers 0.43 m off a pillar face, its tag in view.
"""

from __future__ import annotations

import math
import time

import numpy as np

from cubix_mission.environment import AprilTagPlacement, Environment, Pillar
from cubix_mission.interfaces import WinchMode
from cubix_mission.robot import load_robot
from drone.apriltag import TagDetector
from drone.camera_model import GUIDANCE_CAMERA_RATE_HZ, GUIDANCE_CAMERA_SCALE
from drone.estimator import TagMap
from drone.pilot import Pilot
from sim import SimWorld
from sim.camera import TagRenderer, pillar_surfaces, tag_transforms_for_pillar
from sim.drone_link import SimDroneLink
from sim.drones import SimDrone

__all__ = ["run"]

TAGS = tuple(AprilTagPlacement(i, f, 0.12, 1.77) for i, f in enumerate(["+x", "-x", "+y", "-y"]))
PILLAR = Pillar("p", np.array([0.0, 1.4]), np.array([0.35, 0.70]), 0.6, 2.6, TAGS)


def _stats(name: str, samples_ns: list[int], note: str, goal: str | None = None) -> dict:
    us = np.asarray(samples_ns, dtype=float) / 1e3
    out = {
        "name": name,
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "note": note,
    }
    if goal:
        out["goal"] = goal
    return out


def _camera_pose(drone: SimDrone) -> np.ndarray:
    return drone.transform_camera_to_world_at(drone.t)


#: (camera scale, frame rate [Hz]) of the old default (missions before issue 12) and
#: of the one guidance needs (drone.camera_model, measured in docs/apriltag.md)
CAMERAS = {
    "old_default": (0.5, 30.0),
    "guidance_default": (GUIDANCE_CAMERA_SCALE, GUIDANCE_CAMERA_RATE_HZ),
}
PILOT_RATE_HZ = 25.0  # a pilot takes at most one frame per command tick


def _camera_rows(n: int, pose: np.ndarray) -> list[dict]:
    """Render and detect per frame at each size; camera CPU per simulated second."""
    results = []
    per_frame_us = {}
    for scale in (1.0, 0.5, 1.0 / 3.0, 0.25):
        intrinsics = SimDroneLink.default_intrinsics(scale)
        renderer = TagRenderer(
            intrinsics, tag_transforms_for_pillar(PILLAR), pillar_surfaces(PILLAR)
        )
        noise = renderer.noise_bank(np.random.default_rng(0))  # as the drones' cameras
        detector = TagDetector(intrinsics, 0.12)
        renderer.render(pose, noise)
        render_ns, detect_ns = [], []
        for _ in range(n):
            t0 = time.perf_counter_ns()
            image = renderer.render(pose, noise)
            t1 = time.perf_counter_ns()
            detections = detector.detect(image)
            render_ns.append(t1 - t0)
            detect_ns.append(time.perf_counter_ns() - t1)
        size = f"{intrinsics.width}x{intrinsics.height}"
        seen = sum(d.ok for d in detections)
        render_row = _stats(f"sim_camera_frame_{size}", render_ns, "pillar faces and tags")
        detect_row = _stats(
            f"tag_detect_{size}",
            detect_ns,
            f"EDGES refinement, {seen} tags accepted",
            "<= 33000 us (30 Hz)",
        )
        results += [render_row, detect_row]
        per_frame_us[scale] = render_row["median_us"] + detect_row["median_us"]
    for label, (scale, rate_hz) in CAMERAS.items():
        intrinsics = SimDroneLink.default_intrinsics(scale)
        frames_per_second = min(rate_hz, PILOT_RATE_HZ)
        results.append(
            {
                "name": f"camera_cpu_per_sim_second_{label}",
                "value": 2 * frames_per_second * per_frame_us[scale] / 1e3,
                "unit": "ms",
                "goal": "<= 40 ms (a fifth of the 5x real-time budget)",
                "note": (
                    f"2 drones, {intrinsics.width}x{intrinsics.height} at {rate_hz:g} Hz "
                    f"({frames_per_second:g} frames/s each): render + detect medians"
                ),
            }
        )
    return results


def run(quick: bool = False) -> list[dict]:
    n = 20 if quick else 100
    drone = SimDrone((0.6, 1.4, 1.75), math.pi)  # facing the +x face's tag from 0.43 m
    results = _camera_rows(n, _camera_pose(drone))
    # one pilot tick at 480 x 360 (state, frame, detection, fusion, guidance, command)
    world = SimWorld(load_robot("cubix"), Environment(pillars=(PILLAR,)), seed=0)
    sim_drone = world.add_drone("d", (0.6, 1.4, 0.0), math.pi, hover_height=1.75)
    link = world.create_drone_link("d", camera_scale=0.5, latency=0.0)
    link.connect()
    link.takeoff()
    world.sleep_until(3.0)
    pilot = Pilot(link, sim_drone.config.transform_camera_to_body, (0.6, 1.4, 0.0), math.pi)
    pilot.estimator_for(TagMap.from_pillar(PILLAR))
    tick_ns = []
    for _ in range(n):
        world.sleep_until(world.now() + pilot.period)
        t0 = time.perf_counter_ns()
        pilot.tick()
        tick_ns.append(time.perf_counter_ns() - t0)
    results.append(
        _stats(
            "pilot_tick_480x360",
            tick_ns,
            "frame render included (simulated camera)",
            "<= 40000 us (25 Hz)",
        )
    )
    # the wire model and the drone dynamics, per drone step (5 ms)
    wrap = world.carry_wire(0, "d")
    modes = np.full(world.num_winches, int(WinchMode.BRAKE))
    modes[0] = int(WinchMode.PAYOUT)
    world.set_winch_command(np.zeros(world.num_winches), modes, 0.15)
    wrap_ns, drone_ns = [], []
    for _ in range(10 * n):
        t0 = time.perf_counter_ns()
        wrap.update(0.005)
        t1 = time.perf_counter_ns()
        sim_drone.step(0.005)
        wrap_ns.append(t1 - t0)
        drone_ns.append(time.perf_counter_ns() - t1)
    results.append(_stats("sim_wire_wrap_update", wrap_ns, "contacts, winding, payout, per 5 ms"))
    results.append(
        _stats("sim_drone_step", drone_ns, "velocity-mode dynamics and odometry, per 5 ms")
    )
    return results


if __name__ == "__main__":
    for row in run():
        if "value" in row:
            print(f"{row['name']:<44} {row['value']:9.1f} {row['unit']}  {row['note']}")
            continue
        print(
            f"{row['name']:<44} median {row['median_us']:9.1f} us  p99 {row['p99_us']:9.1f} us"
            f"  {row.get('note', '')}"
        )
