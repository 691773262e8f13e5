"""The ``reality:`` section of a mission and ``--reality`` files: which plant a
simulated run draws, apart from the robot description the controller uses.

A reality is a preset (``ideal``, ``nominal``, ``harsh``) with optional
per-parameter overrides. The simulator (:mod:`sim.reality`) holds the presets'
values and draws the plant; this module only reads and checks what a user
writes, so ``cubix_mission`` does not import ``sim``. Forms::

    reality: nominal                  # a preset
    reality: plants/lab.yaml          # a reality file (relative to the mission)
    reality:
      preset: nominal                 # the base (default nominal)
      seed: 3                         # draw seed (default: the mission's seed)
      mass_scale: 1.03                # an exact value
      winch_coulomb_scale: {mean: 1.0, sigma: 0.2}   # a normal draw
      anchor_offset_tree: {low: 0.0, high: 0.1}      # a uniform draw

A reality file holds that same mapping at its top level. Each field and its
meaning are in :data:`FIELDS` and docs/simulator.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from cubix_mission.errors import MissionError
from cubix_mission.yamlio import ProblemList, Reader, load_yaml

__all__ = [
    "PRESETS",
    "FIELDS",
    "Draw",
    "RealitySpec",
    "parse_reality",
    "load_reality_file",
    "reality_from_argument",
]

PRESETS = ("ideal", "nominal", "harsh")

#: field -> (unit, lowest, highest, meaning); each is drawn once per run (per winch
#: for ``winch_*``, per anchor for ``anchor_offset_*``, per axis for ``com_offset``)
FIELDS: dict[str, tuple[str, float, float, str]] = {
    "mass_scale": ("-", 0.5, 2.0, "true body mass / described mass"),
    "com_offset": ("m", -0.05, 0.05, "true CoM - described CoM, per body axis"),
    "inertia_scale": ("-", 0.5, 2.0, "true inertia / described inertia"),
    "payload_mass_scale": ("-", 0.5, 2.0, "true payload mass / described mass"),
    "winch_efficiency_scale": ("-", 0.5, 1.3, "true drive mu_p mu_G / described"),
    "winch_backdrive": ("-", 0.0, 1.0, "1: back-driven gear gives 1/mu_b more tension per amp"),
    "winch_backdrive_ratio": ("-", 0.5, 1.5, "back-drive efficiency mu_b / drive mu"),
    "winch_coulomb_scale": ("-", 0.0, 5.0, "true Coulomb friction / described"),
    "winch_viscous_scale": ("-", 0.0, 5.0, "true viscous friction / described"),
    "winch_stiction_ratio": ("-", 1.0, 3.0, "static / Coulomb friction"),
    "winch_stribeck_speed": ("m/s", 1e-4, 0.1, "speed over which stiction fades"),
    "winch_drum_growth": ("-", 0.0, 1.0, "1: layered drum of the packing; 0: the described"),
    "winch_layer_packing": ("-", 0.5, 1.2, "layer packing (1: square, 1.15: hexagonal)"),
    "winch_current_bandwidth_hz": ("Hz", 10.0, math.inf, "current loop bandwidth (inf: ideal)"),
    "wire_stiffness_scale": ("-", 0.2, 3.0, "true EA / described EA"),
    "wire_damping": ("N s", 0.0, 1000.0, "wire damping per unit strain rate (nan: described)"),
    "anchor_offset_frame": ("m", 0.0, 0.5, "true - nominal anchor, per axis, frame points"),
    "anchor_offset_tree": ("m", 0.0, 0.5, "true - nominal anchor, per axis, trees"),
    "anchor_offset_pillar": ("m", 0.0, 0.5, "true - nominal pillar (x, y) and ties on it"),
    "anchor_compliance_frame": ("m/N", 0.0, 1e-3, "anchor compliance of frame points"),
    "anchor_compliance_tree": ("m/N", 0.0, 1e-3, "anchor compliance of trees"),
    "anchor_compliance_pillar": ("m/N", 0.0, 1e-3, "anchor compliance of pillars"),
    "pillar_friction": ("-", 0.0, math.inf, "wire-on-pillar friction mu (inf: ideal hold)"),
    "drone_hold_force": ("N", 0.0, 5.0, "tail tension a hovering drone holds"),
    "clip_hold_force": ("N", 0.0, 500.0, "tail tension the anchor clip holds once it bites"),
    "wind_speed": ("m/s", 0.0, 20.0, "mean wind outdoors (environments with trees)"),
    "wind_gust": ("m/s", 0.0, 10.0, "gust 1-sigma (Ornstein-Uhlenbeck)"),
    "wind_gust_time": ("s", 0.1, 60.0, "gust correlation time"),
    "odometry_scale_error": ("-", -0.1, 0.1, "tracking-camera scale error"),
    "odometry_jump_rate": ("1/s", 0.0, 1.0, "relocalisation jumps per second"),
    "odometry_jump_size": ("m", 0.0, 0.5, "relocalisation jump 1-sigma per axis"),
}


@dataclass(frozen=True)
class Draw:
    """One parameter's value: exact (``sigma`` 0), normal(``mean``, ``sigma``) clipped
    to the field's range, or uniform [``low``, ``high``] (``low`` not None)."""

    mean: float
    sigma: float = 0.0
    low: float | None = None
    high: float | None = None


@dataclass(frozen=True)
class RealitySpec:
    """A plant choice: ``preset`` with ``overrides`` (field -> :class:`Draw`).

    Attributes:
        preset: one of :data:`PRESETS`.
        overrides: field -> draw, replacing the preset's.
        seed: draw seed; None: the run's seed.
        source: where it was given (``preset``, a file name, ``mission``).
    """

    preset: str = "ideal"
    overrides: tuple[tuple[str, Draw], ...] = ()
    seed: int | None = None
    source: str = "preset"


def _draw(r: Reader, key: str, value) -> Draw | None:
    unit, lo, hi, _ = FIELDS[key]
    u = "" if unit == "-" else unit
    if isinstance(value, dict):
        d = r.sub((*r.path, key), value)
        if "low" in value or "high" in value:
            low = d.number("low", lo=lo, hi=hi, unit=u)
            high = d.number("high", lo=lo, hi=hi, unit=u)
            d.finish()
            if low is None or high is None:
                return None
            if low > high:
                d.error(f"low {low} must be <= high {high}")
                return None
            return Draw(0.5 * (low + high), 0.0, low, high)
        mean = d.number("mean", lo=lo, hi=hi, unit=u)
        sigma = d.number("sigma", 0.0, lo=0.0, hi=1e3, unit=u)
        d.finish()
        return None if mean is None or sigma is None else Draw(mean, sigma)
    if isinstance(value, str) and value in ("inf", "nan"):
        return Draw(float(value))
    number = r.check_number(value, key, lo=lo, hi=hi, unit=u)
    return None if number is None else Draw(number)


def _parse_mapping(r: Reader, source: str) -> RealitySpec | None:
    preset = r.string("preset", "nominal", choices=PRESETS)
    seed = r.number("seed", None, lo=0, hi=2**63 - 1, integer=True)
    overrides = []
    for key in r.data:
        if key in ("preset", "seed"):
            continue
        if key not in FIELDS:
            continue  # finish() reports it with the known keys
        r.raw(key)
        draw = _draw(r, key, r.data[key])
        if draw is not None:
            overrides.append((key, draw))
    known = ", ".join(["preset", "seed", *FIELDS])
    for key in r.data:
        if key not in FIELDS and key not in ("preset", "seed"):
            r.raw(key)
            r.error(f"unknown reality field {key!r}; known: {known}", key)
    r.finish()
    if preset is None:
        return None
    return RealitySpec(preset, tuple(overrides), seed, source)


def load_reality_file(path: str | Path) -> RealitySpec:
    """A reality file (the ``reality:`` mapping at its top level).

    Raises:
        MissionError: every problem, as ``file:line: field: message``.
    """
    doc = load_yaml(path, exc_type=MissionError)
    problems = ProblemList()
    spec = _parse_mapping(Reader(doc, problems), str(path))
    problems.raise_if_any(MissionError)
    if spec is None:  # not reachable: a problem was recorded
        raise MissionError(f"{path}: no reality read")
    return spec


def reality_from_argument(text: str, base_dir: Path = Path(".")) -> RealitySpec:
    """``ideal``, ``nominal``, ``harsh`` or a reality FILE (``--reality`` or ``reality:``)."""
    if text in PRESETS:
        return RealitySpec(text, source="preset")
    path = Path(text) if Path(text).is_absolute() else base_dir / text
    if not path.is_file():
        raise MissionError(
            f"reality {text!r} is neither a preset ({', '.join(PRESETS)}) nor a file"
        )
    return load_reality_file(path)


def parse_reality(r: Reader, base_dir: Path = Path(".")) -> RealitySpec | None:
    """The mission's optional ``reality:`` section (None when absent)."""
    if not r.has("reality"):
        return None
    value = r.raw("reality")
    if isinstance(value, str):
        try:
            return reality_from_argument(value, base_dir)
        except MissionError as e:
            r.error(str(e), "reality")
            return None
    section = r.section("reality")
    return None if section is None else _parse_mapping(section, "mission")
