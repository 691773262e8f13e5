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

clamped to the driver's current limit, and the clamp is reported. On a layered
drum (:attr:`WinchParams.drum_radius_growth`) ``r`` is the radius at the wire's
paid-out length, ``r(p) = sqrt(r_0^2 + c (C - p))``, and the reflected inertia
scales with ``(r_0 / r)^2``; without the law an amp pulls ``r / r_0`` (up to 1.32)
times less than eq. 3 with the bare radius says.

**Back-drive** (:attr:`WinchParams.efficiency_backdrive`, ``mu_b``). Paying out
under load the load drives the gear and its tooth friction reverses: an amp
then holds ``G K_t i / (r mu_b)``, ``1/(mu mu_b)`` (~2x) the driving pull
``mu G K_t i / r``. With the friction terms on, eq. 3's current is scaled by
:func:`backdrive_gain` of the way the wire goes: 1 at rest and winding in,
``mu mu_b`` paying out (over :data:`BACKDRIVE_BAND`). The controllers give that
way as a speed: pose control the reference wire speed, direct tension +-1 from
its target's last change (:mod:`cubix_mission.control_kernels`).

**Encoders.** The motor encoders count motor turns; the firmware turns them into
wire with the bare radius, ``E = r_0 theta / G``. On the layered drum a turn pays
out ``r / r_0`` times more, so the reading is
``E(p) = (2 r_0 / c) (sqrt(r_0^2 + c C) - sqrt(r_0^2 + c (C - p)))`` (zero with the
whole wire wound). :func:`paid_out_from_encoder` inverts it (lengths and rates, in
place) with the description's law, as the backend's driver does before it
reports :class:`~cubix_mission.interfaces.RobotState`.

**Compiled functions** (numba, arrays and scalars only, callable from other
``@njit`` code, see :mod:`cubix_mission.control_kernels`). ``winch_params`` is a
float64 array of :data:`NUM_WINCH_PARAMS` entries at the ``WP_*`` offsets:
``m_eq`` [kg], ``F_c`` [N], ``b`` [N s/m], ``v_eps`` [m/s], the drum damping
about the reference wire speed [N s/m], the eq. 3 factor [A/N], the current
limit [A], and two 0/1 switches (inertia term, friction terms).

- ``compensate_tensions(winch_params, f_ref, wire_speeds, wire_accelerations_ref,
  wire_speeds_ref, f_final)``: all (m,), writes ``f_final`` [N].
- ``currents_from_tensions(winch_params, f_final, currents, clamped, paid_out,
  wire_speeds)``: writes the clamped eq. 3 currents [A] at each wire's drum radius
  and back-drive gain and the (m,) bool clamp flags.
- ``paid_out_from_encoder(lengths, rates, radius, growth, capacity)``: encoder
  readings -> paid-out lengths [m] and rates [m/s], in place.

Both winch kernels take ``paid_out`` (m,), the wires' paid-out lengths [m] (the
drum radius, ``WP_RADIUS``, ``WP_GROWTH``, ``WP_CAPACITY``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cubix_mission.errors import ConfigError
from cubix_mission.robot import WinchParams

__all__ = [
    "WinchCompensator",
    "current_from_tension",
    "tension_from_current",
    "compensate_tensions",
    "currents_from_tensions",
    "winch_params_from",
    "paid_out_from_encoder",
    "radius_ratio",
    "layered_radius_ratio",
    "backdrive_gain",
]

Array = NDArray[np.float64]

# Offsets in ``winch_params``.
WP_INERTIA = 0  #: m_eq [kg]
WP_COULOMB = 1  #: F_c [N]
WP_VISCOUS = 2  #: b [N s/m]
WP_VELOCITY_EPSILON = 3  #: smoothing band of sgn [m/s]
WP_DAMPING = 4  #: drum damping about the reference wire speed [N s/m]
WP_AMPS_PER_NEWTON = 5  #: eq. 3 factor [A/N]
WP_CURRENT_LIMIT = 6  #: [A]
WP_USE_INERTIA = 7  #: 1.0 applies the inertia term
WP_USE_FRICTION = 8  #: 1.0 applies the friction terms
WP_RADIUS = 9  #: bare drum radius r_0 [m]
WP_GROWTH = 10  #: drum-radius growth c [m^2/m] (0: constant radius)
WP_CAPACITY = 11  #: wire on the drum C [m]
WP_BACKDRIVE = 12  #: ``mu mu_b`` [-], the current paying out under load per driving one (0: 1)
NUM_WINCH_PARAMS = 13


def current_from_tension(winch: WinchParams, tension: float | Array) -> float | Array:
    """Paper eq. 3, ``i = r / (mu_p mu_G G K_t) f`` [A] from [N]."""
    return winch.amps_per_newton * np.asarray(tension)


def tension_from_current(winch: WinchParams, current: float | Array) -> float | Array:
    """Inverse of eq. 3: stall tension [N] for a current [A]."""
    return np.asarray(current) / winch.amps_per_newton


def winch_params_from(
    winch: WinchParams,
    out: Array,
    *,
    velocity_epsilon: float,
    inertia: bool,
    friction: bool,
    damping: float,
) -> Array:
    """Fill ``out`` (:data:`NUM_WINCH_PARAMS`,) with the compiled functions' constants."""
    out[WP_INERTIA] = winch.inertia_at_wire
    out[WP_COULOMB] = winch.friction_coulomb
    out[WP_VISCOUS] = winch.friction_viscous
    out[WP_VELOCITY_EPSILON] = velocity_epsilon
    out[WP_DAMPING] = damping
    out[WP_AMPS_PER_NEWTON] = winch.amps_per_newton
    out[WP_CURRENT_LIMIT] = winch.current_limit
    out[WP_USE_INERTIA] = float(inertia)
    out[WP_USE_FRICTION] = float(friction)
    out[WP_RADIUS] = winch.drum_radius
    out[WP_GROWTH] = winch.drum_radius_growth
    out[WP_CAPACITY] = winch.wire_capacity
    mu = winch.efficiency_pulley * winch.efficiency_gear
    out[WP_BACKDRIVE] = mu * winch.efficiency_backdrive
    return out


@njit(cache=True)
def layered_radius_ratio(radius, growth, capacity, paid_out):
    """``r / r_0`` [-] of the description's layered drum (bare radius ``radius`` [m],
    growth [m^2/m], ``capacity`` [m] of wire) with ``paid_out`` [m] off it: the law
    :meth:`WinchParams.radius_at` states (1 for a constant radius)."""
    if growth == 0.0:
        return 1.0
    wound = max(capacity - paid_out, 0.0)
    return math.sqrt(1.0 + growth * wound / (radius * radius))


@njit(cache=True)
def radius_ratio(winch_params, paid_out):
    """``r / r_0`` [-] of a drum with ``paid_out`` [m] of its wire off (1: constant radius)."""
    return layered_radius_ratio(
        winch_params[WP_RADIUS], winch_params[WP_GROWTH], winch_params[WP_CAPACITY], paid_out
    )


@njit(cache=True)
def paid_out_from_encoder(lengths, rates, radius, growth, capacity):
    """Encoder readings (motor turns times the bare ``radius``) -> paid-out lengths [m]
    and rates [m/s], in place, on a drum whose radius grows by ``growth`` [m^2/m] per
    wound metre (module docstring; nothing changes with ``growth`` 0)."""
    if growth == 0.0:
        return
    r0 = radius
    full = math.sqrt(r0 * r0 + growth * capacity)
    for i in range(lengths.shape[0]):
        root = max(full - 0.5 * growth * lengths[i] / r0, r0)  # sqrt(r0^2 + c w)
        wound = (root * root - r0 * r0) / growth
        lengths[i] = capacity - wound
        rates[i] *= root / r0


@njit(cache=True)
def compensate_tensions(
    winch_params, f_ref, wire_speeds, wire_accelerations_ref, wire_speeds_ref, f_final, paid_out
):
    """``f_final = f_ref - m_eq l_ddot_ref - F_c tanh(l_dot / v_eps) - b l_dot
    + damping (l_dot - l_dot_ref)`` [N], all (m,); ``m_eq`` at each drum's radius."""
    m_eq = winch_params[WP_INERTIA] if winch_params[WP_USE_INERTIA] != 0.0 else 0.0
    use_friction = winch_params[WP_USE_FRICTION] != 0.0
    fc = winch_params[WP_COULOMB]
    b = winch_params[WP_VISCOUS]
    v_eps = winch_params[WP_VELOCITY_EPSILON]
    damping = winch_params[WP_DAMPING]
    for i in range(f_ref.shape[0]):
        v = wire_speeds[i]
        ratio = radius_ratio(winch_params, paid_out[i])
        f = f_ref[i] - m_eq / (ratio * ratio) * wire_accelerations_ref[i]
        if use_friction:
            f -= fc * math.tanh(v / v_eps) + b * v
        # Drum damping about the reference wire speed: a slack wire whose drum races
        # to catch up is not snapped taut; the drum-on-wire mode (m_eq on EA/L,
        # ~10-20 Hz) gets the damping the open-loop current drive lacks.
        f += damping * (v - wire_speeds_ref[i])
        f_final[i] = f


#: wire speed [m/s] over which eq. 3's current falls to the back-driven gain paying out:
#: a wire that must pay out starts by creeping (well under 1 mm/s) and is then let go
BACKDRIVE_BAND = 5e-4


@njit(cache=True)
def backdrive_gain(winch_params, wire_speed):
    """Factor [-] on eq. 3's current for the gear's direction of power flow: 1 at rest and
    winding in (the motor drives), falling to ``q = mu mu_b`` paying out (the load drives),
    ``1 - (1 - q) tanh(v / BACKDRIVE_BAND)`` for ``v > 0``; 1 without the friction terms
    or with ``mu_b`` 0. At rest the full current: a wire that must wind in (lift-off)
    pulls what eq. 3 says, one held still pulls up to ``1/(mu mu_b)`` times that before
    it pays out (the gear's hysteresis, which no current removes without a direction)."""
    q = winch_params[WP_BACKDRIVE]
    if q == 0.0 or winch_params[WP_USE_FRICTION] == 0.0 or wire_speed <= 0.0:
        return 1.0
    return 1.0 - (1.0 - q) * math.tanh(wire_speed / BACKDRIVE_BAND)


@njit(cache=True)
def currents_from_tensions(winch_params, f_final, currents, clamped, paid_out, wire_speeds):
    """Eq. 3 currents [A] of ``f_final`` [N] at each drum's radius (``paid_out`` [m]) and
    with the gear's back-drive gain for the way each wire goes, ``wire_speeds`` [m/s]
    (:func:`backdrive_gain`), clamped to +-limit, with (m,) clamp flags."""
    k = winch_params[WP_AMPS_PER_NEWTON]
    lim = winch_params[WP_CURRENT_LIMIT]
    for i in range(f_final.shape[0]):
        gain = radius_ratio(winch_params, paid_out[i]) * backdrive_gain(
            winch_params, wire_speeds[i]
        )
        c = k * gain * f_final[i]
        clamped[i] = abs(c) > lim
        currents[i] = min(max(c, -lim), lim)


class WinchCompensator:
    """Inertia and friction compensation, then currents, for ``m`` winches.

    Holds the constants of :func:`compensate_tensions` / :func:`currents_from_tensions`
    in :attr:`params`; a controller passes a view into its own kernel parameters as
    ``params`` so that changing :attr:`damping` here changes its kernel.

    Args:
        winch: the winch parameters (the controller's model of them).
        num_wires: m.
        velocity_epsilon: smoothing band of the Coulomb term [m/s].
        inertia: apply the inertia term.
        friction: apply the friction terms.
        damping: drum damping about the reference wire speed [N s/m].
        params: optional (:data:`NUM_WINCH_PARAMS`,) float64 array to hold the constants.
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
        params: Array | None = None,
    ) -> None:
        if not velocity_epsilon > 0.0:
            raise ConfigError(f"velocity_epsilon must be > 0 m/s, got {velocity_epsilon!r}")
        self.winch = winch
        self.num_wires = num_wires
        self.params = np.zeros(NUM_WINCH_PARAMS) if params is None else params
        winch_params_from(
            winch,
            self.params,
            velocity_epsilon=velocity_epsilon,
            inertia=inertia,
            friction=friction,
            damping=damping,
        )
        self.final = np.zeros(num_wires)
        self.currents = np.zeros(num_wires)
        self.clamped = np.zeros(num_wires, dtype=bool)
        self._zeros = np.zeros(num_wires)
        self._all_paid_out = np.full(num_wires, winch.wire_capacity)  # the bare drum

    @property
    def damping(self) -> float:
        """Drum damping about the reference wire speed [N s/m]."""
        return float(self.params[WP_DAMPING])

    @damping.setter
    def damping(self, value: float) -> None:
        if not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"damping must be finite and >= 0 N s/m, got {value!r}")
        self.params[WP_DAMPING] = value

    @property
    def velocity_epsilon(self) -> float:
        return float(self.params[WP_VELOCITY_EPSILON])

    @property
    def inertia(self) -> bool:
        return bool(self.params[WP_USE_INERTIA])

    @property
    def friction(self) -> bool:
        return bool(self.params[WP_USE_FRICTION])

    def _vector(self, x: Array | None) -> Array:
        if x is None:
            return self._zeros
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.shape != (self.num_wires,):
            raise ConfigError(f"expected {self.num_wires} values, got shape {x.shape}")
        return x

    def compensate(
        self,
        f_ref: Array,
        wire_speeds: Array,
        wire_accelerations_ref: Array | None,
        wire_speeds_ref: Array | None = None,
        paid_out: Array | None = None,
    ) -> Array:
        """``f_final`` [N] (stored in :attr:`final`) from the reference tensions [N],
        measured wire speeds [m/s], reference wire accelerations [m/s^2] (None: no
        inertia term), reference wire speeds [m/s] (None: zero) and paid-out lengths
        [m] (None: the whole wire, the bare drum)."""
        compensate_tensions(
            self.params,
            self._vector(f_ref),
            self._vector(wire_speeds),
            self._vector(wire_accelerations_ref),
            self._vector(wire_speeds_ref),
            self.final,
            self._paid_out(paid_out),
        )
        return self.final

    def currents_from(
        self, f_final: Array, paid_out: Array | None = None, wire_speeds: Array | None = None
    ) -> Array:
        """Eq. 3 currents [A] at the drum radius of ``paid_out`` [m] (None: the bare
        drum) and the back-drive gain of the way the wires go, ``wire_speeds`` [m/s]
        (None: at rest), clamped
        to +-current_limit (stored in :attr:`currents`, clamp flags in :attr:`clamped`)."""
        currents_from_tensions(
            self.params,
            self._vector(f_final),
            self.currents,
            self.clamped,
            self._paid_out(paid_out),
            self._vector(wire_speeds),
        )
        return self.currents

    def friction_at(self, wire_speeds: Array) -> Array:
        """The friction [N] :func:`compensate_tensions` takes off ``f_ref`` at these
        wire speeds [m/s], ``F_c tanh(v / v_eps) + b v`` (0 with the friction terms off):
        ``f_final`` plus it is the tension the modelled winch holds."""
        v = self._vector(wire_speeds)
        if self.params[WP_USE_FRICTION] == 0.0:
            return np.zeros(self.num_wires)
        eps = self.params[WP_VELOCITY_EPSILON]
        return self.params[WP_COULOMB] * np.tanh(v / eps) + self.params[WP_VISCOUS] * v

    def _paid_out(self, paid_out: Array | None) -> Array:
        return self._all_paid_out if paid_out is None else self._vector(paid_out)
