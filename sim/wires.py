"""One-way elastic wires between the body's exit points and anchors in the world.

For winch ``i`` with unstretched free length ``L0_i`` (the length paid out from
the drum, :mod:`sim.winches`), exit point ``p_i = p + R b_i`` and anchor ``a_i``:

.. math::

    L_i = |a_i - p_i|, \\quad e_i = L_i - L0_i, \\quad
    \\dot e_i = \\dot L_i - \\dot L0_i, \\quad
    \\dot L_i = -W_i^T \\xi + s_i \\cdot \\dot a_i

    T_i = \\max\\left(0,\\; \\frac{EA}{L0_i} e_i + \\frac{d}{L0_i} \\dot e_i\\right)
          \\text{ if } e_i > 0, \\text{ else } 0

with ``EA`` = ``WireParams.axial_stiffness`` [N] and ``d`` =
``WireParams.axial_damping`` [N s] (Kelvin-Voigt per unit strain). The wire never
pushes: neither stiffness nor damping may make ``T`` negative (the integrator
re-solves a step whose implicit damping would, see :mod:`sim.world`). The tension
acts on the body as the wrench ``W_i T_i`` (paper eq. 1) and pulls the drum
outward (``+T_i`` on the paid-out coordinate). A wire whose tension exceeds
``breaking_strength`` breaks and transmits nothing thereafter.

Assumptions: straight massless wire (no sag, no wrapping: wrapping around
pillars is modelled by moving the anchor, :meth:`WireSet.move_anchor`), the
wire between drum and exit point is inextensible, and the stiffness is capped
at ``EA / MIN_STIFF_LENGTH`` for very short free lengths.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cubix_mission.errors import CubixError
from cubix_mission.robot import WireParams

__all__ = ["SimError", "WireSet", "MIN_STIFF_LENGTH"]

Array = NDArray[np.float64]

_ONES3 = np.ones(3)

#: Free lengths below this use its stiffness, ``EA / 0.05`` = 6e5 N/m [m].
MIN_STIFF_LENGTH = 0.05


class SimError(CubixError, ValueError):
    """A simulator request that cannot be carried out (bad winch, out of reach, ...)."""


class WireSet:
    """All wires of one body, vectorised over winches.

    Args:
        exit_points_in_body: (m, 3) exit points [m].
        wire: wire material parameters.

    After :meth:`update`, the per-wire arrays hold the current step's values:
    :attr:`directions` (``s_i``, world), :attr:`lengths` (``L_i``), :attr:`W`
    (6, m, paper eq. 1), :attr:`stiffness`, :attr:`damping`, :attr:`stretch`,
    :attr:`tensions` and :attr:`active` (transmitting and taut).
    """

    def __init__(self, exit_points_in_body: ArrayLike, wire: WireParams) -> None:
        self.exit_points_in_body = np.array(exit_points_in_body, dtype=float)
        m = self.exit_points_in_body.shape[0]
        self.num_wires = m
        self.params = wire
        self.attached = np.zeros(m, dtype=bool)
        self.broken = np.zeros(m, dtype=bool)
        self.anchors_in_world = np.zeros((m, 3))
        self.anchor_velocities_in_world = np.zeros((m, 3))
        self.stiffness_scale = 1.0  #: fault hook: EA multiplier
        self.directions = np.zeros((m, 3))
        self._sm = np.zeros((2 * m, 3))
        b = self.exit_points_in_body
        z = np.zeros(m)
        skew = np.stack(
            [
                np.stack([z, -b[:, 2], b[:, 1]], axis=1),
                np.stack([b[:, 2], z, -b[:, 0]], axis=1),
                np.stack([-b[:, 1], b[:, 0], z], axis=1),
            ],
            axis=1,
        )  # (m, 3, 3): [b_i]x
        self._skew_exits = np.zeros((3 * m, 3 * m))  # block diagonal of the [b_i]x
        for i in range(m):
            self._skew_exits[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = skew[i]
        self._anchors_moving = False
        self.lengths = np.zeros(m)
        self.W = np.zeros((6, m))
        self.stiffness = np.zeros(m)
        self.damping = np.zeros(m)
        self.stretch = np.zeros(m)
        self.tensions = np.zeros(m)
        self.active = np.zeros(m, dtype=bool)
        self._transmitting = np.zeros(m, dtype=bool)
        self.any_transmitting = False

    def check_winch(self, winch: int) -> int:
        """Validate a winch index; returns it as ``int``."""
        if not isinstance(winch, int | np.integer) or not 0 <= winch < self.num_wires:
            raise SimError(
                f"winch index {winch!r} out of range: "
                f"this robot has winches 0..{self.num_wires - 1}"
            )
        return int(winch)

    @staticmethod
    def check_point(anchor_in_world: ArrayLike) -> Array:
        """Validate an anchor point; returns it as a float (3,) array [m]."""
        anchor = np.asarray(anchor_in_world, dtype=float)
        if anchor.shape != (3,) or not np.all(np.isfinite(anchor)):
            raise SimError(f"anchor_in_world must be 3 finite numbers [m], got {anchor_in_world!r}")
        return anchor

    def attach(self, winch: int, anchor_in_world: ArrayLike) -> None:
        """Tie wire ``winch`` to a fixed point [m, world] (the caller sets ``L0``)."""
        i = self.check_winch(winch)
        anchor = self.check_point(anchor_in_world)
        if self.broken[i]:
            raise SimError(f"wire {i} is broken and cannot be attached again")
        self.attached[i] = True
        self.anchors_in_world[i] = anchor
        self.anchor_velocities_in_world[i] = 0.0
        self._refresh()

    def detach(self, winch: int) -> None:
        """Untie wire ``winch``: it carries no force until attached again."""
        i = self.check_winch(winch)
        self.attached[i] = False
        self.anchor_velocities_in_world[i] = 0.0
        self._anchors_moving = bool(np.any(self.anchor_velocities_in_world))
        self._refresh()

    def move_anchor(
        self,
        winch: int,
        anchor_in_world: ArrayLike,
        velocity_in_world: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        """Move an attached wire's anchor (a drone carrying the end, a wrap point).

        Args:
            winch: winch index (must be attached).
            anchor_in_world: new anchor [m].
            velocity_in_world: anchor velocity [m/s], used by the damping term.
        """
        i = self.check_winch(winch)
        if not self.attached[i]:
            raise SimError(f"wire {i} is not attached; attach it before moving its anchor")
        self.anchors_in_world[i] = self.check_point(anchor_in_world)
        self.anchor_velocities_in_world[i] = np.asarray(velocity_in_world, dtype=float)
        self._anchors_moving = bool(np.any(self.anchor_velocities_in_world))

    def _refresh(self) -> None:
        self._transmitting = self.attached & ~self.broken
        self.any_transmitting = bool(self._transmitting.any())
        self.tensions *= self._transmitting
        self.active &= self._transmitting

    def distance(self, winch: int, R: Array, p: Array, anchor_in_world: ArrayLike) -> float:
        """Straight distance from the exit point of ``winch`` to a point [m]."""
        i = self.check_winch(winch)
        exit_point = R @ self.exit_points_in_body[i] + p
        return float(np.linalg.norm(np.asarray(anchor_in_world, dtype=float) - exit_point))

    def update(self, R: Array, p: Array, twist_in_world: Array, L0: Array, L0_rate: Array) -> None:
        """Geometry, stiffness, damping and tensions at one state (see module docstring).

        Args:
            R, p: body pose.
            twist_in_world: ``[v; omega]`` used for the damping term [m/s, rad/s].
            L0: unstretched free lengths [m]; L0_rate: their rates [m/s].
        """
        # Geometry in body axes, then rotated: d_b = R^T (a - p) - b, s = R s_b and
        # rho x s = R (b x s_b) (one constant skew tensor instead of per-step cross products).
        d = (self.anchors_in_world - p) @ R
        d -= self.exit_points_in_body
        np.sqrt((d * d) @ _ONES3, out=self.lengths)
        d /= np.maximum(self.lengths, 1e-9)[:, None]
        m = self.num_wires
        sm = self._sm
        sm[:m] = d
        sm[m:] = (self._skew_exits @ d.ravel()).reshape(m, 3)
        sm_world = sm @ R.T
        self.directions = sm_world[:m]
        self.W[:3] = self.directions.T
        self.W[3:] = sm_world[m:].T
        length_rates = -(twist_in_world @ self.W)
        if self._anchors_moving:
            length_rates += np.einsum("ij,ij->i", self.directions, self.anchor_velocities_in_world)
        inv_l0 = 1.0 / np.maximum(L0, MIN_STIFF_LENGTH)
        np.multiply(self.params.axial_stiffness * self.stiffness_scale, inv_l0, out=self.stiffness)
        np.multiply(self.params.axial_damping, inv_l0, out=self.damping)
        np.subtract(self.lengths, L0, out=self.stretch)
        raw = self.stiffness * self.stretch + self.damping * (length_rates - L0_rate)
        np.logical_and(self._transmitting, self.stretch > 0.0, out=self.active)
        self.active &= raw > 0.0
        np.multiply(raw, self.active, out=self.tensions)

    def exit_points_in_world(self, R: Array, p: Array) -> Array:
        """Exit points ``p + R b_i`` (m, 3) [m]."""
        return self.exit_points_in_body @ R.T + p

    def break_overloaded(self) -> list[int]:
        """Break every transmitting wire above the breaking strength; returns their winches."""
        over = self._transmitting & (self.tensions > self.params.breaking_strength)
        if not over.any():
            return []
        self.broken |= over
        self._transmitting = self.attached & ~self.broken
        self.any_transmitting = bool(self._transmitting.any())
        return [int(i) for i in np.flatnonzero(over)]

    def elastic_energy(self) -> float:
        """``sum 1/2 k_i e_i^2`` over stretched transmitting wires [J] (diagnostics)."""
        e = np.where(self._transmitting & (self.stretch > 0.0), self.stretch, 0.0)
        return float(0.5 * np.sum(self.stiffness * e * e))
