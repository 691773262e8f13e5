"""Energy conservation of the undamped suspended body (symplectic leapfrog)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from cubix_mission.spatial import matrix_from_quat_xyzw
from sim import SimWorld
from sim.body import GRAVITY
from tests.sim.conftest import FRAME_CORNERS


def _energy(robot, truth) -> tuple[float, float]:
    """Kinetic + gravity + elastic energy [J] from truth alone, and the kinetic part."""
    R = matrix_from_quat_xyzw(truth["quat_xyzw"])
    p = np.array(truth["position_in_world"])
    v = np.array(truth["linear_velocity_in_world"])
    w = np.array(truth["angular_velocity_in_world"])
    c = R @ robot.com_in_body
    v_com = v + np.cross(w, c)
    inertia = R @ robot.inertia_about_com @ R.T
    kinetic = 0.5 * robot.mass * v_com @ v_com + 0.5 * w @ inertia @ w
    gravity = robot.mass * GRAVITY * (p + c)[2]
    elastic = 0.0
    EA = robot.wire.axial_stiffness
    for i, anchor in enumerate(truth["anchors_in_world"]):
        if anchor is None:
            continue
        L0 = truth["unstretched_lengths"][i]
        e = np.linalg.norm(np.array(anchor) - truth["exit_points_in_world"][i]) - L0
        elastic += 0.5 * EA / L0 * max(e, 0.0) ** 2
    return kinetic + gravity + elastic, kinetic


def _undamped_run(robot, env, substeps: int, duration: float) -> tuple[np.ndarray, float]:
    """Energies every 5 ms and the kinetic peak of a pretensioned undamped 8-wire run."""
    undamped = robot.with_overrides(wire=replace(robot.wire, axial_damping=0.0))
    world = SimWorld(
        undamped,
        env,
        start_position=(0.12, -0.07, 0.45),
        aero_linear_damping=0.0,
        aero_angular_damping=0.0,
        substeps=substeps,
    )
    # Every wire tied short (2-3 mm, 60-200 N): the start pose is off equilibrium by the
    # weight and the asymmetry, and every wire stays taut while the body oscillates.
    for i in range(8):
        world.attach_wire(i, FRAME_CORNERS[i], slack=-0.002 if i < 4 else -0.003)
    energies, kinetic_peak = [], 0.0
    for k in range(1, round(duration / 0.005) + 1):
        world.sleep_until(k * 0.005)
        e, ke = _energy(undamped, world.truth())
        energies.append(e)
        kinetic_peak = max(kinetic_peak, ke)
        assert min(world.truth()["tensions"]) > 0.0
    return np.array(energies), kinetic_peak


def test_undamped_body_conserves_energy_over_10_s(robot, empty_env):
    """No wire/air damping, no friction, braked drums: over 10 s the total energy
    (kinetic + gravity + elastic, computed from truth) has no secular drift (mean of
    the last second vs the first within 0.1 % of the oscillation energy; measured
    ~1e-5) and its bounded leapfrog oscillation stays under 2 % (measured 1.3 %)."""
    energies, scale = _undamped_run(robot, empty_env, substeps=1, duration=10.0)
    assert scale > 0.05  # a real oscillation: > 50 mJ of motion
    drift = abs(energies[-200:].mean() - energies[:200].mean()) / scale
    deviation = np.max(np.abs(energies - energies[0])) / scale
    assert drift < 1e-3, drift
    assert deviation < 2e-2, deviation


def test_energy_error_is_second_order_in_the_step(robot, empty_env):
    """Halving the step (2 substeps) divides the energy oscillation by about 4."""
    coarse, scale_1 = _undamped_run(robot, empty_env, substeps=1, duration=2.0)
    fine, scale_2 = _undamped_run(robot, empty_env, substeps=2, duration=2.0)
    ratio = (np.max(np.abs(coarse - coarse[0])) / scale_1) / (
        np.max(np.abs(fine - fine[0])) / scale_2
    )
    assert 3.0 < ratio < 5.5, ratio
