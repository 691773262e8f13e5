"""Winch model on the controller side: compensation tensions and motor currents.

Drum dynamics expressed at the wire, with ``l`` the paid-out wire length
(positive rate = paying out), ``T`` the wire tension and ``F_m`` the motor's pull
on the wire (positive = winding in)::

    m_eq * l_ddot = T - F_m - F_c * sgn(l_dot) - b * l_dot

with the reflected inertia ``m_eq = (J_m G^2 + J_d) / r^2`` [kg]
(:attr:`WinchParams.inertia_at_wire`), Coulomb friction ``F_c`` [N] and viscous
friction ``b`` [N s/m]. To make the wire tension equal ``f_ref`` while the wire
moves, the motor must pull (paper Sec. III-A, "compensatory tensions ... for
winch inertia torque and shaft friction loss torque")::

    f_final = f_ref - m_eq * l_ddot_ref - F_c * sgn(l_dot) - b * l_dot

``sgn`` is smoothed (``tanh(l_dot / v_eps)``) so the command is continuous at
rest. The motor current is then paper eq. 3::

    i = r / (mu_p mu_G G K_t) * f_final

clamped to the driver's current limit, and the clamp is reported.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cubix_mission.robot import WinchParams

__all__ = ["WinchCompensator", "current_from_tension", "tension_from_current"]

Array = NDArray[np.float64]


def current_from_tension(winch: WinchParams, tension: float | Array) -> float | Array:
    """Paper eq. 3, ``i = r / (mu_p mu_G G K_t) f`` [A] from [N]."""
    return winch.amps_per_newton * np.asarray(tension)


def tension_from_current(winch: WinchParams, current: float | Array) -> float | Array:
    """Inverse of eq. 3: stall tension [N] for a current [A]."""
    return np.asarray(current) / winch.amps_per_newton


class WinchCompensator:
    """Inertia and friction compensation, then currents, for ``m`` winches.

    Args:
        winch: the winch parameters (the controller's model of them).
        num_wires: m.
        velocity_epsilon: smoothing band of the Coulomb term [m/s].
        inertia: apply the inertia term.
        friction: apply the friction terms.
    """

    def __init__(
        self,
        winch: WinchParams,
        num_wires: int,
        *,
        velocity_epsilon: float = 0.005,
        inertia: bool = True,
        friction: bool = True,
        damping: float = 0.0,
    ) -> None:
        self.winch = winch
        self.num_wires = num_wires
        self.velocity_epsilon = velocity_epsilon
        self.inertia = inertia
        self.friction = friction
        self.damping = damping
        self.final = np.zeros(num_wires)
        self.currents = np.zeros(num_wires)
        self.clamped = np.zeros(num_wires, dtype=bool)

    def compensate(
        self,
        f_ref: Array,
        wire_speeds: Array,
        wire_accelerations_ref: Array | None,
        wire_speeds_ref: Array | None = None,
    ) -> Array:
        """``f_final`` [N] (stored in :attr:`final`) from the reference tensions [N],
        measured wire speeds [m/s] and reference wire accelerations [m/s^2]."""
        w = self.winch
        np.copyto(self.final, f_ref)
        if self.inertia and wire_accelerations_ref is not None:
            self.final -= w.inertia_at_wire * wire_accelerations_ref
        if self.friction:
            self.final -= w.friction_coulomb * np.tanh(wire_speeds / self.velocity_epsilon)
            self.final -= w.friction_viscous * wire_speeds
        if self.damping and wire_speeds_ref is not None:
            # Drum damping about the reference wire speed: a slack wire whose drum races
            # to catch up is not snapped taut; the drum-on-wire mode (m_eq on EA/L,
            # ~10-20 Hz) gets the damping the open-loop current drive lacks.
            self.final += self.damping * (wire_speeds - wire_speeds_ref)
        return self.final

    def currents_from(self, f_final: Array) -> Array:
        """Eq. 3 currents [A] clamped to +-current_limit (stored in :attr:`currents`,
        clamp flags in :attr:`clamped`)."""
        lim = self.winch.current_limit
        np.multiply(f_final, self.winch.amps_per_newton, out=self.currents)
        np.greater(np.abs(self.currents), lim, out=self.clamped)
        np.clip(self.currents, -lim, lim, out=self.currents)
        return self.currents
