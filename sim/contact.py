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

The numerics are compiled (``numba``): :func:`compute_support` and
:func:`compute_contacts`, called by the physics step (:mod:`sim.physics_kernel`);
:class:`Surfaces` and :class:`ContactModel` hold their parameters as arrays.

Free (unhooked) payload boxes do not collide with the robot; they rest on the
highest surface below their centre and, when released in the air, drop onto
it in free fall (kinematically, keeping their yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cubix_mission.environment import Environment
from cubix_mission.spatial import matrix_from_rpy, rpy_from_matrix

__all__ = [
    "PLATFORM_DEPTH",
    "Surfaces",
    "ContactRows",
    "ContactModel",
    "FreeBox",
    "compute_support",
    "compute_contacts",
]

Array = NDArray[np.float64]

#: How far below a platform top a point still counts as touching it [m].
PLATFORM_DEPTH = 0.05

#: entries of ``ContactModel.kernel_params``: ground height [m], stiffness [N/m], damping
#: [N s/m], friction coefficient, fault factor on it, friction band [m/s], highest surface
#: [m], platform depth [m], bounding radius of the contact points [m], onset debounce [s]
(
    C_GROUND, C_STIFFNESS, C_DAMPING, C_FRICTION, C_FRICTION_SCALE, C_BAND, C_HIGHEST,
    C_DEPTH, C_RADIUS, C_DEBOUNCE,
) = range(10)  # fmt: skip
NUM_CONTACT_PARAMS = 10


@njit(cache=True)
def compute_support(x, y, z, ground, platforms, depth):
    """Height of the surface a point rests on or penetrates, and its surface index.

    ``platforms`` (P, 5): ``x_lo, y_lo, x_hi, y_hi, top`` per platform. The highest
    top that contains ``(x, y)`` and lies at most ``depth`` above ``z``; else the
    ground (index 0; platform ``j`` is index ``j + 1``).
    """
    height, index = ground, 0
    best, best_j = -np.inf, -1
    for j in range(platforms.shape[0]):
        top = platforms[j, 4]
        inside = platforms[j, 0] <= x <= platforms[j, 2] and platforms[j, 1] <= y <= platforms[j, 3]
        if inside and top <= z + depth and top > best:
            best, best_j = top, j
    if best_j >= 0 and best > height:
        height, index = best, best_j + 1
    return height, index


@njit(cache=True)
def compute_contacts(R, p, twist, points, params, platforms, rows, coefficients, forces, which):
    """The contacts of ``points`` (n, 3, body) at pose ``(R, p)`` and ``twist``.

    Writes, for each acting point ``a`` (in point order), the Jacobian rows
    ``rows[3a:3a+3]`` (normal, tangent x, tangent y; ``rows @ xi`` is the rate
    each damper resists), their ``coefficients`` [N s/m] and explicit ``forces``
    [N] (generalized force ``-rows^T forces``), and ``which[a] = (point index,
    surface index)``. Returns the number of acting points.
    """
    vx, vy, vz, wx, wy, wz = twist[0], twist[1], twist[2], twist[3], twist[4], twist[5]
    k, c = params[C_STIFFNESS], params[C_DAMPING]
    mu = params[C_FRICTION] * params[C_FRICTION_SCALE]
    eps2 = params[C_BAND] ** 2
    ground = params[C_GROUND]
    n = 0
    for i in range(points.shape[0]):
        bx, by, bz = points[i, 0], points[i, 1], points[i, 2]
        rx = R[0, 0] * bx + R[0, 1] * by + R[0, 2] * bz
        ry = R[1, 0] * bx + R[1, 1] * by + R[1, 2] * bz
        rz = R[2, 0] * bx + R[2, 1] * by + R[2, 2] * bz
        z = rz + p[2]
        if platforms.shape[0] == 0:  # ground only: no support search
            height, surface = ground, 0
        else:
            height, surface = compute_support(
                rx + p[0], ry + p[1], z, ground, platforms, params[C_DEPTH]
            )
        delta = height - z
        if not delta > 0.0:
            continue
        ux = vx + wy * rz - wz * ry  # point velocity u = v + omega x r
        uy = vy + wz * rx - wx * rz
        uz = vz + wx * ry - wy * rx
        normal = k * delta - c * uz
        if normal <= 0.0:  # separating faster than the spring pushes
            continue
        d_t = mu * normal / math.sqrt(ux * ux + uy * uy + eps2)
        # normal rate d(delta)/dt = -u_z: row -[e_z, r x e_z]; tangents [e_x, r x e_x], ...
        j = 3 * n
        rows[j, 0], rows[j, 1], rows[j, 2] = 0.0, 0.0, -1.0
        rows[j, 3], rows[j, 4], rows[j, 5] = -ry, rx, 0.0
        rows[j + 1, 0], rows[j + 1, 1], rows[j + 1, 2] = 1.0, 0.0, 0.0
        rows[j + 1, 3], rows[j + 1, 4], rows[j + 1, 5] = 0.0, rz, -ry
        rows[j + 2, 0], rows[j + 2, 1], rows[j + 2, 2] = 0.0, 1.0, 0.0
        rows[j + 2, 3], rows[j + 2, 4], rows[j + 2, 5] = -rz, 0.0, rx
        coefficients[j], coefficients[j + 1], coefficients[j + 2] = c, d_t, d_t
        forces[j], forces[j + 1], forces[j + 2] = normal, d_t * ux, d_t * uy
        which[n, 0], which[n, 1] = i, surface
        n += 1
    return n


class Surfaces:
    """The ground and the platform tops of an environment.

    :attr:`platforms` (P, 5) holds ``x_lo, y_lo, x_hi, y_hi, top`` per platform.
    """

    def __init__(self, environment: Environment) -> None:
        self.ground = environment.ground
        self.names = ("ground", *(p.name for p in environment.platforms))
        self.platforms = np.zeros((len(environment.platforms), 5))
        for j, plat in enumerate(environment.platforms):
            center, half = np.asarray(plat.center, dtype=float), 0.5 * np.asarray(plat.size)
            self.platforms[j, :2] = center[:2] - half
            self.platforms[j, 2:4] = center[:2] + half
            self.platforms[j, 4] = plat.top
        self.flat = not environment.platforms  #: ground only
        #: highest surface [m]: points above it cannot touch anything
        self.highest = max([float(self.ground.height), *self.platforms[:, 4].tolist()])

    def support(self, points_in_world: Array) -> tuple[Array, Array]:
        """Height of the surface each point rests on or penetrates, and its index.

        Args:
            points_in_world: (n, 3) [m].

        Returns:
            ``(height [m], surface index into names)``, each (n,): the highest
            platform top that contains the point's (x, y) and lies at most
            ``PLATFORM_DEPTH`` above it; else the ground.
        """
        pts = np.asarray(points_in_world, dtype=float)
        height, index = np.empty(len(pts)), np.empty(len(pts), dtype=np.int64)
        ground = float(self.ground.height)
        for k, (x, y, z) in enumerate(pts.tolist()):
            height[k], index[k] = compute_support(x, y, z, ground, self.platforms, PLATFORM_DEPTH)
        return height, index


@dataclass
class ContactRows:
    """The active contacts of one state as scalar dampers (see :mod:`sim.world`).

    Attributes:
        rows: (3 n, 6) Jacobian rows in twist space (normal, tangent x, tangent y
            per active point); ``rows @ xi`` is the rate each damper resists.
        coefficients: (3 n,) damping per row [N s/m].
        forces: (3 n,) explicit force magnitudes; generalized force ``-rows^T forces``.
        surfaces: (n,) surface index of each active point.
        points: (n,) index of each active point in the point list.
    """

    rows: Array
    coefficients: Array
    forces: Array
    surfaces: Array
    points: Array


class ContactModel:
    """Penalty contact against :class:`Surfaces` (module docstring).

    Args:
        surfaces: ground and platform tops.
        friction_band: tangential regularisation ``epsilon`` [m/s].
        debounce: a surface must be free this long before a new touch is an
            onset event [s].
    """

    def __init__(
        self, surfaces: Surfaces, *, friction_band: float = 1e-3, debounce: float = 0.05
    ) -> None:
        self.surfaces = surfaces
        g = surfaces.ground
        self.stiffness = g.stiffness
        self.damping = g.damping
        self.friction = g.friction
        self.friction_band = friction_band
        k = self.kernel_params = np.zeros(NUM_CONTACT_PARAMS)
        k[C_GROUND] = g.height
        k[C_STIFFNESS] = g.stiffness
        k[C_DAMPING] = g.damping
        k[C_FRICTION] = g.friction
        k[C_FRICTION_SCALE] = 1.0
        k[C_BAND] = friction_band
        k[C_HIGHEST] = surfaces.highest
        k[C_DEPTH] = PLATFORM_DEPTH
        k[C_DEBOUNCE] = debounce

    @property
    def friction_scale(self) -> float:
        """Fault hook: multiplier on ``mu``."""
        return float(self.kernel_params[C_FRICTION_SCALE])

    @friction_scale.setter
    def friction_scale(self, value: float) -> None:
        self.kernel_params[C_FRICTION_SCALE] = value

    def compute(
        self, R: Array, p: Array, twist: Array, points_in_body: Array
    ) -> ContactRows | None:
        """Contacts of ``points_in_body`` at pose ``(R, p)`` and twist; None if none touch."""
        n = len(points_in_body)
        rows, coefficients, forces = np.zeros((3 * n, 6)), np.zeros(3 * n), np.zeros(3 * n)
        which = np.zeros((n, 2), dtype=np.int64)
        k = compute_contacts(
            np.ascontiguousarray(R, dtype=float),
            np.asarray(p, dtype=float),
            np.asarray(twist, dtype=float),
            np.ascontiguousarray(points_in_body, dtype=float),
            self.kernel_params,
            self.surfaces.platforms,
            rows,
            coefficients,
            forces,
            which,
        )
        if k == 0:
            return None
        return ContactRows(
            rows[: 3 * k], coefficients[: 3 * k], forces[: 3 * k], which[:k, 1], which[:k, 0]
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
