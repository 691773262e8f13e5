"""Modelled winches: motor current -> torque -> gear -> drum -> force on the wire.

Each drum's state is its paid-out length ``L0`` [m] and rate ``dL0/dt`` [m/s]
(positive paying out). With ``u = -dL0/dt`` the winding-in speed, reflected
inertia ``J = (J_m G^2 + J_d) / r^2`` (:attr:`WinchParams.inertia_at_wire`,
about 4 kg for the shipped winch), wire tension ``T``, motor pull

.. math:: F_m = \\frac{\\mu_p \\mu_G G K_t}{r} i \\qquad (\\text{paper eq. 3 inverted})

Coulomb friction ``F_c`` and viscous friction ``b`` (both at the wire):

.. math::

    J \\ddot L0 = T - F_m - F_c \\frac{\\dot L0}{\\sqrt{\\dot L0^2 + \\epsilon^2}}
        - b \\dot L0

The Coulomb term is regularised over the velocity band ``epsilon`` (default
1 mm/s) and integrated implicitly in its secant form, so it is stable at any
step; at rest it vanishes, hence the stall tension is exactly ``F_m``.

The driver tracks the commanded current instantly (its current loop is much
faster than 1 ms) within two limits: ``|i| <= current_limit`` and the supply
voltage against the back-EMF ``K_e omega_m`` (``K_e = K_t``,
``omega_m = G u / r``)::

    (-V - K_e omega_m) / R  <=  i  <=  (V - K_e omega_m) / R

That second bound is what limits the winding speed: unloaded at full current
the drum settles where ``F_m`` equals friction, ``u = 0.242 m/s`` with the
shipped ``supply_voltage`` (paper Table I; ``docs/simulator.md`` has the
calculation). While the voltage bound is active, its slope
``mu_p mu_G (G K_t / r)^2 / R`` [N s/m] (about 3.8 kN s/m) acts as a damper and is
integrated implicitly. The output speed itself is never clamped.

Modes (:class:`cubix_mission.interfaces.WinchMode`): ``CURRENT`` tracks the
commanded current (positive winds in); ``BRAKE`` holds the drum (``dL0/dt = 0``,
the wire is then a fixed-length spring; holding force unlimited); ``PAYOUT``
commands the current of the back-tension ``payout_tension`` through the
controller's nominal eq. 3, so the drum feeds wire when pulled harder than that
plus friction and reels slack in otherwise; ``OFF`` leaves the motor unpowered
(``i = 0``, drum free but for friction).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cubix_mission.interfaces import WinchMode
from cubix_mission.robot import WinchParams

__all__ = ["WinchBank"]

Array = NDArray[np.float64]

_CURRENT, _BRAKE, _PAYOUT, _OFF = (
    int(WinchMode.CURRENT),
    int(WinchMode.BRAKE),
    int(WinchMode.PAYOUT),
    int(WinchMode.OFF),
)


class WinchBank:
    """``m`` identical winches, vectorised.

    Args:
        true_params: the physics' winch parameters (may differ from the nominal).
        nominal_params: the controller's parameters (used to turn ``payout_tension``
            into a current, as the firmware would).
        num_winches: m.
        friction_band: Coulomb regularisation ``epsilon`` [m/s].

    Attributes (fault hooks, applied every step):
        friction_scale: (m,) multiplier on ``F_c`` and ``b``.
        efficiency_scale: (m,) multiplier on ``mu_p mu_G``.
    """

    def __init__(
        self,
        true_params: WinchParams,
        nominal_params: WinchParams,
        num_winches: int,
        *,
        friction_band: float = 1e-3,
    ) -> None:
        if friction_band <= 0.0:
            raise ValueError(f"friction_band must be positive [m/s], got {friction_band}")
        self.params = true_params
        self.nominal = nominal_params
        self.num_winches = num_winches
        self.friction_band = friction_band
        self.friction_scale = np.ones(num_winches)
        self.efficiency_scale = np.ones(num_winches)
        #: (m,) factor on the driver current limit (motor saturation faults); call
        #: :meth:`refresh` after changing it
        self.current_limit_scale = np.ones(num_winches)
        self.modes = np.full(num_winches, _BRAKE, dtype=np.int64)
        self.commanded_currents = np.zeros(num_winches)
        self.payout_tension = 2.0
        self.currents = np.zeros(num_winches)
        self.motor_forces = np.zeros(num_winches)
        self.voltage_limited = np.zeros(num_winches, dtype=bool)
        self.inertia = np.full(num_winches, true_params.inertia_at_wire)
        self._zeros = np.zeros(num_winches)
        p = true_params
        self._speed_gain = p.gear_ratio / p.drum_radius  # motor rad per m of wire
        self._emf_per_rate = p.torque_constant * self._speed_gain / p.winding_resistance
        self._i_supply = p.supply_voltage / p.winding_resistance
        self._refresh()

    def set_command(self, currents: ArrayLike, modes: ArrayLike, payout_tension: float) -> None:
        """Store a command (validated by the caller); applied from the next step."""
        self.commanded_currents[:] = currents
        self.modes[:] = modes
        self.payout_tension = float(payout_tension)
        self._refresh()

    def refresh(self) -> None:
        """Re-apply the stored command (after a change of :attr:`current_limit_scale`)."""
        self._refresh()

    def _refresh(self) -> None:
        modes = self.modes
        self.braked = modes == _BRAKE  #: (m,) drums held still
        self.all_braked = bool(self.braked.all())
        self._powered = (modes == _CURRENT) | (modes == _PAYOUT)
        target = np.where(
            modes == _PAYOUT,
            self.nominal.amps_per_newton * self.payout_tension,
            self.commanded_currents,
        )
        limit = self.params.current_limit * self.current_limit_scale
        self._target = np.minimum(np.maximum(target, -limit), limit)
        if self.all_braked:
            self.currents[:] = 0.0
            self.motor_forces[:] = 0.0
            self.voltage_limited[:] = False

    def efficiency(self) -> Array:
        """(m,) ``mu_p mu_G`` with the fault scale [-]."""
        return self.params.efficiency_pulley * self.params.efficiency_gear * self.efficiency_scale

    def compute(self, L0_rate: Array) -> tuple[Array, Array]:
        """Drum forces and damping at one drum velocity (module docstring).

        Args:
            L0_rate: (m,) paid-out rates [m/s].

        Returns:
            ``(force, damping)``: the generalized force on each drum excluding the
            wire tension [N] (``-F_m - friction``), and the velocity derivative
            of its negative [N s/m] for the implicit step. Also updates
            :attr:`currents`, :attr:`motor_forces` and :attr:`voltage_limited`.
        """
        if self.all_braked:  # held drums: no current, forces unused
            return self._zeros, self._zeros
        p = self.params
        # (+-V - K_e G u / r) / R with u = -dL0/dt
        i_emf = self._emf_per_rate * L0_rate
        i_hi_v = self._i_supply + i_emf
        i_lo_v = i_emf - self._i_supply
        target = self._target
        np.logical_and(
            self._powered, (target > i_hi_v) | (target < i_lo_v), out=self.voltage_limited
        )
        i = np.minimum(np.maximum(target, i_lo_v), i_hi_v)
        np.multiply(i, self._powered, out=self.currents)
        force_per_amp = self.efficiency() * (p.torque_constant * self._speed_gain)
        np.multiply(force_per_amp, self.currents, out=self.motor_forces)
        coulomb = (p.friction_coulomb * self.friction_scale) / np.sqrt(
            L0_rate * L0_rate + self.friction_band**2
        )
        viscous = p.friction_viscous * self.friction_scale
        damping = coulomb + viscous + (force_per_amp * self._emf_per_rate) * self.voltage_limited
        return -self.motor_forces - (coulomb + viscous) * L0_rate, damping
