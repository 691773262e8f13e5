"""One-way elastic wires: spring law, slack, no pushing, snatch loads and breaking."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq

from sim import SimWorld
from sim.body import GRAVITY
from sim.wires import SimError, WireSet

EXITS = (0, 2)  # (0.13, 0.13, 0.08) and (-0.13, -0.13, 0.08): symmetric about the CoM axis


def _vacuum_world(robot, env, start, **kw) -> SimWorld:
    return SimWorld(
        robot, env, start_position=start, aero_linear_damping=0.0, aero_angular_damping=0.0, **kw
    )


def test_tension_follows_the_kelvin_voigt_law(robot):
    """T = EA/L0 (L - L0) + d/L0 (dL/dt - dL0/dt), from a hand computation."""
    wires = WireSet(robot.exit_points_in_body, robot.wire)
    anchor = np.array([0.4, 0.3, 2.0])
    wires.attach(0, anchor)
    R, p = np.eye(3), np.array([0.0, 0.0, 0.5])
    twist = np.array([0.0, 0.0, -0.2, 0.0, 0.0, 0.0])  # moving away from the anchor
    L0 = np.full(8, 1.0)
    rates = np.full(8, 0.05)  # paying out
    wires.update(R, p, twist, L0, rates)
    d = anchor - (p + robot.exit_points_in_body[0])
    L = np.linalg.norm(d)
    L_dot = -(d / L) @ twist[:3]
    expected = robot.wire.axial_stiffness * (L - 1.0) + robot.wire.axial_damping * (L_dot - 0.05)
    assert L > 1.0
    assert wires.tensions[0] == pytest.approx(expected, rel=1e-12)
    assert np.all(wires.tensions[1:] == 0.0)


def test_damping_never_pushes(robot):
    """Stretched by 0.1 mm but shortening at 0.5 m/s: k e + c e_dot < 0, so T = 0."""
    wires = WireSet(robot.exit_points_in_body, robot.wire)
    p = np.array([0.0, 0.0, 0.5])
    exit_point = p + robot.exit_points_in_body[0]
    wires.attach(0, exit_point + np.array([0.0, 0.0, 1.0]))
    twist = np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])  # towards the anchor
    wires.update(np.eye(3), p, twist, np.full(8, 1.0 - 1e-4), np.zeros(8))
    assert wires.stretch[0] == pytest.approx(1e-4)
    assert wires.tensions[0] == 0.0 and not wires.active[0]


def test_slack_wire_transmits_nothing(robot, empty_env):
    """A braked wire with 0.3 m of slack: the body falls freely (z = z0 - g t^2 / 2 to
    rounding) until the slack is taken up, with zero tension."""
    world = _vacuum_world(robot, empty_env, (0.0, 0.0, 2.0))
    exit_point = robot.exit_points_in_body[0] + [0.0, 0.0, 2.0]
    world.attach_wire(0, exit_point + [0.0, 0.0, 0.5], slack=0.3)
    for k in range(1, 201):  # 0.2 s: falls 0.196 m < 0.3 m
        world.sleep_until(k * 0.001)
        t = world.now()
        assert world.truth()["tensions"][0] == 0.0
        assert world.position[2] == pytest.approx(2.0 - 0.5 * GRAVITY * t * t, rel=1e-12)


def _snatch(robot, env, fall: float):
    """Two symmetric braked wires, 0.2 m taut length plus ``fall`` of slack, no damping."""
    undamped = robot.with_overrides(wire=replace(robot.wire, axial_damping=0.0))
    world = _vacuum_world(undamped, env, (0.0, 0.0, 2.0))
    for i in EXITS:
        above = undamped.exit_points_in_body[i] + [0.0, 0.0, 2.0 + 0.2]
        world.attach_wire(i, above, slack=fall)
    # Analytic: free fall over `fall`, then m x'' = m g - 2 k x from x = 0, x' = v0.
    k = undamped.wire.axial_stiffness / (0.2 + fall)
    m = undamped.mass
    t_fall, v0 = np.sqrt(2.0 * fall / GRAVITY), np.sqrt(2.0 * GRAVITY * fall)
    omega, x_static = np.sqrt(2.0 * k / m), m * GRAVITY / (2.0 * k)

    def stretch(t):
        return x_static * (1.0 - np.cos(omega * t)) + v0 / omega * np.sin(omega * t)

    peak = k * (x_static + np.sqrt(x_static**2 + (v0 / omega) ** 2))
    return world, k, t_fall, stretch, peak


def test_snatch_load_peak_matches_energy_balance(robot, empty_env):
    """Caught after a 0.3 m fall: the peak tension equals the energy balance's within 1 %."""
    world, _, t_fall, _, peak = _snatch(robot, empty_env, 0.3)
    peak_sim = 0.0
    for k in range(1, round((t_fall + 0.03) / 0.001)):
        world.sleep_until(k * 0.001)
        peak_sim = max(peak_sim, world.truth()["tensions"][0])
    assert 800.0 < peak < 1000.0  # 914 N: below the breaking strength
    assert peak_sim == pytest.approx(peak, rel=0.01)
    assert not any(world.truth()["broken"])


def test_wire_breaks_above_breaking_strength_and_records_the_time(robot, empty_env):
    """Caught after a 1 m fall, each wire would peak at ~1070 N: both break when their
    tension passes 1000 N, at the analytic time within 2 steps, and transmit nothing
    afterwards (the body falls freely again)."""
    world, k, t_fall, stretch, peak = _snatch(robot, empty_env, 1.0)
    assert peak > 1050.0
    t_break = t_fall + brentq(
        lambda t: k * stretch(t) - 1000.0, 0.0, np.pi / 2 / np.sqrt(2 * k / robot.mass)
    )
    world.sleep_until(t_fall + 0.05)
    breaks = [e for e in world.events if e["kind"] == "wire_break"]
    assert sorted(e["winch"] for e in breaks) == list(EXITS)
    for e in breaks:
        assert t_break <= e["t"] <= t_break + 0.002
        assert 1000.0 < e["tension"] < 1000.0 + 0.002 * k * 5.0  # at most 2 steps of rise
    truth = world.truth()
    assert truth["broken"][0] and truth["broken"][2]
    assert truth["tensions"][0] == 0.0 and truth["tensions"][2] == 0.0
    v_z = truth["linear_velocity_in_world"][2]
    world.sleep_until(world.now() + 0.1)
    assert world.truth()["linear_velocity_in_world"][2] == pytest.approx(
        v_z - 0.1 * GRAVITY, abs=1e-9
    )


def test_attach_errors(robot, empty_env):
    world = SimWorld(robot, empty_env, start_position=(0.0, 0.0, 0.5))
    with pytest.raises(
        SimError, match=r"cannot attach wire 3: it needs 9\.891 m .*drum holds 0\.\.5\.3 m"
    ):
        world.attach_wire(3, (10.0, 0.0, 0.5))
    with pytest.raises(SimError, match="winch index 8 out of range: this robot has winches 0..7"):
        world.attach_wire(8, (0.0, 0.0, 1.0))
    with pytest.raises(SimError, match="anchor_in_world must be 3 finite numbers"):
        world.attach_wire(1, (0.0, np.nan, 1.0))
    with pytest.raises(SimError, match="wire 2 is not attached"):
        world.move_anchor(2, (0.0, 0.0, 1.0))


def test_broken_wire_cannot_be_reattached(robot, empty_env):
    world, *_ = _snatch(robot, empty_env, 1.0)
    world.sleep_until(0.6)
    with pytest.raises(SimError, match="wire 0 is broken"):
        world.attach_wire(0, (0.13, 0.13, 3.0))
