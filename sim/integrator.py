"""One integration step of :class:`sim.world.SimWorld` (the scheme is described there).

Generalized coordinates: body pose ``(p, R)`` and paid-out lengths ``L0`` (m);
generalized velocity ``x = [v; omega; dL0/dt]`` (6 + m). The numerics are the
compiled :func:`sim.physics_kernel.physics_step`; :class:`Integrator` packs the
world's arrays for it once (and again when a payload changes the contact points
or the mass), and keeps the arrays the kernel reports into.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sim.body import pack_body
from sim.contact import C_RADIUS
from sim.physics_kernel import physics_step

if TYPE_CHECKING:
    from sim.body import MassProperties
    from sim.world import SimWorld

__all__ = ["Integrator"]

Array = NDArray[np.float64]


class Integrator:
    """The kernel's arguments for one world, and the step.

    Attributes (of the last step, for truth and events):
        contact_forces: (c,) normal force of each contact point that acted [N].
        contact_surfaces: (c,) surface index of each acting point, -1 for the others.
        surface_last: (s,) time each surface was last touched [s].
        surface_flags: (2, s) bool: touching, onset this step.
        stop_reached: (m,) drums that arrived at an end stop this step.
    """

    def __init__(self, world: SimWorld) -> None:
        self.world = world
        num_surfaces = len(world.surfaces.names)
        self.surface_last = np.full(num_surfaces, -np.inf)
        self.surface_flags = np.zeros((2, num_surfaces), dtype=np.bool_)
        self.stop_reached = world.winches.stop_reached
        self.body = np.zeros(0)
        self.body_matrices = np.zeros((2, 6, 6))
        self.set_mass(world.mass_properties)
        self.set_contact_points(world.contact_points_in_body)

    def set_mass(self, props: MassProperties) -> None:
        """Pack the body's mass properties and air damping (on a change of either)."""
        w = self.world
        body, matrices = pack_body(props, w.aero_linear_damping, w.aero_angular_damping, w.gravity)
        self.body = body
        self.body_matrices = matrices
        self._args = None

    def set_contact_points(self, points_in_body: Array) -> None:
        """Use these contact points [m, body] from the next step."""
        self.points = np.ascontiguousarray(points_in_body, dtype=float)
        self.world.contact.kernel_params[C_RADIUS] = float(
            np.max(np.linalg.norm(self.points, axis=1))
        )
        self.contact_forces = np.zeros(len(self.points))
        self.contact_surfaces = np.full(len(self.points), -1, dtype=np.int64)
        self._args = None

    @property
    def contact_normal_forces(self) -> Array:
        """(n,) normal force of each contact point that acted, in point order [N]."""
        return self.contact_forces[self.contact_surfaces >= 0]

    def _pack(self) -> tuple:
        w, wires, winches = self.world, self.world.wires, self.world.winches
        return (
            w.rotation, w.position, w._x, w._x_now, w.L0,
            wires.forces, wires.flags, wires.anchors, wires.exit_points_in_body,
            wires.kernel_params,
            winches.modes, winches.drum, winches.io, winches.flags, winches.kernel_params,
            self.body, self.body_matrices, w.external_wrench_in_world,
            self.points, w.contact.kernel_params, w.surfaces.platforms,
            self.contact_forces, self.contact_surfaces, self.surface_last, self.surface_flags,
        )  # fmt: skip

    def kernel_arrays(self) -> tuple:
        """The 25 world arrays :func:`sim.physics_kernel.physics_step` takes after
        ``(h, kick, t)`` (repacked after a mass or contact-point change)."""
        if self._args is None:
            self._args = self._pack()
        return self._args

    def step(self, h: float, t: float) -> int:
        """Advance the world's state by ``h`` [s] to time ``t``; returns the event bits
        of :func:`sim.physics_kernel.physics_step`."""
        w = self.world
        kick = 0.5 * h if w._first_kick else h
        w._first_kick = False
        if self._args is None:
            self._args = self._pack()
        return physics_step(h, kick, t, *self._args)
