"""Penalty contact of body points with the ground and platform tops; resting payload boxes.

Contact points are the cube's 8 corners (``Robot.corners_in_body``) plus, while a
payload is hooked, the payload box's 8 corners. Surfaces are the ground plane
(``Ground.height``) and the tops of ``Environment.platforms`` (a point touches a
top when its (x, y) lies within the top's extent and it is at most
``PLATFORM_DEPTH`` below it; platform sides are not modelled). All normals are
``+z``. For a point ``k`` at penetration ``delta_k > 0`` with velocity ``u_k``:

.. math::

    F_{n,k} = \\max(0,\\; k_c \\delta_k - c_c u_{k,z}), \\qquad
    F_{t,k} = -\\mu F_{n,k} \\frac{u_{k,t}}{\\sqrt{|u_{k,t}|^2 + \\epsilon^2}}

with ``k_c, c_c, mu`` from :class:`cubix_mission.environment.Ground` (the same
values for platform tops) and the regularisation band ``epsilon`` (default
1 mm/s). The contact is returned as scalar dampers along Jacobian rows (normal
and two tangents per point) so that the integrator treats normal damping and
friction implicitly: with ``c_c`` = 2 kN s/m per corner the contact would be
unstable at 1 ms if explicit. Static penetration of the shipped cube on four
corners is ``m g / (4 k_c)`` = 0.055 mm.

Free (unhooked) payload boxes do not collide with the robot; they rest on the
highest surface below their centre and, when released in the air, drop onto
it in free fall (kinematically, keeping their yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cubix_mission.environment import Environment
from cubix_mission.spatial import matrix_from_rpy, rpy_from_matrix

__all__ = ["PLATFORM_DEPTH", "Surfaces", "ContactRows", "ContactModel", "FreeBox"]

Array = NDArray[np.float64]

#: How far below a platform top a point still counts as touching it [m].
PLATFORM_DEPTH = 0.05


class Surfaces:
    """The ground and the platform tops of an environment."""

    def __init__(self, environment: Environment) -> None:
        self.ground = environment.ground
        self.names = ("ground", *(p.name for p in environment.platforms))
        plats = environment.platforms
        self._lo = np.array([np.asarray(p.center[:2]) - 0.5 * np.asarray(p.size) for p in plats])
        self._hi = np.array([np.asarray(p.center[:2]) + 0.5 * np.asarray(p.size) for p in plats])
        self._top = np.array([p.top for p in plats])
        self.flat = not plats  #: ground only
        #: highest surface [m]: points above it cannot touch anything
        self.highest = max([float(self.ground.height), *self._top.tolist()])

    def support(self, points_in_world: Array) -> tuple[Array, Array]:
        """Height of the surface each point rests on or penetrates, and its index.

        Args:
            points_in_world: (n, 3) [m].

        Returns:
            ``(height [m], surface index into names)``, each (n,): the highest
            platform top that contains the point's (x, y) and lies at most
            ``PLATFORM_DEPTH`` above it; else the ground.
        """
        n = points_in_world.shape[0]
        height = np.full(n, float(self.ground.height))
        index = np.zeros(n, dtype=np.int64)
        if self._top.size:
            xy, z = points_in_world[:, None, :2], points_in_world[:, 2:3]
            inside = np.all((xy >= self._lo) & (xy <= self._hi), axis=2)
            candidate = inside & (self._top <= z + PLATFORM_DEPTH)
            tops = np.where(candidate, self._top, -np.inf)
            best = np.argmax(tops, axis=1)
            best_top = tops[np.arange(n), best]
            higher = best_top > height
            height = np.where(higher, best_top, height)
            index = np.where(higher, best + 1, index)
        return height, index


@dataclass
class ContactRows:
    """The active contacts of one state as scalar dampers (see :mod:`sim.world`).

    Attributes:
        rows: (3 n, 6) Jacobian rows in twist space (normal, tangent x, tangent y
            per active point); ``rows @ xi`` is the rate each damper resists.
        coefficients: (3 n,) damping per row [N s/m].
        forces: (3 n,) explicit force magnitudes; generalized force ``-rows^T forces``.
        clamped: (3 n,) rows whose force must stay >= 0 (the normals).
        groups: (3 n,) contact index of each row, to drop a point whole.
        surfaces: (n,) surface index of each active point.
        points: (n,) index of each active point in the point list.
    """

    rows: Array
    coefficients: Array
    forces: Array
    clamped: Array
    groups: Array
    surfaces: Array
    points: Array


class ContactModel:
    """Penalty contact against :class:`Surfaces` (module docstring).

    Args:
        surfaces: ground and platform tops.
        friction_band: tangential regularisation ``epsilon`` [m/s].
    """

    def __init__(self, surfaces: Surfaces, *, friction_band: float = 1e-3) -> None:
        self.surfaces = surfaces
        g = surfaces.ground
        self.stiffness = g.stiffness
        self.damping = g.damping
        self.friction = g.friction
        self.friction_scale = 1.0  #: fault hook: multiplier on mu
        self.friction_band = friction_band

    def compute(
        self, R: Array, p: Array, twist: Array, points_in_body: Array
    ) -> ContactRows | None:
        """Contacts of ``points_in_body`` at pose ``(R, p)`` and twist; None if none touch."""
        lever = points_in_body @ R.T
        points = lever + p
        if self.surfaces.flat:  # ground only: no support search
            depth = self.surfaces.ground.height - points[:, 2]
            surface = None
        else:
            height, surface = self.surfaces.support(points)
            depth = height - points[:, 2]
        touching = np.flatnonzero(depth > 0.0)
        if touching.size == 0:
            return None
        # Few points touch: plain Python floats are faster than many tiny array ops.
        vx, vy, vz, wx, wy, wz = twist.tolist()
        k, c = self.stiffness, self.damping
        mu = self.friction * self.friction_scale
        eps2 = self.friction_band**2
        rows, coefficients, forces, kept = [], [], [], []
        for i, (rx, ry, rz), delta in zip(
            touching.tolist(), lever[touching].tolist(), depth[touching].tolist(), strict=True
        ):
            ux = vx + wy * rz - wz * ry  # point velocity u = v + omega x r
            uy = vy + wz * rx - wx * rz
            uz = vz + wx * ry - wy * rx
            normal = k * delta - c * uz
            if normal <= 0.0:  # separating faster than the spring pushes
                continue
            d_t = mu * normal / math.sqrt(ux * ux + uy * uy + eps2)
            # normal rate d(delta)/dt = -u_z: row -[e_z, r x e_z]; tangents [e_x, r x e_x], ...
            rows += (
                (0.0, 0.0, -1.0, -ry, rx, 0.0),
                (1.0, 0.0, 0.0, 0.0, rz, -ry),
                (0.0, 1.0, 0.0, -rz, 0.0, rx),
            )
            coefficients += (c, d_t, d_t)
            forces += (normal, d_t * ux, d_t * uy)
            kept.append(i)
        n = len(kept)
        if n == 0:
            return None
        idx = np.array(kept)
        clamped = np.zeros(3 * n, dtype=bool)
        clamped[0::3] = True
        return ContactRows(
            np.array(rows),
            np.array(coefficients),
            np.array(forces),
            clamped,
            np.repeat(np.arange(n), 3),
            np.zeros(n, dtype=np.int64) if surface is None else surface[idx],
            idx,
        )


class FreeBox:
    """A payload box that is not hooked: at rest on a surface, or dropping onto one.

    Args:
        name: payload name.
        size: (x, y, z) box size [m].
        position: centre [m, world].
        yaw: heading [rad].
    """

    def __init__(self, name: str, size: Array, position: Array, yaw: float = 0.0) -> None:
        self.name = name
        self.size = np.asarray(size, dtype=float)
        self.position = np.asarray(position, dtype=float).copy()
        self.yaw = float(yaw)
        self.vertical_velocity = 0.0
        self.resting = False

    @classmethod
    def released(cls, name: str, size: Array, transform_box_to_world: Array) -> FreeBox:
        """A box let go at a pose; it keeps its yaw and settles level."""
        yaw = float(rpy_from_matrix(transform_box_to_world[:3, :3])[2])
        return cls(name, size, transform_box_to_world[:3, 3], yaw)

    @property
    def rotation(self) -> Array:
        return matrix_from_rpy([0.0, 0.0, self.yaw])

    def step(self, dt: float, surfaces: Surfaces, gravity: float) -> None:
        """Advance the drop by ``dt`` [s]; lands (inelastically) on the surface below."""
        if self.resting:
            return
        half = 0.5 * self.size[2]
        support = self._support(surfaces)
        self.vertical_velocity -= gravity * dt
        self.position[2] += self.vertical_velocity * dt
        if self.position[2] - half <= support:
            self.position[2] = support + half
            self.vertical_velocity = 0.0
            self.resting = True

    def _support(self, surfaces: Surfaces) -> float:
        bottom_center = self.position - np.array([0.0, 0.0, 0.5 * self.size[2]])
        return float(surfaces.support(bottom_center[None, :])[0][0])

    def settle(self, surfaces: Surfaces) -> None:
        """Put the box at once on the surface below its centre (used at start-up)."""
        self.position[2] = self._support(surfaces) + 0.5 * self.size[2]
        self.vertical_velocity = 0.0
        self.resting = True

    @property
    def bottom(self) -> float:
        return float(self.position[2] - 0.5 * self.size[2])


def box_corners(size: Array, center_in_body: Array) -> Array:
    """The 8 corners of an axis-aligned box in the body frame (8, 3) [m]."""
    h = 0.5 * np.asarray(size, dtype=float)
    signs = np.array([[sx, sy, sz] for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)])
    return signs * h + np.asarray(center_in_body, dtype=float)
