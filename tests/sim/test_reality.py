"""sim.reality: the plant apart from the model. Closed forms of the winch laws
(back-drive, stiction, drum radius, current loop), the capstan law of a wire round a
pillar (hold, slip with its length, too few turns), seeded draws, and the
``reality:`` schema with its errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cubix_mission.errors import MissionError
from cubix_mission.interfaces import WinchMode
from cubix_mission.mission.reality_schema import RealitySpec, load_reality_file
from cubix_mission.winch import paid_out_from_encoder
from sim import SimWorld
from sim.reality import capstan_capacity, draw_plant, with_overrides
from sim.winches import (
    BRAKE,
    CURRENT,
    DRUM_BACKDRIVE,
    DRUM_COULOMB,
    DRUM_CURRENT_ALPHA,
    DRUM_RADIUS_GROWTH,
    DRUM_STICTION,
    DRUM_STRIBECK_SPEED,
    DRUM_VISCOUS,
    P_CAPACITY,
    P_MODEL_GROWTH,
    P_RADIUS,
    WinchBank,
)
from sim.wrap import WrapState
from tests.sim import test_wrap as tw

BAND = 1e-3


def _bank(robot) -> WinchBank:
    bank = WinchBank(robot.winch, robot.winch, 1, friction_band=BAND)
    bank.modes[0] = CURRENT
    return bank


def _drum_force(bank, rate, current, L0=None) -> float:
    """Generalized force on drum 0 (without the wire) at a paid-out rate [m/s]."""
    bank.commanded_currents[0] = current
    return float(bank.compute(np.array([rate]), None if L0 is None else np.array([L0]))[0][0])


def test_backdrive_gives_one_over_mu_squared_more_tension_per_amp(robot):
    """Driving (winding in), the motor's pull is mu K i; back-driven (paying out under
    load) it is K i / mu_b: with mu_b = mu the ratio is 1/mu^2 (~2x for mu = 0.71)."""
    w = robot.winch
    mu = w.efficiency_pulley * w.efficiency_gear
    K = w.torque_constant * w.gear_ratio / w.drum_radius
    bank = _bank(robot)
    bank.drum[DRUM_BACKDRIVE, 0] = mu
    bank.drum[DRUM_COULOMB, 0] = bank.drum[DRUM_VISCOUS, 0] = 0.0  # only the gear
    i, v = 1.0, 0.05  # well outside the friction band
    drive = -_drum_force(bank, -v, i)  # winding in: the wire feels the pull
    back = -_drum_force(bank, +v, i)
    root = v / math.sqrt(v * v + BAND * BAND)
    mean, spread = 0.5 * (mu + 1 / mu), 0.5 * (1 / mu - mu)
    assert drive == pytest.approx(K * i * (mean - spread * root), rel=1e-12)
    assert back == pytest.approx(K * i * (mean + spread * root), rel=1e-12)
    assert back / drive == pytest.approx(1 / mu**2, rel=0.01)
    bank.drum[DRUM_BACKDRIVE, 0] = 0.0  # the ideal gear: the same gain both ways
    assert -_drum_force(bank, +v, i) == pytest.approx(-_drum_force(bank, -v, i), rel=1e-12)


def test_stiction_is_stribeck_friction(robot):
    """F_f(v) = (F_c + (F_s - F_c) exp(-(v/v_s)^2)) v / sqrt(v^2 + eps^2), unpowered."""
    Fc, excess, vs = robot.winch.friction_coulomb, 0.6, 0.005
    bank = _bank(robot)
    bank.drum[DRUM_STICTION, 0], bank.drum[DRUM_STRIBECK_SPEED, 0] = excess, vs
    bank.drum[DRUM_VISCOUS, 0] = 0.0
    bank.modes[0] = int(WinchMode.OFF)
    for v in (0.0005, 0.002, 0.005, 0.02, 0.2):
        expected = (Fc + excess * math.exp(-((v / vs) ** 2))) * v / math.hypot(v, BAND)
        assert -_drum_force(bank, v, 0.0) == pytest.approx(expected, rel=1e-12)
    # near rest the friction exceeds Coulomb by the excess, far away it is Coulomb
    assert -_drum_force(bank, 0.01 * vs, 0.0) / (0.01 * vs / math.hypot(0.01 * vs, BAND)) == (
        pytest.approx(Fc + excess, rel=1e-3)
    )


def test_drum_radius_grows_with_the_wound_wire(robot):
    """r(w) = sqrt(r0^2 + c w), w = capacity - paid out: the stall pull per amp is
    K r0 / r(w) and the back-EMF per wire speed scales the same way."""
    w = robot.winch
    c = robot.wire.diameter**2 / (math.pi * 0.035 * 0.9)
    bank = _bank(robot)
    bank.drum[DRUM_RADIUS_GROWTH, 0] = c
    full = -_drum_force(bank, 0.0, 1.0, L0=w.wire_capacity)  # bare drum
    for paid in (0.3, 2.0, 5.0):
        r = math.sqrt(w.drum_radius**2 + c * (w.wire_capacity - paid))
        pull = -_drum_force(bank, 0.0, 1.0, L0=paid)
        assert pull == pytest.approx(full * w.drum_radius / r, rel=1e-12)
    r_full = math.sqrt(w.drum_radius**2 + c * w.wire_capacity)
    assert 1.25 < r_full / w.drum_radius < 1.45  # 5.3 m of 1 mm wire: 8 -> ~10.9 mm


def test_encoders_count_motor_turns_on_the_layered_drum(robot):
    """The firmware turns counts into wire with the bare radius: E(p) = r0 int dp / r,
    closed form (2 r0 / c)(sqrt(r0^2 + c C) - sqrt(r0^2 + c (C - p))), to one count;
    the local scale dE/dp is r0 / r (the speeds read low on a full drum)."""
    spec = with_overrides(RealitySpec("ideal"), winch_drum_growth=1.0)
    world = SimWorld(robot, tw.Environment(), seed=0, reality=spec)
    c = world.winches.drum[DRUM_RADIUS_GROWTH, 0]
    r0, C = robot.winch.drum_radius, robot.winch.wire_capacity
    paid = np.linspace(0.0, C, 8)
    world.L0[:] = paid
    lengths, _ = world.encoder_readings()
    closed = (2 * r0 / c) * (np.sqrt(r0**2 + c * C) - np.sqrt(r0**2 + c * (C - paid)))
    np.testing.assert_allclose(lengths, closed, atol=world.encoders.resolution)
    assert lengths[-1] < 0.9 * C  # the whole 5.3 m reads as 4.56 m
    p, dp = 1.0, 1e-3
    world.L0[:] = [p, p + dp, 0, 0, 0, 0, 0, 0]
    lengths, _ = world.encoder_readings()
    r = math.sqrt(r0**2 + c * (C - p))
    assert (lengths[1] - lengths[0]) / dp == pytest.approx(r0 / r, rel=2e-3)


def test_current_loop_is_first_order(robot):
    """A 1 kHz loop stepped at 1 ms: i_n = i_t (1 - (1 - alpha)^n), alpha = 1 - e^(-2 pi f h)."""
    plant = draw_plant(with_overrides(RealitySpec("ideal"), winch_current_bandwidth_hz=1000), 0, 8)
    world = SimWorld(robot, tw.Environment(), seed=0, reality=plant)
    alpha = world.winches.drum[DRUM_CURRENT_ALPHA, 0]
    assert alpha == pytest.approx(1 - math.exp(-2 * math.pi * 1000 * 0.001))
    bank = world.winches
    bank.modes[:] = BRAKE
    bank.modes[0] = CURRENT
    bank.commanded_currents[0] = 1.0
    for n in range(1, 6):
        bank.compute(np.zeros(8), np.full(8, 1.0))
        assert bank.currents[0] == pytest.approx(1.0 - (1.0 - alpha) ** n, rel=1e-12)


def test_capstan_law_closed_form():
    for hold, mu, theta in ((0.85, 0.3, 2 * math.pi), (40.0, 0.25, 7.0), (1.0, 0.56, 7.0)):
        assert capstan_capacity(hold, mu, theta) == pytest.approx(hold * math.exp(mu * theta))
    assert capstan_capacity(0.0, 0.3, 7.0) == 0.0  # nothing holds the end
    assert capstan_capacity(1.0, math.inf, 7.0) == math.inf  # the ideal plant
    # the figure: 0.85 N holds 42 N over 7 rad only with mu >= 0.557
    assert capstan_capacity(0.85, 0.557, 7.0) == pytest.approx(42.0, rel=0.01)


def _wrapped(robot, reality, turns):
    world = SimWorld(robot, tw.Environment(pillars=(tw.PILLAR,)), seed=0, reality=reality)
    world_setup = tw.SimWorld
    tw.SimWorld = lambda *a, **k: world  # the wrap test's scenario, on this plant
    try:
        world, wrap, end, plan, _ = tw.setup(robot, turns=turns)
    finally:
        tw.SimWorld = world_setup
    tw.command(world, WinchMode.BRAKE)
    tw.follow(world, wrap, end, plan.path, speed=1.0)
    world.L0[tw.WINCH] = wrap.path_length + 0.005
    world.step()
    return world, wrap


FRICTION = {"pillar_friction": 0.3, "drone_hold_force": 0.85}


@pytest.mark.parametrize("clip", [40.0, 1.0])
def test_a_wrapped_wire_holds_below_the_capstan_limit_and_slips_above(robot, clip):
    """One turn + 40 deg (7 rad) with the clip's hold: 40 N holds 325 N, so 20 N holds
    without slipping; with a 1 N clip it holds 8.1 N: the wire slides, the tension stays
    at the capstan limit while it slides, the slip is logged with its length, and it
    stops when the load falls back below the limit."""
    spec = with_overrides(RealitySpec("ideal"), clip_hold_force=clip, **FRICTION)
    world, wrap = _wrapped(robot, spec, 1.0)
    tw.command(world, WinchMode.CURRENT, newtons=20.0)
    wrap.update(0.005)
    assert wrap.state is WrapState.ANCHORED
    limit = clip * math.exp(0.3 * wrap.winding)
    assert wrap.capacity == pytest.approx(limit)
    tensions = []
    for _ in range(100):  # 0.5 s
        tw.run(world, wrap, 0.005)
        tensions.append(float(world.wires.tensions[tw.WINCH]))
    if clip == 40.0:
        assert wrap.slip_length == 0.0 and max(tensions) > 20.0  # the snatch held too
        assert not [e for e in world.events if "slip" in e["kind"]]
        return
    assert wrap.slip_length > 0.01
    assert max(tensions[20:]) == pytest.approx(wrap.capacity, rel=1e-9)  # held at the limit
    tw.command(world, WinchMode.CURRENT, newtons=2.0)  # below the limit: it holds again
    tw.run(world, wrap, 0.5)
    (slip,) = [e for e in world.events if e["kind"] == "anchor_slip"]
    assert slip["slip_length"] == pytest.approx(wrap.slip_length, rel=1e-9)
    assert wrap.state is WrapState.ANCHORED
    # the encoder reads the drum: the wire that slid round the pillar does not show
    # (motor turns, read back into wire through the description's drum law as SimRobot does)
    paid_out = world.L0[tw.WINCH] + world.encoder_offsets[tw.WINCH]
    lengths, rates = world.encoder_readings()
    k = world.winches.kernel_params
    paid_out_from_encoder(lengths, rates, k[P_RADIUS], k[P_MODEL_GROWTH], k[P_CAPACITY])
    assert lengths[tw.WINCH] == pytest.approx(paid_out, abs=1e-6)


def test_too_few_turns_slip_by_physics(robot):
    """Three quarters of a turn (5.4 rad): the loop does not cross, the clip cannot bite,
    only the drone's 0.85 N holds the end: 4.3 N, less than the 10 N tension-up, so it
    slides (where the ideal plant's rule slips at once)."""
    spec = with_overrides(RealitySpec("ideal"), clip_hold_force=40.0, **FRICTION)
    world, wrap = _wrapped(robot, spec, 0.75)
    assert wrap.winding < 2 * math.pi
    tw.command(world, WinchMode.CURRENT, newtons=10.0)
    wrap.update(0.005)
    assert wrap.capacity == pytest.approx(0.85 * math.exp(0.3 * wrap.winding))
    tw.run(world, wrap, 1.0)
    assert wrap.slip_length > 0.02
    assert world.wires.tensions[tw.WINCH] <= wrap.capacity + 1e-9


def test_plant_draws_are_seeded_and_presets_differ(robot):
    a, b = draw_plant("nominal", 3, 8), draw_plant("nominal", 3, 8)
    for k in a.values:
        np.testing.assert_array_equal(a.values[k], b.values[k])
    c = draw_plant("nominal", 4, 8)
    assert not np.array_equal(a.values["winch_coulomb_scale"], c.values["winch_coulomb_scale"])
    assert np.ptp(a.values["winch_coulomb_scale"]) > 0  # per winch
    ideal = draw_plant(None, 3, 8)
    assert ideal.ideal and ideal.values["pillar_friction"] == math.inf
    world = SimWorld(robot, tw.Environment(), seed=3, reality="nominal")
    assert world.mass_properties.mass == pytest.approx(robot.mass * a.values["mass_scale"])


def test_reality_file_errors_name_line_and_field(tmp_path):
    path = tmp_path / "plant.yaml"
    path.write_text("preset: harsh\nmass_scale: {mean: 1.0, sigma: 0.1}\nwinch_coulomb_scale: 9\n")
    with pytest.raises(MissionError, match=r"plant.yaml:3: winch_coulomb_scale: must be <= 5"):
        load_reality_file(path)
    path.write_text("preset: real\nmas_scale: 1\n")
    with pytest.raises(MissionError, match=r"plant.yaml:1: preset: must be one of ideal"):
        load_reality_file(path)
    with pytest.raises(MissionError, match=r"plant.yaml:2: mas_scale: unknown reality field"):
        load_reality_file(path)
    path.write_text("preset: harsh\nanchor_offset_tree: {low: 0.05, high: 0.1}\n")
    spec = load_reality_file(path)
    assert spec.preset == "harsh" and spec.overrides[0][1].low == 0.05


def test_tracking_camera_scale_error_scales_the_displacement(robot, empty_env):
    """Free fall, noiseless camera with a 1 % scale error: the odometry reports
    z0 - 1.01 g t^2 / 2 (the odometry frame is the camera's start pose)."""
    from sim import SimRobot
    from sim.body import GRAVITY
    from sim.sensors import OdometryConfig

    spec = with_overrides(RealitySpec("ideal"), odometry_scale_error=0.01)
    world = SimWorld(
        robot, empty_env, start_position=(0.0, 0.0, 3.0), odometry=OdometryConfig().noiseless(),
        aero_linear_damping=0.0, aero_angular_damping=0.0, reality=spec,
    )  # fmt: skip
    backend = SimRobot(world, filter_odometry=False)
    world.sleep_until(0.2)
    state = backend.read()
    t = state.t - state.odometry_age
    assert state.position_in_world[2] == pytest.approx(3.0 - 1.01 * 0.5 * GRAVITY * t**2, abs=1e-9)


def test_wind_blows_outdoors_only_with_the_drag_of_a_cube(robot):
    """Steady 4 m/s: F = rho C_d A U^2 / 2 = 0.71 N, horizontal, updated every 10 ms;
    no wind without trees (indoors)."""
    from cubix_mission.environment import Tree

    tree = Tree("t", np.array([3.0, 0.0]), 0.1, 4.0)
    spec = with_overrides(RealitySpec("ideal"), wind_speed=4.0)
    world = SimWorld(robot, tw.Environment(trees=(tree,)), seed=5, reality=spec)
    world.step()
    force = world.external_wrench_in_world[:3]
    assert np.linalg.norm(force) == pytest.approx(0.5 * 1.2 * 1.05 * 0.26**2 * 16.0, rel=1e-12)
    assert force[2] == 0.0
    indoors = SimWorld(robot, tw.Environment(), seed=5, reality=spec)
    indoors.step()
    assert not np.any(indoors.external_wrench_in_world)


def test_a_missions_reality_section_reaches_the_mission_with_line_numbers(tmp_path):
    from pathlib import Path

    from cubix_mission.mission.schema import load_mission

    text = (Path(__file__).parents[2] / "missions" / "frame_8wire.yaml").read_text()
    path = tmp_path / "m.yaml"
    path.write_text(text + "reality:\n  preset: harsh\n  seed: 4\n  wind_speed: 3.0\n")
    mission = load_mission(path)
    assert mission.reality.preset == "harsh" and mission.reality.seed == 4
    assert dict(mission.reality.overrides)["wind_speed"].mean == 3.0
    plant = draw_plant(mission.reality, mission.seed, 8)
    assert plant.values["wind_speed"] == 3.0 and plant.values["_seed"] == 4
    path.write_text(text + "reality: nominal\n")
    assert load_mission(path).reality.preset == "nominal"
    lines = len(text.splitlines())
    path.write_text(text + "reality:\n  preset: nominal\n  wind_speed: -1\n")
    where = rf"m.yaml:{lines + 3}: reality.wind_speed: must be >= 0"
    with pytest.raises(MissionError, match=where):
        load_mission(path)
    path.write_text(text + "reality: lab_plant.yaml\n")
    with pytest.raises(MissionError, match=r"reality: reality 'lab_plant.yaml' is neither"):
        load_mission(path)


def test_compiled_cycles_reproduce_the_python_ticks_on_the_nominal_plant(tmp_path):
    """Every plant law runs in the kernels and the slow disturbances update at the same
    steps either way: a hover on the nominal plant (drum growth, back-drive, stiction,
    current lag, compliance, camera scale) with relocalisation jumps (1 mm, 2/s) is the
    same run compiled or in Python."""
    from tests.integration import test_compiled_cycle as tc

    spec = with_overrides(RealitySpec("nominal"), odometry_jump_rate=2.0, odometry_jump_size=1e-3)
    create = tc.backend_for_mission
    tc.backend_for_mission = lambda *a, **k: create(*a, reality=spec, **k)
    try:
        path = tc.hover(tmp_path)
        batched, python = tc.run(path, "batched"), tc.run(path, "python")
    finally:
        tc.backend_for_mission = create
    assert batched[3].compiled_ticks > 0.9 * round(batched[1].duration * 1000)
    tc.assert_same(batched, python)
    assert np.max(np.abs(batched[0] - python[0])) == 0.0
    assert [e["kind"] for e in batched[2]].count("odometry_jump") >= 3


def test_anchors_are_off_by_their_type_and_compliant_in_series(robot):
    """attach_wire ties to nominal + offset (the type's size along a seeded direction) and
    the anchor's compliance acts in series with the wire: k = 1 / (L0/EA + C)."""
    from cubix_mission.environment import Tree
    from sim.winches import DRUM_ANCHOR_COMPLIANCE

    tree = Tree("t", np.array([1.5, 0.0]), 0.1, 4.0)
    spec = with_overrides(
        RealitySpec("ideal"), anchor_offset_frame=0.01, anchor_offset_tree=0.1,
        anchor_compliance_tree=2.5e-5,
    )  # fmt: skip
    world = SimWorld(robot, tw.Environment(trees=(tree,)), seed=2, reality=spec)
    on_tree, in_air = np.array([1.4, 0.0, 1.0]), np.array([-0.5, 0.5, 1.0])
    world.attach_wire(0, on_tree)
    world.attach_wire(1, in_air)
    directions = world.plant.anchor_directions
    np.testing.assert_allclose(world.wires.anchors_in_world[0], on_tree + 0.1 * directions[0])
    np.testing.assert_allclose(world.wires.anchors_in_world[1], in_air + 0.01 * directions[1])
    assert world.winches.drum[DRUM_ANCHOR_COMPLIANCE, 0] == 2.5e-5
    assert world.winches.drum[DRUM_ANCHOR_COMPLIANCE, 1] == 0.0
    wires, L0 = world.wires, world.L0
    wires.update(world.rotation, world.position, np.zeros(6), L0, np.zeros(8))
    EA = robot.wire.axial_stiffness
    assert wires.stiffness[0] == pytest.approx(1.0 / (L0[0] / EA + 2.5e-5), rel=1e-12)
    assert wires.stiffness[1] == pytest.approx(EA / L0[1], rel=1e-12)


def test_pillars_stand_off_their_nominal_place_in_the_true_world(robot):
    """The world's pillars (tags, drone contact, wraps) are the true ones, each off by
    ``anchor_offset_pillar`` along a seeded horizontal direction; the ideal world is the
    mission's own environment."""
    env = tw.Environment(pillars=(tw.PILLAR,))
    ideal = SimWorld(robot, env, seed=1)
    assert ideal.environment is env
    spec = with_overrides(RealitySpec("ideal"), anchor_offset_pillar=0.05)
    a = SimWorld(robot, env, seed=1, reality=spec)
    b = SimWorld(robot, env, seed=1, reality=spec)
    shift = a.environment.pillars[0].position - tw.PILLAR.position
    assert 0.0 < np.linalg.norm(shift) < 0.25
    same = b.environment.pillars[0].position
    np.testing.assert_array_equal(a.environment.pillars[0].position, same)
    assert a.environment.pillars[0].size is tw.PILLAR.size
