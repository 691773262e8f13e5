"""The environment a mission runs in: ground, frames, trees, pillars, platforms, payloads.

These are plain frozen dataclasses in SI units, in the ``world`` frame (z up,
origin on the ground). The mission loader builds them from YAML; the simulator
builds its world from them; the preflight check and the log's ``/scene`` read
them. Nothing here imports the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Ground",
    "AnchorPoint",
    "Frame",
    "Tree",
    "AprilTagPlacement",
    "Pillar",
    "Platform",
    "Payload",
    "Environment",
]


@dataclass(frozen=True)
class Ground:
    """Horizontal ground plane.

    Attributes:
        height: z of the ground [m].
        friction: Coulomb friction coefficient against the cube and boxes [-].
        stiffness: contact penalty stiffness [N/m].
        damping: contact damping [N s/m].
    """

    height: float = 0.0
    friction: float = 0.6
    stiffness: float = 2.0e5
    damping: float = 2.0e3


@dataclass(frozen=True)
class AnchorPoint:
    """A named point wires can be tied to (a frame corner, a hook) [m]."""

    name: str
    position: np.ndarray


@dataclass(frozen=True)
class Frame:
    """A rectangular frame (the 1 m cube of the paper's first experiment).

    Attributes:
        name: frame name.
        origin: centre of the frame's base [m].
        size: (x, y, z) extents [m].
        anchors: named anchor points on the frame [m, world].
    """

    name: str
    origin: np.ndarray
    size: np.ndarray
    anchors: tuple[AnchorPoint, ...] = ()


@dataclass(frozen=True)
class Tree:
    """A tree trunk: vertical cylinder.

    Attributes:
        name: tree name.
        position: (x, y) of the trunk axis [m].
        radius: trunk radius [m].
        height: trunk height [m].
        anchors: named tie points (e.g. ``high``, ``low``) [m, world].
    """

    name: str
    position: np.ndarray
    radius: float
    height: float
    anchors: tuple[AnchorPoint, ...] = ()


@dataclass(frozen=True)
class AprilTagPlacement:
    """An AprilTag (36h11) on a pillar face.

    Attributes:
        tag_id: tag id in the 36h11 family.
        face: ``+x``, ``-x``, ``+y`` or ``-y`` (pillar frame = world axes).
        size: black-border edge length [m].
        height: z of the tag centre [m, world].
        offset: horizontal offset along the face from its centre [m].
    """

    tag_id: int
    face: str
    size: float
    height: float
    offset: float = 0.0


@dataclass(frozen=True)
class Pillar:
    """A rectangular pillar, standing or hanging from a ceiling.

    Attributes:
        name: pillar name.
        position: (x, y) of the pillar axis [m].
        size: (x, y) cross-section [m] (paper: 0.35 x 0.70).
        z_bottom, z_top: vertical extent [m].
        tags: AprilTags on its faces.
    """

    name: str
    position: np.ndarray
    size: np.ndarray
    z_bottom: float
    z_top: float
    tags: tuple[AprilTagPlacement, ...] = ()


@dataclass(frozen=True)
class Platform:
    """A box-shaped stand or table whose top the cube and payloads can rest on.

    Attributes:
        name: platform name.
        center: centre of the top face [m].
        size: (x, y) extent of the top [m].
    """

    name: str
    center: np.ndarray
    size: np.ndarray

    @property
    def top(self) -> float:
        return float(self.center[2])


@dataclass(frozen=True)
class Payload:
    """A box payload that can be hooked under the cube.

    Attributes:
        name: payload name.
        position: initial centre [m].
        size: (x, y, z) box size [m].
        mass: [kg].
        hook_offset_in_body: where the box centre sits in the body frame once
            hooked [m] (below the cube).
    """

    name: str
    position: np.ndarray
    size: np.ndarray
    mass: float
    hook_offset_in_body: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -0.23]))

    @property
    def inertia_about_com(self) -> np.ndarray:
        """Uniform box inertia [kg m^2]."""
        x, y, z = self.size
        m = self.mass
        return np.diag([m * (y * y + z * z), m * (x * x + z * z), m * (x * x + y * y)]) / 12.0


@dataclass(frozen=True)
class Environment:
    """Everything around the robot."""

    ground: Ground = field(default_factory=Ground)
    frames: tuple[Frame, ...] = ()
    trees: tuple[Tree, ...] = ()
    pillars: tuple[Pillar, ...] = ()
    platforms: tuple[Platform, ...] = ()
    payloads: tuple[Payload, ...] = ()
    ceiling: float | None = None

    def anchor_points(self) -> dict[str, np.ndarray]:
        """All named anchor points as ``"<owner>.<anchor>" -> position`` [m]."""
        out: dict[str, np.ndarray] = {}
        for owner in (*self.frames, *self.trees):
            for a in owner.anchors:
                out[f"{owner.name}.{a.name}"] = np.asarray(a.position, dtype=float)
        return out

    def payload(self, name: str) -> Payload:
        for p in self.payloads:
            if p.name == name:
                return p
        raise KeyError(name)

    def to_dict(self) -> dict:
        """Plain-data form for logs."""

        def conv(x):
            if isinstance(x, np.ndarray):
                return x.tolist()
            if isinstance(x, tuple | list):
                return [conv(v) for v in x]
            if hasattr(x, "__dataclass_fields__"):
                return {k: conv(getattr(x, k)) for k in x.__dataclass_fields__}
            return x

        return conv(self)
