"""The simulated plant, drawn apart from the robot description the controller uses.

A :class:`~cubix_mission.mission.reality_schema.RealitySpec` names a preset and
overrides; :func:`draw_plant` turns it into a :class:`Plant` of concrete values,
seeded from the run's seed (its own child stream, ``SeedSequence(seed,
spawn_key=(200, k))`` for field ``k``, so it never shifts a sensor's or a
drone's noise), and :meth:`Plant.apply` gives them to a
:class:`sim.world.SimWorld`. Presets (values and sources: docs/simulator.md):

- ``ideal``: exactly the plant the robot description states (the simulator
  before plant and model were apart): every law below is off or at its
  ideal value, and the kernels take the arithmetic of that plant bit for bit.
  Tests that need exact answers use it (the default of ``SimWorld``).
- ``nominal``: a realistic CubiX: weighing and assembly errors, per-winch
  efficiency and friction spread, back-drive gain, stiction, the drum radius
  growing with the wound layers, a 1 kHz current loop, a synthetic rope's
  damping, anchors a little off their nominal positions and compliant,
  capstan friction on pillars, a light wind outdoors, a tracking camera with a
  scale error.
- ``harsh``: the same laws with wider spreads and stronger wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from cubix_mission.environment import Environment
from cubix_mission.mission.reality_schema import FIELDS, PRESETS, Draw, RealitySpec
from cubix_mission.robot import WireParams
from sim.body import MassProperties
from sim.winches import (
    DRUM_BACKDRIVE,
    DRUM_COULOMB,
    DRUM_CURRENT_ALPHA,
    DRUM_EFFICIENCY,
    DRUM_RADIUS_GROWTH,
    DRUM_STICTION,
    DRUM_STRIBECK_SPEED,
    DRUM_VISCOUS,
)
from sim.wires import P_DAMPING, P_EA

if TYPE_CHECKING:
    from sim.world import SimWorld

__all__ = ["PRESET_DRAWS", "Plant", "draw_plant", "anchor_kind", "capstan_capacity"]

_INF, _NAN = math.inf, math.nan

#: preset -> field -> draw (docs/simulator.md gives each number's source)
PRESET_DRAWS: dict[str, dict[str, Draw]] = {
    "ideal": {
        "mass_scale": Draw(1.0),
        "com_offset": Draw(0.0),
        "inertia_scale": Draw(1.0),
        "payload_mass_scale": Draw(1.0),
        "winch_efficiency_scale": Draw(1.0),
        "winch_backdrive": Draw(0.0),
        "winch_backdrive_ratio": Draw(1.0),
        "winch_coulomb_scale": Draw(1.0),
        "winch_viscous_scale": Draw(1.0),
        "winch_stiction_ratio": Draw(1.0),
        "winch_stribeck_speed": Draw(0.005),
        "winch_drum_growth": Draw(0.0),
        "winch_layer_packing": Draw(1.0),
        "winch_current_bandwidth_hz": Draw(_INF),
        "wire_stiffness_scale": Draw(1.0),
        "wire_damping": Draw(_NAN),
        "anchor_offset_frame": Draw(0.0),
        "anchor_offset_tree": Draw(0.0),
        "anchor_offset_pillar": Draw(0.0),
        "anchor_compliance_frame": Draw(0.0),
        "anchor_compliance_tree": Draw(0.0),
        "anchor_compliance_pillar": Draw(0.0),
        "pillar_friction": Draw(_INF),
        "drone_hold_force": Draw(0.0),
        "clip_hold_force": Draw(1.0),
        "wind_speed": Draw(0.0),
        "wind_gust": Draw(0.0),
        "wind_gust_time": Draw(2.0),
        "odometry_scale_error": Draw(0.0),
        "odometry_jump_rate": Draw(0.0),
        "odometry_jump_size": Draw(0.0),
    },
}
PRESET_DRAWS["nominal"] = PRESET_DRAWS["ideal"] | {
    "mass_scale": Draw(1.0, 0.02),
    "com_offset": Draw(0.0, 0.003),
    "inertia_scale": Draw(1.0, 0.10),
    "payload_mass_scale": Draw(1.0, 0.01),
    "winch_efficiency_scale": Draw(1.0, 0.03),
    "winch_backdrive": Draw(1.0),
    "winch_backdrive_ratio": Draw(1.0, 0.02),
    "winch_coulomb_scale": Draw(1.0, 0.15),
    "winch_viscous_scale": Draw(1.0, 0.15),
    "winch_stiction_ratio": Draw(1.3),
    "winch_drum_growth": Draw(1.0),
    "winch_current_bandwidth_hz": Draw(1000.0),
    "wire_stiffness_scale": Draw(1.0, 0.10),
    "wire_damping": Draw(_NAN),  # the rope's, by material (MATERIAL_LOSS_FACTOR)
    "anchor_offset_frame": Draw(0.002),
    "anchor_offset_tree": Draw(0.02),
    "anchor_offset_pillar": Draw(0.005),
    "anchor_compliance_frame": Draw(5e-6),
    "anchor_compliance_tree": Draw(2.5e-5),
    "anchor_compliance_pillar": Draw(1e-6),
    "pillar_friction": Draw(0.3, 0.03),
    "drone_hold_force": Draw(0.85),
    "clip_hold_force": Draw(40.0),
    "wind_speed": Draw(2.0),
    "wind_gust": Draw(1.0),
    "wind_gust_time": Draw(2.0),
    "odometry_scale_error": Draw(0.0, 0.002),
}
PRESET_DRAWS["harsh"] = PRESET_DRAWS["nominal"] | {
    "mass_scale": Draw(1.0, 0.05),
    "com_offset": Draw(0.0, 0.01),
    "inertia_scale": Draw(1.0, 0.25),
    "payload_mass_scale": Draw(1.0, 0.05),
    "winch_efficiency_scale": Draw(1.0, 0.08),
    "winch_coulomb_scale": Draw(1.0, 0.4),
    "winch_viscous_scale": Draw(1.0, 0.4),
    "winch_stiction_ratio": Draw(1.6),
    "winch_current_bandwidth_hz": Draw(300.0),
    "wire_stiffness_scale": Draw(1.0, 0.25),
    "anchor_offset_frame": Draw(0.01),
    "anchor_offset_tree": Draw(0.05),
    "anchor_offset_pillar": Draw(0.02),
    "anchor_compliance_tree": Draw(1e-4),
    "pillar_friction": Draw(0.25, 0.05),
    "clip_hold_force": Draw(25.0),
    "wind_speed": Draw(5.0),
    "wind_gust": Draw(2.5),
    "odometry_scale_error": Draw(0.0, 0.01),
    "odometry_jump_rate": Draw(0.01),
    "odometry_jump_size": Draw(0.02),
}
if set(PRESET_DRAWS) != set(PRESETS) or any(set(v) != set(FIELDS) for v in PRESET_DRAWS.values()):
    raise RuntimeError("sim.reality presets out of step with reality_schema.FIELDS")

#: loss tangent ``tan delta`` of a braided rope of each material near its wire/drum modes
#: (estimates: a few % for braided synthetic ropes, whose damping is mostly inter-strand
#: friction; the less crystalline fibres lose more; no datasheet states it)
MATERIAL_LOSS_FACTOR = {
    "vectran": 0.03,
    "dyneema": 0.04,
    "hmpe": 0.04,
    "spectra": 0.04,
    "aramid": 0.03,
    "polyester": 0.06,
    "nylon": 0.10,
}
#: frequency the loss tangent is taken at [rad/s]: the middle of the 10-27 Hz wire/drum
#: modes (issue 16); Kelvin-Voigt damping ``d = tan(delta) EA / omega``
LOSS_FREQUENCY = 2.0 * math.pi * 15.0
#: the rope's damping by preset, as a factor on the material's loss (ideal: described)
_MATERIAL_DAMPING = {"ideal": None, "nominal": 1.0, "harsh": 0.5}

#: per-winch fields (drawn once per winch), 3-vectors (drawn per axis)
_PER_WINCH = {k for k in FIELDS if k.startswith("winch_")}
_PER_AXIS = {"com_offset"}
#: child stream of the run seed the plant draws from (sensors use 0, 1; drones 100 + k)
STREAM_REALITY = 200
#: child stream of the pillars' true positions
STREAM_PILLARS = 202


def _sample(draw: Draw, field: str, rng: np.random.Generator, size: int) -> np.ndarray:
    _, lo, hi, _ = FIELDS[field]
    if draw.low is not None:
        return rng.uniform(draw.low, draw.high, size)
    if draw.sigma == 0.0:
        return np.full(size, draw.mean)
    return np.clip(rng.normal(draw.mean, draw.sigma, size), lo, hi)


@dataclass(frozen=True)
class Plant:
    """Concrete plant values of one run (SI; per-winch arrays of ``m``).

    ``values`` holds every field of :data:`~cubix_mission.mission.reality_schema.FIELDS`
    as a float, except the per-winch ones (``winch_*``, arrays of ``m``),
    ``com_offset`` (3,) and ``anchor_directions`` ((m, 3) unit normals the per-type
    anchor offsets scale).
    """

    preset: str
    values: dict
    anchor_directions: np.ndarray

    @property
    def ideal(self) -> bool:
        return self.preset == "ideal" and not self.values.get("_overridden", False)

    def get(self, field: str):
        return self.values[field]

    def mass_properties(self, described: MassProperties) -> MassProperties:
        """The true body: described mass, CoM and inertia with this plant's errors."""
        v = self.values
        if v["mass_scale"] == 1.0 and not np.any(v["com_offset"]) and v["inertia_scale"] == 1.0:
            return described
        return MassProperties(
            described.mass * v["mass_scale"],
            np.asarray(described.com_in_body) + v["com_offset"],
            np.asarray(described.inertia_about_com) * v["inertia_scale"],
        )

    def apply(self, world: SimWorld) -> None:
        """Give the world's winches, wires and anchors this plant (at construction)."""
        v, winches, wires = self.values, world.winches, world.wires
        drum, p = winches.drum, winches.params
        drum[DRUM_EFFICIENCY] = p.efficiency_pulley * p.efficiency_gear
        if np.any(v["winch_efficiency_scale"] != 1.0):
            drum[DRUM_EFFICIENCY] *= v["winch_efficiency_scale"]
        if np.any(v["winch_coulomb_scale"] != 1.0):
            drum[DRUM_COULOMB] = p.friction_coulomb * v["winch_coulomb_scale"]
        if np.any(v["winch_viscous_scale"] != 1.0):
            drum[DRUM_VISCOUS] = p.friction_viscous * v["winch_viscous_scale"]
        drum[DRUM_STICTION] = (v["winch_stiction_ratio"] - 1.0) * drum[DRUM_COULOMB]
        drum[DRUM_STRIBECK_SPEED] = v["winch_stribeck_speed"]
        # off: the gear the description states (its back-drive efficiency, or none)
        drum[DRUM_BACKDRIVE] = np.where(
            v["winch_backdrive"] >= 0.5,
            drum[DRUM_EFFICIENCY] * v["winch_backdrive_ratio"],
            p.efficiency_backdrive,
        )
        diameter = world.robot.wire.diameter
        width = DRUM_WIDTH
        growth = diameter**2 / (math.pi * width * v["winch_layer_packing"])
        # off: the drum the description states (its law, or a constant radius)
        drum[DRUM_RADIUS_GROWTH] = np.where(
            v["winch_drum_growth"] >= 0.5, growth, p.drum_radius_growth
        )
        h = world.dt / world.substeps
        bandwidth = v["winch_current_bandwidth_hz"]
        drum[DRUM_CURRENT_ALPHA] = np.where(
            np.isinf(bandwidth), 1.0, 1.0 - np.exp(-h * 2.0 * np.pi * np.minimum(bandwidth, 1e12))
        )
        if v["wire_stiffness_scale"] != 1.0:
            wires.kernel_params[P_EA] = wires.params.axial_stiffness * v["wire_stiffness_scale"]
        if not math.isnan(v["wire_damping"]):
            wires.kernel_params[P_DAMPING] = v["wire_damping"]

    def true_environment(self, environment: Environment) -> Environment:
        """The world as it is: each pillar off its nominal (x, y) by ``anchor_offset_pillar``
        along a seeded horizontal direction (its tags and the wires wrapped round it go
        with it; the mission, the drones' tag map and the controller keep the nominal)."""
        size = self.values["anchor_offset_pillar"]
        if size == 0.0 or not environment.pillars:
            return environment
        seed = np.random.SeedSequence(int(self.values["_seed"]), spawn_key=(STREAM_PILLARS,))
        shifts = np.random.default_rng(seed).normal(size=(len(environment.pillars), 2)) * size
        pillars = tuple(
            replace(p, position=np.asarray(p.position, dtype=float) + shift)
            for p, shift in zip(environment.pillars, shifts, strict=True)
        )
        return replace(environment, pillars=pillars)

    def anchor_offset(self, winch: int, kind: str) -> np.ndarray:
        """True - nominal position [m] of the anchor of ``winch`` of type ``kind``."""
        return self.anchor_directions[winch] * self.values[f"anchor_offset_{kind}"]

    def anchor_compliance(self, kind: str) -> float:
        """Compliance [m/N] of an anchor of type ``kind``."""
        return float(self.values[f"anchor_compliance_{kind}"])


#: width of the drum the wire winds on [m] (paper Sec. II-B: 16 mm x 35 mm pulley)
DRUM_WIDTH = 0.035


def draw_plant(
    spec: RealitySpec | str | None, seed: int, num_winches: int, wire: WireParams | None = None
) -> Plant:
    """Draw the plant of ``spec`` (a preset name, or None: ``ideal``) for a run seed.

    ``wire`` (the described wire) gives the non-ideal presets their rope damping from its
    material (:data:`MATERIAL_LOSS_FACTOR`; an unknown material takes polyester's)."""
    if spec is None:
        spec = RealitySpec("ideal")
    elif isinstance(spec, str):
        spec = RealitySpec(spec)
    if spec.preset not in PRESET_DRAWS:
        raise ValueError(f"unknown reality preset {spec.preset!r}; choose {', '.join(PRESETS)}")
    draws = dict(PRESET_DRAWS[spec.preset])
    draws.update(dict(spec.overrides))
    base = int(spec.seed if spec.seed is not None else seed)
    values: dict = {}
    for k, field in enumerate(FIELDS):
        rng = np.random.default_rng(np.random.SeedSequence(base, spawn_key=(STREAM_REALITY, k)))
        size = num_winches if field in _PER_WINCH else 3 if field in _PER_AXIS else 1
        sample = _sample(draws[field], field, rng, size)
        values[field] = sample if size > 1 or field in _PER_WINCH else float(sample[0])
    rng = np.random.default_rng(
        np.random.SeedSequence(base, spawn_key=(STREAM_REALITY, len(FIELDS)))
    )
    directions = rng.normal(size=(num_winches, 3))
    factor = _MATERIAL_DAMPING[spec.preset]
    overridden = {name for name, _ in spec.overrides}
    if factor is not None and wire is not None and "wire_damping" not in overridden:
        loss = MATERIAL_LOSS_FACTOR.get(wire.material.lower(), MATERIAL_LOSS_FACTOR["polyester"])
        EA = wire.axial_stiffness * values["wire_stiffness_scale"]
        values["wire_damping"] = factor * loss * EA / LOSS_FREQUENCY
    values["_overridden"] = bool(spec.overrides)
    values["_seed"] = base
    return Plant(spec.preset, values, directions)


def anchor_kind(world: SimWorld, anchor_in_world: np.ndarray) -> str:
    """``tree``, ``pillar`` or ``frame`` (any other fixed point) for an anchor point."""
    env = world.environment
    x, y = float(anchor_in_world[0]), float(anchor_in_world[1])
    for tree in env.trees:
        if math.hypot(x - tree.position[0], y - tree.position[1]) <= tree.radius + 0.05:
            return "tree"
    for pillar in env.pillars:
        hx, hy = 0.5 * float(pillar.size[0]) + 0.05, 0.5 * float(pillar.size[1]) + 0.05
        if abs(x - pillar.position[0]) <= hx and abs(y - pillar.position[1]) <= hy:
            return "pillar"
    return "frame"


def capstan_capacity(hold: float, mu: float, theta: float) -> float:
    """Largest load [N] a wire wound ``theta`` [rad] holds against a tail tension ``hold``
    [N] with friction ``mu`` (capstan equation ``T_load <= T_hold e^(mu theta)``).

    A square pillar touches the wire only at its corners; each corner turns it by its
    bend angle and the capstan law holds per corner, so over the polyline the
    exponent is ``mu`` times the sum of the bend angles, the winding ``theta``.
    Limits: no hold, no capacity; ``mu`` infinite (the ideal plant), unbounded.
    """
    if hold <= 0.0 or theta <= 0.0:
        return 0.0 if hold <= 0.0 else hold
    if math.isinf(mu):
        return math.inf
    return hold * math.exp(mu * theta)


def with_overrides(spec: RealitySpec, **fields: float) -> RealitySpec:
    """``spec`` with exact values for some fields (tests, scripts)."""
    overrides = dict(spec.overrides) | {k: Draw(float(v)) for k, v in fields.items()}
    return replace(spec, overrides=tuple(overrides.items()))
