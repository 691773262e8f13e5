"""Controllers: the pose control loop of paper Sec. III-A and direct tension control.

Pose loop (paper Fig. "position_control_flow"), one :meth:`PoseController.step`:

1. errors from the spline reference: ``e_p = p_ref - p``, ``e_R = log(R_ref R^T)``
   (rotation error vector in world), velocity errors ``e_v``, ``e_w``;
2. PID feedback wrench (world, about the body centre)::

       w_fb = [Kp e_p + Ki int(e_p) + Kd e_v ; Kp_r e_R + Ki_r int(e_R) + Kd_r e_w]

   plus, as an extension to the paper (on by default, ``feedforward=False``
   turns it off), the rigid-body acceleration feedforward ``M(R) [a_ref; alpha_ref]``;
3. gravity compensation ``w_g`` from pinocchio (:class:`~cubix_mission.dynamics.BodyModel`,
   converted from the LOCAL frame to world), ``w_ref = w_fb + w_g``;
4. tension distribution (paper eq. 2, :class:`~cubix_mission.tension.TensionSolver`);
5. winch inertia and friction compensation -> ``f_final``
   (:class:`~cubix_mission.winch.WinchCompensator`);
6. motor currents by paper eq. 3, clamped.

Anti-windup: the integrators stop while the wrench is not realised (solver
status not optimal), while any wire sits on ``f_max`` or while any current is
clamped; they are also bounded in magnitude. Wires on ``f_min`` are normal for
a redundant layout (the QP minimises ``||f||``) and do not stop integration.

Direct tension (the paper's outdoor and flying-anchor experiments commanded
wire tensions directly): :class:`DirectTensionController` turns tension
targets into currents through the same compensation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cubix_mission.dynamics import BodyModel
from cubix_mission.interfaces import RobotState, WinchCommand, WinchMode
from cubix_mission.kinematics import WireGeometry, WireLayout
from cubix_mission.robot import Robot
from cubix_mission.spatial import log_so3, matrix_from_quat_xyzw
from cubix_mission.tension import TensionSolution, TensionSolver, TensionStatus
from cubix_mission.winch import WinchCompensator

__all__ = ["PidGains", "PoseController", "DirectTensionController", "ControlOutput"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PidGains:
    """PID gains for position [N/m, N/(m s), N s/m] and orientation
    [N m/rad, N m/(rad s), N m s/rad], with integral bounds [m s], [rad s], and
    the drum damping about the reference wire speed [N s/m] (see
    :class:`~cubix_mission.winch.WinchCompensator`)."""

    kp: float = 1500.0
    ki: float = 1500.0
    kd: float = 160.0
    kp_rot: float = 40.0
    ki_rot: float = 40.0
    kd_rot: float = 4.0
    integral_limit: float = 0.02
    integral_limit_rot: float = 0.05
    wire_damping: float = 150.0

    def validate(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"PID gain {name} must be finite and >= 0, got {v!r}")


@dataclass
class ControlOutput:
    """Diagnostics of the last control step (arrays are reused between steps)."""

    feedback: Array = field(default_factory=lambda: np.zeros(6))
    gravity: Array = field(default_factory=lambda: np.zeros(6))
    reference: Array = field(default_factory=lambda: np.zeros(6))
    tension: TensionSolution | None = None
    tension_reference: Array | None = None
    tension_final: Array | None = None
    currents: Array | None = None
    clamped: NDArray[np.bool_] | None = None
    integrating: bool = True


def _build_command(
    num_winches: int, winches: tuple[int, ...], currents: Array, info: dict[str, Any]
) -> WinchCommand:
    """A fresh command (consumers may keep it): layout winches in CURRENT mode,
    the others braked."""
    modes = np.full(num_winches, int(WinchMode.BRAKE))
    all_currents = np.zeros(num_winches)
    all_currents[winches,] = currents
    modes[winches,] = int(WinchMode.CURRENT)
    return WinchCommand(all_currents, modes, info=info)


class PoseController:
    """Pose control of the body on the wires of ``layout`` (paper Sec. III-A).

    Args:
        robot: robot description.
        layout: the attached wires (winch -> anchor).
        gains: PID gains.
        rate_hz: control rate [Hz] (integration step).
        weight: Lambda of the tension QP (default :func:`~cubix_mission.tension.default_weight`).
        feedforward: add the rigid-body acceleration feedforward.
        f_min, f_max: tension bounds [N] (default: the robot's).
        tension_solver: ``"osqp"`` (reference) or ``"quadprog"`` (exact, faster), see
            :class:`~cubix_mission.tension.TensionSolver`.
    """

    def __init__(
        self,
        robot: Robot,
        layout: WireLayout,
        *,
        gains: PidGains | None = None,
        rate_hz: float = 1000.0,
        weight: ArrayLike | None = None,
        feedforward: bool = True,
        f_min: float | None = None,
        f_max: float | None = None,
        tension_solver: str = "osqp",
    ) -> None:
        if rate_hz <= 0 or not np.isfinite(rate_hz):
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        self.robot = robot
        self.layout = layout
        self.gains = gains or PidGains()
        self.gains.validate()
        self.dt = 1.0 / rate_hz
        self.feedforward = feedforward
        self.f_min = robot.f_min if f_min is None else f_min
        self.f_max = robot.f_max if f_max is None else f_max
        self.body = BodyModel(robot)
        self.geometry = WireGeometry(
            layout.exit_points(robot.exit_points_in_body), layout.anchors_in_world
        )
        self.solver = TensionSolver(
            layout.num_wires, self.f_min, self.f_max, weight, method=tension_solver
        )
        self.compensator = WinchCompensator(
            robot.winch, layout.num_wires, damping=self.gains.wire_damping
        )
        self.integral = np.zeros(6)
        self.output = ControlOutput()
        self._winch_idx = list(layout.winches)
        g = self.gains
        self._kp = np.array([g.kp] * 3 + [g.kp_rot] * 3)
        self._ki = np.array([g.ki] * 3 + [g.ki_rot] * 3)
        self._kd = np.array([g.kd] * 3 + [g.kd_rot] * 3)
        self._ilim = np.array([g.integral_limit] * 3 + [g.integral_limit_rot] * 3)
        self._e, self._ev = np.zeros(6), np.zeros(6)
        self._twist, self._acc = np.zeros(6), np.zeros(6)

    def reset(self) -> None:
        """Clear the integrators (at the start of a move)."""
        self.integral[:] = 0.0

    def set_payload(self, mass: float, offset_in_body: Array, inertia: Array) -> None:
        self.body.set_payload(mass, offset_in_body, inertia)

    def clear_payload(self) -> None:
        self.body.clear_payload()

    def step(self, state: RobotState, reference: Any) -> WinchCommand:
        """One control tick: state + pose reference -> winch currents.

        Args:
            state: measured state (odometry + encoders).
            reference: object with ``position``, ``rotation`` (3x3),
                ``linear_velocity``, ``angular_velocity``, ``linear_acceleration``,
                ``angular_acceleration`` (world frame, SI), e.g.
                :class:`cubix_mission.trajectory.Reference`.
        """
        out = self.output
        R = matrix_from_quat_xyzw(state.quat_xyzw)
        p = state.position_in_world
        e, ev, twist, acc = self._e, self._ev, self._twist, self._acc
        np.subtract(reference.position, p, out=e[:3])
        e[3:] = log_so3(reference.rotation @ R.T)
        twist[:3] = reference.linear_velocity
        twist[3:] = reference.angular_velocity
        acc[:3] = reference.linear_acceleration
        acc[3:] = reference.angular_acceleration
        ev[:3] = state.linear_velocity_in_world
        ev[3:] = state.angular_velocity_in_world
        np.subtract(twist, ev, out=ev)

        fb = out.feedback
        np.multiply(self._kp, e, out=fb)
        fb += self._ki * self.integral
        fb += self._kd * ev
        if self.feedforward:
            fb += self.body.spatial_inertia_in_world(R) @ acc
        out.gravity[:] = self.body.gravity_wrench(R, p)
        np.add(fb, out.gravity, out=out.reference)

        self.geometry.update(R, p)
        sol = self.solver.solve(self.geometry.W, out.reference)

        ldd = self.geometry.accelerations(twist, acc)
        speeds = state.wire_speeds[self._winch_idx]
        ldot_ref = self.geometry.length_rates(twist)
        f_final = self.compensator.compensate(sol.tensions, speeds, ldd, ldot_ref)
        currents = self.compensator.currents_from(f_final)

        integrating = (
            sol.status is TensionStatus.OPTIMAL
            and not sol.saturated_high.any()
            and not self.compensator.clamped.any()
        )
        if integrating:
            self.integral += e * self.dt
            np.clip(self.integral, -self._ilim, self._ilim, out=self.integral)
        out.tension = sol
        out.tension_reference = sol.tensions
        out.tension_final = f_final
        out.currents = currents
        out.clamped = self.compensator.clamped
        out.integrating = integrating
        return _build_command(
            self.robot.num_winches, self.layout.winches, currents, {"control": out}
        )


class DirectTensionController:
    """Direct tension commands (paper's outdoor and flying-anchor experiments).

    ``step(state, tensions)`` takes the target tension per wire of ``layout``
    [N] (clipped to ``[f_min, f_max]``), adds the friction compensation from the
    measured wire speeds (no reference acceleration exists, so no inertia term),
    optionally a wire-speed damping ``damping * l_dot`` [N s/m] that damps the
    swing of an underactuated hanging body (0 = the paper's pure tension
    command), and converts to currents by eq. 3.
    """

    def __init__(
        self,
        robot: Robot,
        layout: WireLayout,
        *,
        f_min: float | None = None,
        f_max: float | None = None,
        damping: float = 0.0,
    ) -> None:
        self.robot = robot
        self.layout = layout
        self.f_min = robot.f_min if f_min is None else f_min
        self.f_max = robot.f_max if f_max is None else f_max
        self.compensator = WinchCompensator(robot.winch, layout.num_wires, damping=damping)
        self.output = ControlOutput()
        self._winch_idx = list(layout.winches)
        self._zero_speeds = np.zeros(layout.num_wires)

    def step(self, state: RobotState, reference: Any) -> WinchCommand:
        f = np.asarray(reference, dtype=float)
        if f.shape != (self.layout.num_wires,) or not np.isfinite(f).all():
            raise ValueError(
                f"tension targets must be {self.layout.num_wires} finite numbers [N], got {f!r}"
            )
        f = np.clip(f, self.f_min, self.f_max)
        speeds = state.wire_speeds[self._winch_idx]
        f_final = self.compensator.compensate(f, speeds, None, self._zero_speeds)
        currents = self.compensator.currents_from(f_final)
        out = self.output
        out.tension_reference = f
        out.tension_final = f_final
        out.currents = currents
        out.clamped = self.compensator.clamped
        return _build_command(
            self.robot.num_winches, self.layout.winches, currents, {"control": out}
        )
