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

The numerics are the compiled :func:`compute_drum_forces` (``numba``), called by
the physics step (:mod:`sim.physics_kernel`); :class:`WinchBank` owns the arrays.
The current target (mode, payout current, current limit and its fault scale) is
formed every step from the stored command, so a change of
:attr:`WinchBank.current_limit_scale` acts at once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from cubix_mission.constants import PAYOUT_TENSION
from cubix_mission.interfaces import WinchMode
from cubix_mission.robot import WinchParams
from cubix_mission.winch import layered_radius_ratio

__all__ = ["WinchBank", "compute_drum_forces"]

Array = NDArray[np.float64]

CURRENT, BRAKE, PAYOUT, OFF = (
    int(WinchMode.CURRENT),
    int(WinchMode.BRAKE),
    int(WinchMode.PAYOUT),
    int(WinchMode.OFF),
)

#: rows of the (NUM_DRUM_ROWS, m) float ``WinchBank.drum``: reflected inertia [kg], fault
#: factors on friction, on ``mu_p mu_G`` and on the current limit; then the plant of each
#: winch (:mod:`sim.reality`): drive efficiency ``mu_p mu_G`` [-], Coulomb [N] and viscous
#: [N s/m] friction, stiction excess ``F_s - F_c`` [N] and Stribeck speed [m/s] (excess 0:
#: no stiction), back-drive efficiency [-] (0: the gear is as efficient both ways),
#: drum-radius growth ``c`` [m^2/m] (0: constant radius), paid-out wire that is not free
#: length (wound round a pillar) [m], current-loop step factor ``1 - exp(-h/tau)`` (1: the
#: current follows its target at once), anchor compliance [m/N] (0: rigid), the tension
#: the anchor holds before the wire slides round its pillar [N] (inf: it never slips) and
#: the wire that slid this step [m] (out)
(
    DRUM_INERTIA, DRUM_FRICTION_SCALE, DRUM_EFFICIENCY_SCALE, DRUM_LIMIT_SCALE,
    DRUM_EFFICIENCY, DRUM_COULOMB, DRUM_VISCOUS, DRUM_STICTION, DRUM_STRIBECK_SPEED,
    DRUM_BACKDRIVE, DRUM_RADIUS_GROWTH, DRUM_PAID_OFFSET, DRUM_CURRENT_ALPHA,
    DRUM_ANCHOR_COMPLIANCE, DRUM_HOLD, DRUM_SLIP,
) = range(16)  # fmt: skip
NUM_DRUM_ROWS = 16
#: rows of the (3, m) float ``WinchBank.io``: commanded current [A] (in), delivered
#: current [A] and motor pull ``F_m`` [N] (out)
IO_COMMANDED, IO_CURRENT, IO_MOTOR_FORCE = 0, 1, 2
#: rows of the (2, m) bool ``WinchBank.flags``: voltage bound active, end stop reached this step
FLAG_VOLTAGE_LIMITED, FLAG_STOP_REACHED = 0, 1
#: entries of ``WinchBank.kernel_params``: ``K_t G / r`` [N/A at the wire], back-EMF current
#: per wire speed [A s/m], ``V / R`` [A], current limit [A], ``mu_p mu_G``, Coulomb friction
#: [N], viscous friction [N s/m], friction band [m/s], PAYOUT current [A], wire capacity [m],
#: bare drum radius [m], the firmware's drum-radius growth (the description's, [m^2/m])
(
    P_FORCE_PER_AMP, P_EMF_PER_RATE, P_I_SUPPLY, P_CURRENT_LIMIT, P_EFFICIENCY,
    P_COULOMB, P_VISCOUS, P_BAND, P_PAYOUT_CURRENT, P_CAPACITY, P_RADIUS, P_MODEL_GROWTH,
) = range(12)  # fmt: skip
NUM_WINCH_PARAMS = 12


@njit(cache=True)
def drum_radius_ratio(L0, drum, params, i):
    """``r_0 / r`` of drum ``i`` with its paid-out length ``L0 + offset`` (1 without growth).

    .. math:: r(w) = \\sqrt{r_0^2 + c\\, w}, \\qquad w = C - L_{paid}

    (wire of diameter ``d`` in layers of width ``b``, each turn taking ``d^2 / eta`` of
    the drum's cross-section: ``c = d^2 / (\\pi b \\eta)``, :mod:`sim.reality`).
    """
    c = drum[DRUM_RADIUS_GROWTH, i]
    if c == 0.0:
        return 1.0
    r0 = params[P_RADIUS]
    wound = max(params[P_CAPACITY] - (L0[i] + drum[DRUM_PAID_OFFSET, i]), 0.0)
    return r0 / math.sqrt(r0 * r0 + c * wound)


@njit(cache=True)
def _firmware_radius_ratio(L0, drum, params, i):
    """``r / r_0`` of drum ``i`` by the description's law (the firmware's eq. 3 for the
    PAYOUT back-tension; 1 for a constant-radius description)."""
    paid = L0[i] + drum[DRUM_PAID_OFFSET, i]
    return layered_radius_ratio(params[P_RADIUS], params[P_MODEL_GROWTH], params[P_CAPACITY], paid)


@njit(cache=True)
def encoder_lengths_in_place(paid, drum, params):
    """What the motor encoders read for paid-out lengths ``paid`` [m] (in place).

    The encoder counts motor turns and the firmware turns them into wire with the
    bare drum radius ``r_0``; on a drum whose radius grows with the wound wire
    (:func:`drum_radius_ratio`) a turn pays out more, so the reading is

    .. math::

        E(p) = r_0 \\int_0^p \\frac{dp'}{r(C - p')}
             = \\frac{2 r_0}{c} \\left(\\sqrt{r_0^2 + c C} - \\sqrt{r_0^2 + c (C - p)}\\right)

    (zero with nothing paid out, the whole wire wound, as the encoders are calibrated);
    unchanged without growth. The backend's driver reads them back into wire with the
    description's law (:func:`cubix_mission.winch.paid_out_from_encoder`).
    """
    r0, capacity = params[P_RADIUS], params[P_CAPACITY]
    for i in range(paid.shape[0]):
        c = drum[DRUM_RADIUS_GROWTH, i]
        if c != 0.0:
            wound = max(capacity - paid[i], 0.0)
            paid[i] = (2.0 * r0 / c) * (
                math.sqrt(r0 * r0 + c * capacity) - math.sqrt(r0 * r0 + c * wound)
            )


@njit(cache=True)
def compute_drum_forces(L0_rate, modes, drum, io, flags, params, force, damping, L0):
    """Drum forces and damping at one drum velocity (module docstring).

    Args:
        L0_rate (m,): paid-out rates [m/s]; modes (m,) int64: ``WinchMode`` values.
        drum (NUM_DRUM_ROWS, m), io (3, m), flags (2, m) bool, params: layouts
            ``DRUM_*``, ``IO_*``, ``FLAG_*``, ``P_*``.
        L0 (m,): free lengths [m] (the drum radius grows with the wound length).

    Writes ``force`` (m,): the generalized force on each drum excluding the wire
    tension (``-F_m - friction``) [N], and ``damping`` (m,): the velocity
    derivative of its negative [N s/m] for the implicit step; also the delivered
    currents, motor forces and the voltage-limited flags. With every drum braked
    only the currents are cleared (force and damping unused).

    The plant laws beyond the ideal winch (each off at its ideal value, which
    leaves the arithmetic of the ideal winch unchanged): the current follows its
    target through a first-order loop; back-drive: driving, ``F = mu K i``, back-driven
    (paying out under load), ``F = K i / mu_b``, written as the mean gain
    ``(mu + 1/mu_b)/2`` and a load-proportional Coulomb friction
    ``(1/mu_b - mu)/2 K |i|``; stiction: Stribeck friction
    ``F_c + (F_s - F_c) exp(-(v/v_s)^2)``; drum radius: ``K`` and the back-EMF scale with
    ``r_0 / r`` (:func:`drum_radius_ratio`).
    """
    m = modes.shape[0]
    all_braked = True
    for i in range(m):
        if modes[i] != BRAKE:
            all_braked = False
    if all_braked:
        for i in range(m):
            io[IO_CURRENT, i] = 0.0
            io[IO_MOTOR_FORCE, i] = 0.0
            flags[FLAG_VOLTAGE_LIMITED, i] = False
        return
    i_supply = params[P_I_SUPPLY]
    band2 = params[P_BAND] ** 2
    for i in range(m):
        mode = modes[i]
        powered = mode in (CURRENT, PAYOUT)
        if mode == PAYOUT:
            target = params[P_PAYOUT_CURRENT] * _firmware_radius_ratio(L0, drum, params, i)
        else:
            target = io[IO_COMMANDED, i]
        limit = params[P_CURRENT_LIMIT] * drum[DRUM_LIMIT_SCALE, i]
        target = min(max(target, -limit), limit)
        alpha = drum[DRUM_CURRENT_ALPHA, i]
        if alpha != 1.0 and powered:  # the current loop's first-order lag
            target = io[IO_CURRENT, i] + alpha * (target - io[IO_CURRENT, i])
        rate = L0_rate[i]
        ratio = drum_radius_ratio(L0, drum, params, i)
        emf_per_rate = params[P_EMF_PER_RATE]
        if ratio != 1.0:
            emf_per_rate = emf_per_rate * ratio
        # (+-V - K_e G u / r) / R with u = -dL0/dt
        i_emf = emf_per_rate * rate
        i_hi = i_supply + i_emf
        i_lo = i_emf - i_supply
        limited = powered and (target > i_hi or target < i_lo)
        current = min(max(target, i_lo), i_hi) if powered else 0.0
        force_per_amp = (drum[DRUM_EFFICIENCY, i] * drum[DRUM_EFFICIENCY_SCALE, i]) * params[
            P_FORCE_PER_AMP
        ]
        if ratio != 1.0:
            force_per_amp = force_per_amp * ratio
        friction_scale = drum[DRUM_FRICTION_SCALE, i]
        root = math.sqrt(rate * rate + band2)
        coulomb_force = drum[DRUM_COULOMB, i] * friction_scale
        if drum[DRUM_STICTION, i] != 0.0:
            v = rate / drum[DRUM_STRIBECK_SPEED, i]
            coulomb_force += drum[DRUM_STICTION, i] * friction_scale * math.exp(-v * v)
        mu_b = drum[DRUM_BACKDRIVE, i]
        if mu_b != 0.0:  # gear losses: mean gain and a load-proportional friction
            mu = drum[DRUM_EFFICIENCY, i] * drum[DRUM_EFFICIENCY_SCALE, i]
            k_amp = force_per_amp / mu  # K = G K_t / r at this radius
            motor = 0.5 * (mu + 1.0 / mu_b) * k_amp * current
            gear = 0.5 * (1.0 / mu_b - mu) * k_amp * abs(current)
            coulomb_force += gear
            d_motor = 0.5 * (mu + 1.0 / mu_b) * k_amp
            io[IO_MOTOR_FORCE, i] = motor + gear * rate / root  # the pull the wire feels
        else:
            motor = force_per_amp * current
            d_motor = force_per_amp
            io[IO_MOTOR_FORCE, i] = motor
        coulomb = coulomb_force / root
        viscous = drum[DRUM_VISCOUS, i] * friction_scale
        d = coulomb + viscous
        if limited:
            d += d_motor * emf_per_rate
        io[IO_CURRENT, i] = current
        flags[FLAG_VOLTAGE_LIMITED, i] = limited
        force[i] = -motor - (coulomb + viscous) * rate
        damping[i] = d


class WinchBank:
    """``m`` identical winches: the arrays the physics kernel reads and writes.

    Args:
        true_params: the physics' winch parameters (may differ from the nominal).
        nominal_params: the controller's parameters (used to turn ``payout_tension``
            into a current, as the firmware would).
        num_winches: m.
        friction_band: Coulomb regularisation ``epsilon`` [m/s].

    Attributes (fault hooks, read every step; views into :attr:`drum`):
        friction_scale: (m,) multiplier on ``F_c`` and ``b``.
        efficiency_scale: (m,) multiplier on ``mu_p mu_G``.
        current_limit_scale: (m,) factor on the driver current limit.

    State: :attr:`modes` (m,) int64, :attr:`io` (3, m) with the views
    :attr:`commanded_currents`, :attr:`currents`, :attr:`motor_forces`, and
    :attr:`flags` (2, m) bool with :attr:`voltage_limited` and :attr:`stop_reached`.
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
        m = num_winches
        self.params = true_params
        self.nominal = nominal_params
        self.num_winches = m
        self.friction_band = friction_band
        p = true_params
        self.drum = np.zeros((NUM_DRUM_ROWS, m))
        self.drum[DRUM_INERTIA] = p.inertia_at_wire
        self.drum[DRUM_FRICTION_SCALE : DRUM_LIMIT_SCALE + 1] = 1.0
        self.drum[DRUM_EFFICIENCY] = p.efficiency_pulley * p.efficiency_gear
        self.drum[DRUM_COULOMB] = p.friction_coulomb
        self.drum[DRUM_VISCOUS] = p.friction_viscous
        self.drum[DRUM_STRIBECK_SPEED] = 1.0
        self.drum[DRUM_CURRENT_ALPHA] = 1.0
        self.drum[DRUM_HOLD] = math.inf
        self.drum[DRUM_RADIUS_GROWTH] = p.drum_radius_growth
        self.drum[DRUM_BACKDRIVE] = p.efficiency_backdrive
        self.inertia = self.drum[DRUM_INERTIA]
        self.friction_scale = self.drum[DRUM_FRICTION_SCALE]
        self.efficiency_scale = self.drum[DRUM_EFFICIENCY_SCALE]
        self.current_limit_scale = self.drum[DRUM_LIMIT_SCALE]
        self.modes = np.full(m, BRAKE, dtype=np.int64)
        self.io = np.zeros((3, m))
        self.commanded_currents = self.io[IO_COMMANDED]
        self.currents = self.io[IO_CURRENT]
        self.motor_forces = self.io[IO_MOTOR_FORCE]
        self.flags = np.zeros((2, m), dtype=np.bool_)
        self.voltage_limited = self.flags[FLAG_VOLTAGE_LIMITED]
        self.stop_reached = self.flags[FLAG_STOP_REACHED]
        speed_gain = p.gear_ratio / p.drum_radius  # motor rad per m of wire
        k = self.kernel_params = np.zeros(NUM_WINCH_PARAMS)
        k[P_FORCE_PER_AMP] = p.torque_constant * speed_gain
        k[P_EMF_PER_RATE] = p.torque_constant * speed_gain / p.winding_resistance
        k[P_I_SUPPLY] = p.supply_voltage / p.winding_resistance
        k[P_CURRENT_LIMIT] = p.current_limit
        k[P_EFFICIENCY] = p.efficiency_pulley * p.efficiency_gear
        k[P_COULOMB] = p.friction_coulomb
        k[P_VISCOUS] = p.friction_viscous
        k[P_BAND] = friction_band
        k[P_CAPACITY] = p.wire_capacity
        k[P_RADIUS] = p.drum_radius
        k[P_MODEL_GROWTH] = nominal_params.drum_radius_growth
        self.payout_tension = PAYOUT_TENSION

    @property
    def payout_tension(self) -> float:
        """Back-tension of PAYOUT mode [N]; its current comes from the nominal eq. 3."""
        return self._payout_tension

    @payout_tension.setter
    def payout_tension(self, value: float) -> None:
        self._payout_tension = float(value)
        self.kernel_params[P_PAYOUT_CURRENT] = self.nominal.amps_per_newton * self._payout_tension

    @property
    def braked(self) -> NDArray[np.bool_]:
        """(m,) drums held still."""
        return self.modes == BRAKE

    @property
    def all_braked(self) -> bool:
        """Every drum held still."""
        return bool(np.all(self.modes == BRAKE))

    def set_command(self, currents: ArrayLike, modes: ArrayLike, payout_tension: float) -> None:
        """Store a command (validated by the caller); applied from the next step."""
        self.commanded_currents[:] = currents
        self.modes[:] = modes
        self.payout_tension = payout_tension
        if self.all_braked:
            self.refresh()

    def refresh(self) -> None:
        """Clear the delivered currents if every drum is braked (the step does the rest:
        the current target, limit and scale are re-formed every step)."""
        if self.all_braked:
            self.io[IO_CURRENT:] = 0.0
            self.voltage_limited[:] = False

    def efficiency(self) -> Array:
        """(m,) ``mu_p mu_G`` in drive with the fault scale [-]."""
        return self.drum[DRUM_EFFICIENCY] * self.efficiency_scale

    def compute(self, L0_rate: ArrayLike, L0: ArrayLike | None = None) -> tuple[Array, Array]:
        """Drum forces and damping at one drum velocity (:func:`compute_drum_forces`).

        Args:
            L0_rate: (m,) paid-out rates [m/s].
            L0: (m,) free lengths [m] (default: the whole wire paid out, the bare drum).

        Returns:
            ``(force, damping)`` [N], [N s/m]; also updates :attr:`currents`,
            :attr:`motor_forces` and :attr:`voltage_limited`.
        """
        force, damping = np.zeros(self.num_winches), np.zeros(self.num_winches)
        compute_drum_forces(
            np.asarray(L0_rate, dtype=float),
            self.modes,
            self.drum,
            self.io,
            self.flags,
            self.kernel_params,
            force,
            damping,
            np.full(self.num_winches, self.params.wire_capacity)
            if L0 is None
            else np.asarray(L0, dtype=float),
        )
        return force, damping
