"""Robot description: geometry, mass properties, winches and wires, from YAML.

The shipped description is ``cubix_mission/data/cubix.yaml`` (``load_robot("cubix")``).
Values from the paper and the assumptions behind the others are documented in
that file and in ``docs/robot.md``. Every field is validated at load time and a
bad value is reported with file, line and field path.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from cubix_mission.errors import ConfigError
from cubix_mission.spatial import matrix_from_rpy, transform_from
from cubix_mission.yamlio import ProblemList, Reader, YamlDocument, load_yaml

__all__ = ["WinchParams", "WireParams", "Robot", "load_robot", "robot_from_document"]


@dataclass(frozen=True)
class WinchParams:
    """One wire-winding winch (motor, planetary gear, drum). SI units.

    Attributes:
        max_continuous_tension: rated continuous wire tension [N] (paper: 180).
        winding_speed: unloaded winding speed at full current [m/s] (paper: 0.242).
        wire_capacity: wire on the drum [m] (paper: 5.3).
        torque_constant: K_t [N m/A] (paper: 0.014).
        gear_ratio: G (paper: 53).
        drum_radius: r [m] (paper: 0.008).
        efficiency_pulley: mu_p, drum and relay pulleys.
        efficiency_gear: mu_G, planetary gear head.
        rotor_inertia: motor rotor [kg m^2], seen through G^2 at the drum.
        drum_inertia: drum on the output shaft [kg m^2].
        friction_coulomb: shaft friction expressed at the wire [N].
        friction_viscous: viscous friction at the wire [N s/m].
        current_limit: motor driver current limit [A].
        winding_resistance: motor terminal resistance [Ohm].
        supply_voltage: effective voltage available at the motor [V].
        drum_radius_growth: ``c`` [m^2 per m of wound wire] of the layered drum,
            ``r(w) = sqrt(r^2 + c w)`` with ``w`` the wound wire (0: a constant radius);
            ``c = d^2 / (pi b eta)`` for a wire of diameter ``d`` wound on a drum ``b``
            wide, turns packed with ``eta`` (:meth:`radius_at`).
        efficiency_backdrive: ``mu_b`` [-] of pulleys and gear back-driven (paying out
            under load): the wire then pulls ``G K_t i / (r mu_b)``, where driving it
            feels ``mu_p mu_G G K_t i / r`` (0: the same gain both ways).
    """

    max_continuous_tension: float
    winding_speed: float
    wire_capacity: float
    torque_constant: float
    gear_ratio: float
    drum_radius: float
    efficiency_pulley: float
    efficiency_gear: float
    rotor_inertia: float
    drum_inertia: float
    friction_coulomb: float
    friction_viscous: float
    current_limit: float
    winding_resistance: float
    supply_voltage: float
    drum_radius_growth: float = 0.0
    efficiency_backdrive: float = 0.0

    def radius_at(self, paid_out: float | np.ndarray) -> float | np.ndarray:
        """Drum radius [m] with ``paid_out`` [m] of the wire off the drum: the wire
        still wound, ``w = wire_capacity - paid_out``, lies in layers,
        ``r = sqrt(drum_radius^2 + drum_radius_growth w)``."""
        wound = np.maximum(self.wire_capacity - np.asarray(paid_out, dtype=float), 0.0)
        return np.sqrt(self.drum_radius**2 + self.drum_radius_growth * wound)

    @property
    def amps_per_newton(self) -> float:
        """Paper eq. 3 factor ``r / (mu_p mu_G G K_t)`` [A/N] at the bare drum radius
        (the whole wire paid out; :meth:`radius_at` scales it on a fuller drum)."""
        return self.drum_radius / (
            self.efficiency_pulley * self.efficiency_gear * self.gear_ratio * self.torque_constant
        )

    @property
    def inertia_at_wire(self) -> float:
        """Rotor and drum inertia reflected to the wire, ``(J_m G^2 + J_d) / r^2`` [kg]."""
        return (self.rotor_inertia * self.gear_ratio**2 + self.drum_inertia) / self.drum_radius**2

    @property
    def max_current_tension(self) -> float:
        """Stall tension at the current limit [N]."""
        return self.current_limit / self.amps_per_newton


@dataclass(frozen=True)
class WireParams:
    """The wire (paper: Vectran, about 1.0 mm, 1000 N breaking strength).

    Attributes:
        material: name, informational.
        diameter: [m].
        breaking_strength: [N].
        axial_stiffness: EA [N]; the stiffness of a free length L is EA / L [N/m].
        axial_damping: material damping per unit strain rate [N s]; the damping
            of a free length L is axial_damping / L [N s/m].
    """

    material: str
    diameter: float
    breaking_strength: float
    axial_stiffness: float
    axial_damping: float


@dataclass(frozen=True)
class Robot:
    """A CubiX robot: rigid cube body with ``num_winches`` wire exits.

    Attributes:
        name: description name.
        size: cube edge [m].
        mass: body mass [kg].
        com_in_body: centre of mass in the body frame [m].
        inertia_about_com: 3x3 inertia about the CoM in body axes [kg m^2].
        exit_points_in_body: (n, 3) wire exit points in the body frame [m].
        winch: winch parameters (all winches alike).
        wire: wire parameters.
        f_min: lowest commanded tension [N].
        f_max: highest commanded tension [N].
        transform_camera_to_body: 4x4 pose of the tracking camera in the body frame.
        source: where the description came from.
    """

    name: str
    size: float
    mass: float
    com_in_body: np.ndarray
    inertia_about_com: np.ndarray
    exit_points_in_body: np.ndarray
    winch: WinchParams
    wire: WireParams
    f_min: float
    f_max: float
    transform_camera_to_body: np.ndarray = field(default_factory=lambda: np.eye(4))
    source: str = "<memory>"

    @property
    def num_winches(self) -> int:
        return int(self.exit_points_in_body.shape[0])

    @property
    def corners_in_body(self) -> np.ndarray:
        """The 8 cube corners in the body frame [m] (contact points)."""
        h = 0.5 * self.size
        return np.array(
            [[sx * h, sy * h, sz * h] for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)]
        )

    def with_overrides(self, **changes: Any) -> Robot:
        """A copy with fields replaced (``winch=replace(robot.winch, ...)`` etc.)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form for logs (metadata)."""
        from dataclasses import asdict

        return {
            "name": self.name,
            "source": self.source,
            "size": self.size,
            "mass": self.mass,
            "com_in_body": self.com_in_body.tolist(),
            "inertia_about_com": self.inertia_about_com.tolist(),
            "exit_points_in_body": self.exit_points_in_body.tolist(),
            "winch": asdict(self.winch),
            "wire": asdict(self.wire),
            "f_min": self.f_min,
            "f_max": self.f_max,
            "transform_camera_to_body": self.transform_camera_to_body.tolist(),
        }


def _shipped_path(name: str) -> Path | None:
    ref = resources.files("cubix_mission") / "data" / f"{name}.yaml"
    return Path(str(ref)) if ref.is_file() else None


def load_robot(name_or_path: str | Path = "cubix", **overrides: Any) -> Robot:
    """Load a robot description by shipped name (``"cubix"``) or file path.

    Args:
        name_or_path: shipped description name or a YAML file path.
        **overrides: fields of :class:`Robot` to replace after loading.

    Raises:
        ConfigError: unknown name, unreadable file or invalid values (all listed,
            each with file, line and field).
    """
    path = Path(name_or_path)
    if not path.suffix:
        shipped = _shipped_path(str(name_or_path))
        if shipped is None:
            raise ConfigError(
                f"unknown robot description {str(name_or_path)!r}: not a shipped name "
                f"(choices: cubix) and not a file path ending in .yaml"
            )
        path = shipped
    doc = load_yaml(path, exc_type=ConfigError)
    robot = robot_from_document(doc)
    return robot.with_overrides(**overrides) if overrides else robot


def robot_from_document(doc: YamlDocument, problems: ProblemList | None = None) -> Robot:
    """Build and validate a :class:`Robot` from a parsed YAML document."""
    own = problems is None
    problems = problems if problems is not None else ProblemList()
    r = Reader(doc, problems)
    name = r.string("name", "robot")

    body = r.section("body")
    size = mass = com = inertia = None
    if body is not None:
        size = body.number("size", lo=0.0, lo_open=True, unit="m")
        mass = body.number("mass", lo=0.0, lo_open=True, unit="kg")
        com = body.vector("com_in_body", 3, [0.0, 0.0, 0.0], unit="m")
        inertia = body.custom("inertia_about_com", _inertia)
        body.finish()

    exits = r.custom("exit_points_in_body", _exit_points)
    if exits is not None and size is not None:
        bad = np.where(np.abs(exits) > 0.5 * size + 1e-9)[0]
        if bad.size:
            r.error(
                f"exit point {int(bad[0])} lies outside the {size} m cube", "exit_points_in_body"
            )

    winch = _read_dataclass(
        r,
        "winch",
        WinchParams,
        positive=True,
        fractions=("efficiency_pulley", "efficiency_gear"),
        zero_ok=("drum_radius_growth", "efficiency_backdrive"),
    )
    wire = _read_dataclass(r, "wire", WireParams, positive=True)

    f_min = f_max = None
    tension = r.section("tension")
    if tension is not None:
        f_min = tension.number("f_min", lo=0.0, unit="N")
        f_max = tension.number("f_max", lo=0.0, lo_open=True, unit="N")
        if f_min is not None and f_max is not None and f_min >= f_max:
            tension.error(f"f_min ({f_min} N) must be below f_max ({f_max} N)", "f_min")
        if f_max is not None and wire is not None and f_max >= wire.breaking_strength:
            tension.error(
                f"f_max ({f_max} N) must be below the wire's breaking strength "
                f"({wire.breaking_strength} N)",
                "f_max",
            )
        tension.finish()

    transform_camera = np.eye(4)
    cam = r.section("camera", required=False)
    if cam is not None:
        pos = cam.vector("position_in_body", 3, [0.0, 0.0, 0.0], unit="m")
        rpy = cam.vector("rpy_deg", 3, [0.0, 0.0, 0.0], unit="deg")
        cam.finish()
        if pos is not None and rpy is not None:
            transform_camera = transform_from(matrix_from_rpy(np.radians(rpy)), pos)
    r.finish()

    if own:
        problems.raise_if_any(ConfigError)
    if problems:
        # Caller collects; return a placeholder so it can keep checking.
        return _placeholder()
    return Robot(
        name=name,
        size=size,
        mass=mass,
        com_in_body=np.asarray(com, dtype=float),
        inertia_about_com=inertia,
        exit_points_in_body=exits,
        winch=winch,
        wire=wire,
        f_min=f_min,
        f_max=f_max,
        transform_camera_to_body=transform_camera,
        source=doc.file,
    )


def _placeholder() -> Robot:
    """A stand-in while problems are collected (never run: the caller raises them)."""
    ones = {f: (1.0 if f != "material" else "") for f in WinchParams.__dataclass_fields__}
    winch = WinchParams(**ones)
    wire = WireParams(
        **{f: (1.0 if f != "material" else "") for f in WireParams.__dataclass_fields__}
    )
    return Robot(
        "invalid", 1.0, 1.0, np.zeros(3), np.eye(3), np.zeros((1, 3)), winch, wire, 0.0, 1.0
    )


def _read_dataclass(r: Reader, key: str, cls, *, positive: bool, fractions=(), zero_ok=()):
    """Every field of ``cls`` from the required section ``key``: the robot's numbers live
    in its YAML only (a missing one is an error naming it, never a silent default)."""
    section = r.section(key)
    if section is None:
        return None
    values = {}
    for f in cls.__dataclass_fields__.values():
        if f.type in ("str", str):
            values[f.name] = section.string(f.name)
        elif f.name in fractions:
            values[f.name] = section.number(f.name, lo=0.0, lo_open=True, hi=1.0)
        elif f.name in zero_ok:
            values[f.name] = section.number(f.name, lo=0.0)
        else:
            values[f.name] = section.number(f.name, lo=0.0, lo_open=positive)
    section.finish()
    if any(v is None for v in values.values()):
        return None
    return cls(**values)


def _inertia(value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=float) if _is_matrix(value) else None
    if arr is None or arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"expected a 3x3 matrix of finite numbers [kg m^2], got {value!r}")
    if not np.allclose(arr, arr.T, atol=1e-12):
        raise ConfigError("inertia matrix must be symmetric")
    eig = np.linalg.eigvalsh(arr)
    if eig.min() <= 0.0:
        raise ConfigError(f"inertia matrix must be positive definite; eigenvalues {eig.tolist()}")
    a, b, c = sorted(eig)
    if c > a + b + 1e-9:
        raise ConfigError(
            f"principal moments {eig.tolist()} violate the triangle inequality (not a real body)"
        )
    return arr


def _is_matrix(value: Any) -> bool:
    return (
        isinstance(value, list)
        and all(isinstance(row, list) for row in value)
        and all(
            isinstance(x, int | float) and not isinstance(x, bool) for row in value for x in row
        )
    )


def _exit_points(value: Any) -> np.ndarray:
    if not _is_matrix(value) or not value or any(len(row) != 3 for row in value):
        raise ConfigError(f"expected a list of [x, y, z] points [m], got {value!r}")
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ConfigError("exit points must be finite")
    if len(arr) > 16:
        raise ConfigError(f"at most 16 winches are supported, got {len(arr)}")
    for i in range(len(arr)):
        for j in range(i):
            if np.linalg.norm(arr[i] - arr[j]) < 1e-6:
                raise ConfigError(f"exit points {j} and {i} coincide at {arr[i].tolist()}")
    return arr
