"""Controllers: the pose control loop of paper Sec. III-A and direct tension control.

Pose loop (paper Fig. "position_control_flow"), one :meth:`PoseController.step`:

1. errors from the spline reference: ``e_p = p_ref - p``, ``e_R = log(R_ref R^T)``
   (rotation error vector in world), velocity errors ``e_v``, ``e_w``;
2. PID feedback wrench (world, about the body centre)::

       w_fb = [Kp e_p + Ki int(e_p) + Kd e_v ; Kp_r e_R + Ki_r int(e_R) + Kd_r e_w]

   plus, as an extension to the paper (on by default, ``feedforward=False``
   turns it off), the rigid-body acceleration feedforward ``M(R) [a_ref; alpha_ref]``;
3. gravity compensation ``w_g = [m g e_z; (R c) x m g e_z]`` with the mass and
   CoM of the pinocchio model (:class:`~cubix_mission.dynamics.BodyModel`, body
   plus hooked payload, built at set-up), ``w_ref = w_fb + w_g``;
4. tension distribution (paper eq. 2, :mod:`cubix_mission.tension`);
5. winch inertia and friction compensation -> ``f_final``
   (:mod:`cubix_mission.winch`);
6. motor currents by paper eq. 3, clamped.

The numerics of a tick run in one compiled kernel
(:func:`~cubix_mission.control_kernels.pose_control_kernel`, numba); the classes
here validate at the boundary, own the kernel's arrays (built once, see
:attr:`PoseController.kernel_arrays`), pack the state and reference into them,
and return :class:`~cubix_mission.interfaces.WinchCommand` with the
:class:`ControlOutput` as its ``control``. With ``tension_solver="osqp"`` or
``"quadprog"`` (or when the compiled QP falls back to OSQP) the tick runs the
kernel's two halves around that solver.

Anti-windup: the integrators stop while the wrench is not realised (solver
status not optimal), while any wire sits on ``f_max`` or while any current is
clamped; they are also bounded in magnitude. Wires on ``f_min`` are normal for
a redundant layout (the QP minimises ``||f||``) and do not stop integration.

Direct tension (the paper's outdoor and flying-anchor experiments commanded
wire tensions directly): :class:`DirectTensionController` turns tension
targets into currents through the same compensation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cubix_mission import control_kernels as ck
from cubix_mission.dynamics import BodyModel
from cubix_mission.errors import ConfigError
from cubix_mission.interfaces import ControlOutput, RobotState, WinchCommand, WinchMode
from cubix_mission.kinematics import WireLayout
from cubix_mission.robot import Robot
from cubix_mission.tension import (
    SOLVER_NAMES,
    STATUS_FAILED,
    TENSION_STATUSES,
    TensionSolution,
    TensionSolver,
    TensionStatus,
    qp_work_size,
)
from cubix_mission.winch import NUM_WINCH_PARAMS, WinchCompensator

__all__ = ["PidGains", "PoseController", "DirectTensionController", "ControlOutput"]

Array = NDArray[np.float64]

_STATUS_CODES = {status: code for code, status in enumerate(TENSION_STATUSES)}
_SOLVER_CODES = {name: code for code, name in enumerate(SOLVER_NAMES)}


@dataclass(frozen=True)
class PidGains:
    """PID gains for position [N/m, N/(m s), N s/m] and orientation
    [N m/rad, N m/(rad s), N m s/rad], with integral bounds [m s], [rad s], and
    the drum damping about the reference wire speed [N s/m] (see
    :mod:`cubix_mission.winch`)."""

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
                raise ConfigError(f"PID gain {name} must be finite and >= 0, got {v!r}")


class _KernelBuffers:
    """The arrays shared by both controllers (see :mod:`cubix_mission.control_kernels`)."""

    def __init__(self, robot: Robot, layout: WireLayout, f_min: Array, f_max: Array) -> None:
        m = layout.num_wires
        self.params = np.zeros(ck.NUM_PARAMS)
        self.wires = np.zeros((ck.NUM_WIRE_ROWS, m))
        self.wires[ck.R_EXIT : ck.R_EXIT + 3] = layout.exit_points(robot.exit_points_in_body).T
        self.wires[ck.R_ANCHOR : ck.R_ANCHOR + 3] = layout.anchors_in_world.T
        self.wires[ck.R_F_MIN] = f_min
        self.wires[ck.R_F_MAX] = f_max
        self.wires[ck.R_WINCH] = layout.winches
        n = robot.num_winches
        self.inputs = np.zeros(ck.NUM_INPUTS + 2 * n)
        self.speeds = self.inputs[ck.I_WIRE_SPEEDS : ck.I_WIRE_SPEEDS + n]
        self.paid_out = self.inputs[ck.I_WIRE_SPEEDS + n :]  # the drum radius of eq. 3
        self.wire_out = np.zeros((ck.NUM_WIRE_OUT, m))
        self.flags = np.zeros((3, m), dtype=np.bool_)
        self.num_winches = robot.num_winches
        self.winch_index = np.asarray(layout.winches, dtype=np.int64)
        self.modes = np.full(robot.num_winches, int(WinchMode.BRAKE))
        self.modes[self.winch_index] = int(WinchMode.CURRENT)

    def winch_params(self) -> Array:
        return self.params[ck.P_WINCH : ck.P_WINCH + NUM_WINCH_PARAMS]

    def command(self, output: ControlOutput) -> WinchCommand:
        """A fresh command (its currents and modes may be kept; its ``control`` output
        is this controller's buffers, see :class:`ControlOutput`): layout winches in
        CURRENT mode, the others braked."""
        currents = np.zeros(self.num_winches)
        currents[self.winch_index] = self.wire_out[ck.W_CURRENT]
        return WinchCommand(currents, self.modes.copy(), control=output)


def _warm_up(kernel: Any, args: tuple[Array, ...], inputs: int | None) -> None:
    """Call ``kernel`` once on copies of its arguments (a unit quaternion as input), so
    that compiling or loading it from numba's cache happens at construction, not on
    the first control tick."""
    scratch = [a.copy() for a in args]
    if inputs is not None:
        scratch[inputs][ck.I_QUAT + 3] = 1.0
    kernel(*scratch)


def _bounds(robot: Robot, f_min: float | None, f_max: float | None) -> tuple[float, float]:
    lo = robot.f_min if f_min is None else f_min
    hi = robot.f_max if f_max is None else f_max
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo < hi):
        raise ConfigError(
            f"tension bounds must be finite with 0 <= f_min < f_max, got f_min={lo!r} N, "
            f"f_max={hi!r} N"
        )
    return float(lo), float(hi)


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
        tension_solver: ``"active_set"`` (default: the compiled QP inside the fused
            kernel, OSQP fallback), ``"osqp"`` (reference) or ``"quadprog"``, see
            :class:`~cubix_mission.tension.TensionSolver`.

    Raises:
        ValueError: bad rate, gains, bounds, weight or solver name.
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
        tension_solver: str = "active_set",
    ) -> None:
        if rate_hz <= 0 or not np.isfinite(rate_hz):
            raise ConfigError(f"rate_hz must be positive, got {rate_hz!r}")
        self.robot = robot
        self.layout = layout
        self.gains = gains or PidGains()
        self.gains.validate()
        self.dt = 1.0 / rate_hz
        self.feedforward = feedforward
        self.f_min, self.f_max = _bounds(robot, f_min, f_max)
        self.body = BodyModel(robot)
        m = layout.num_wires
        self.solver = TensionSolver(m, self.f_min, self.f_max, weight, method=tension_solver)
        buf = self._buf = _KernelBuffers(robot, layout, self.solver.f_min, self.solver.f_max)
        g = self.gains
        P = buf.params
        P[ck.P_KP : ck.P_KP + 6] = [g.kp] * 3 + [g.kp_rot] * 3
        P[ck.P_KI : ck.P_KI + 6] = [g.ki] * 3 + [g.ki_rot] * 3
        P[ck.P_KD : ck.P_KD + 6] = [g.kd] * 3 + [g.kd_rot] * 3
        P[ck.P_INTEGRAL_LIMIT : ck.P_INTEGRAL_LIMIT + 6] = [g.integral_limit] * 3 + [
            g.integral_limit_rot
        ] * 3
        P[ck.P_WEIGHT : ck.P_WEIGHT + 6] = self.solver.weight
        P[ck.P_DT] = self.dt
        P[ck.P_FEEDFORWARD] = float(feedforward)
        P[ck.P_QP_MAX_ITER] = self.solver.qp_params[-2 * m - 1]
        self.compensator = WinchCompensator(
            robot.winch, m, damping=g.wire_damping, params=buf.winch_params()
        )
        self._load_body()
        self.memory = np.zeros(6 + m)
        self.integral = self.memory[ck.M_INTEGRAL : ck.M_INTEGRAL + 6]
        self._active = self.memory[ck.M_ACTIVE :]
        self.out = np.zeros(ck.NUM_OUT)
        self.work = np.zeros(qp_work_size(m))
        self._compiled = tension_solver == "active_set"
        o, wo, fl = self.out, buf.wire_out, buf.flags
        self._tension = TensionSolution(
            wo[ck.W_TENSION_REF],
            o[ck.O_ACHIEVED : ck.O_ACHIEVED + 6],
            o[ck.O_RESIDUAL : ck.O_RESIDUAL + 6],
            fl[ck.F_LOW],
            fl[ck.F_HIGH],
            TensionStatus.OPTIMAL,
            0.0,
            0,
            tension_solver,
        )
        self.output = ControlOutput(
            feedback=o[ck.O_FEEDBACK : ck.O_FEEDBACK + 6],
            gravity=o[ck.O_GRAVITY : ck.O_GRAVITY + 6],
            reference=o[ck.O_REFERENCE : ck.O_REFERENCE + 6],
            tension=self._tension,
            tension_reference=wo[ck.W_TENSION_REF],
            tension_final=wo[ck.W_TENSION_FINAL],
            currents=wo[ck.W_CURRENT],
            clamped=fl[ck.F_CLAMPED],
            error=o[ck.O_ERROR : ck.O_ERROR + 6],
        )
        x = buf.inputs
        self._x_position = x[ck.I_POSITION : ck.I_POSITION + 3]
        self._x_quat = x[ck.I_QUAT : ck.I_QUAT + 4]
        self._x_velocity = x[ck.I_VELOCITY : ck.I_VELOCITY + 3]
        self._x_omega = x[ck.I_OMEGA : ck.I_OMEGA + 3]
        self._x_ref_position = x[ck.I_REF_POSITION : ck.I_REF_POSITION + 3]
        self._x_ref_rotation = x[ck.I_REF_ROTATION : ck.I_REF_ROTATION + 9].reshape(3, 3)
        self._x_ref_velocity = x[ck.I_REF_VELOCITY : ck.I_REF_VELOCITY + 3]
        self._x_ref_omega = x[ck.I_REF_OMEGA : ck.I_REF_OMEGA + 3]
        self._x_ref_acceleration = x[ck.I_REF_ACCELERATION : ck.I_REF_ACCELERATION + 3]
        self._x_ref_alpha = x[ck.I_REF_ALPHA : ck.I_REF_ALPHA + 3]
        self._args = (buf.params, buf.wires, x, self.memory, o, wo, fl, self.work)
        _warm_up(ck.pose_control_kernel, self._args, 2)
        _warm_up(ck.pose_wrench_kernel, self._args[:6], 2)
        a = self._args
        _warm_up(ck.pose_finish_kernel, (a[0], a[1], a[3], a[4], a[5], a[6]), None)

    # -- set-up ------------------------------------------------------------------------------
    def _load_body(self) -> None:
        """Mass model (body + payload, combined by pinocchio) into the kernel's constants."""
        P, body = self._buf.params, self.body
        P[ck.P_GRAVITY] = body.gravity
        P[ck.P_MASS] = body.mass
        P[ck.P_COM : ck.P_COM + 3] = body.com_in_body
        P[ck.P_INERTIA : ck.P_INERTIA + 36] = body.spatial_inertia_in_body.ravel()

    @property
    def kernel_arrays(self) -> tuple[Array, ...]:
        """``(params, wires, inputs, memory, out, wire_out, flags, work)``: the arguments of
        :func:`~cubix_mission.control_kernels.pose_control_kernel`, owned by this controller."""
        return self._args

    @property
    def wire_matrix(self) -> Array:
        """(6, m) view of ``W`` of the last step (paper eq. 1)."""
        return self._buf.wire_out[ck.W_MATRIX : ck.W_MATRIX + 6]

    def reset(self) -> None:
        """Clear the integrators (at the start of a move)."""
        self.integral[:] = 0.0

    def set_payload(self, mass: float, offset_in_body: Array, inertia: Array) -> None:
        self.body.set_payload(mass, offset_in_body, inertia)
        self._load_body()

    def clear_payload(self) -> None:
        self.body.clear_payload()
        self._load_body()

    # -- tick --------------------------------------------------------------------------------
    def step(self, state: RobotState, reference: Any) -> WinchCommand:
        """One control tick: state + pose reference -> winch currents.

        Args:
            state: measured state (odometry + encoders).
            reference: object with ``position``, ``rotation`` (3x3),
                ``linear_velocity``, ``angular_velocity``, ``linear_acceleration``,
                ``angular_acceleration`` (world frame, SI), e.g.
                :class:`cubix_mission.trajectory.Reference`.

        Raises:
            ValueError: arrays of the wrong shape, non-finite values, a zero
                quaternion, or an exit point on its anchor.
        """
        try:
            self._x_position[:] = state.position_in_world
            self._x_quat[:] = state.quat_xyzw
            self._x_velocity[:] = state.linear_velocity_in_world
            self._x_omega[:] = state.angular_velocity_in_world
            self._buf.speeds[:] = state.wire_speeds
            self._buf.paid_out[:] = state.wire_lengths
            self._x_ref_position[:] = reference.position
            self._x_ref_rotation[:] = reference.rotation
            self._x_ref_velocity[:] = reference.linear_velocity
            self._x_ref_omega[:] = reference.angular_velocity
            self._x_ref_acceleration[:] = reference.linear_acceleration
            self._x_ref_alpha[:] = reference.angular_acceleration
        except ValueError as e:
            raise ConfigError(
                f"state / reference arrays of the wrong shape (position 3, quat_xyzw 4, "
                f"velocities 3, wire_speeds and wire_lengths {self._buf.num_winches}, "
                f"rotation 3x3): {e}"
            ) from e
        t0 = time.perf_counter()
        if self._compiled:
            code = ck.pose_control_kernel(*self._args)
        else:
            code = ck.pose_wrench_kernel(*self._args[:6])
            if code == 0:
                code = self._finish_with(self.solver.solve(self.wire_matrix, self.output.reference))
        if code < 0:
            self.raise_for(code, state, reference)
        if code == STATUS_FAILED:
            self.fall_back_to_osqp()
        return self.publish(time.perf_counter() - t0)

    def fall_back_to_osqp(self) -> None:
        """Finish a tick whose compiled QP did not converge (kernel status
        ``STATUS_FAILED``) with OSQP on the same W and wrench, counted in
        ``solver.fallbacks``."""
        self.solver.fallbacks += 1
        sol = self.solver.solve_osqp(self.wire_matrix, self.output.reference)
        self.solver.warm_start_from(sol)
        self._active[:] = self.solver.warm_active
        self._finish_with(sol)

    def publish(self, solve_time: float) -> WinchCommand:
        """The command of the tick the kernel last ran (also after a compiled control
        cycle ran it), with :attr:`output` brought up to date."""
        o, sol = self.out, self._tension
        sol.status = TENSION_STATUSES[int(o[ck.O_STATUS])]
        sol.solve_time = solve_time
        sol.iterations = int(o[ck.O_ITERATIONS])
        sol.solver = SOLVER_NAMES[int(o[ck.O_SOLVER])]
        self.output.integrating = o[ck.O_INTEGRATING] != 0.0
        return self._buf.command(self.output)

    @property
    def compiled(self) -> bool:
        """Whether the tension QP runs inside the fused kernel (``"active_set"``)."""
        return self._compiled

    @property
    def winch_index(self) -> NDArray[np.int64]:
        """(m,) the robot winch of each layout wire."""
        return self._buf.winch_index

    def _finish_with(self, sol: TensionSolution) -> int:
        """Second kernel half with tensions from another solver."""
        buf, o = self._buf, self.out
        buf.wire_out[ck.W_TENSION_REF] = sol.tensions
        buf.flags[ck.F_LOW] = sol.saturated_low
        buf.flags[ck.F_HIGH] = sol.saturated_high
        o[ck.O_ACHIEVED : ck.O_ACHIEVED + 6] = sol.achieved
        o[ck.O_RESIDUAL : ck.O_RESIDUAL + 6] = sol.residual
        o[ck.O_STATUS] = code = _STATUS_CODES[sol.status]
        o[ck.O_ITERATIONS] = sol.iterations
        o[ck.O_SOLVER] = _SOLVER_CODES[sol.solver]
        a = self._args
        ck.pose_finish_kernel(a[0], a[1], a[3], a[4], a[5], a[6])
        return code

    def raise_for(self, code: int, state: RobotState, reference: Any) -> None:
        """Raise the ValueError of a negative kernel code (bad input, degenerate wire)."""
        if code == ck.DEGENERATE_WIRE:
            raise ConfigError(
                f"a wire has zero length (exit point on its anchor) at position "
                f"{np.asarray(state.position_in_world).tolist()}"
            )
        raise ConfigError(
            "state and reference must be finite with a non-zero quaternion; got position "
            f"{np.asarray(state.position_in_world).tolist()}, quat_xyzw "
            f"{np.asarray(state.quat_xyzw).tolist()}, reference position "
            f"{np.asarray(reference.position).tolist()}"
        )


class DirectTensionController:
    """Direct tension commands (paper's outdoor and flying-anchor experiments).

    ``step(state, tensions)`` takes the target tension per wire of ``layout``
    [N] (clipped to ``[f_min, f_max]``), adds the friction compensation from the
    measured wire speeds (no reference acceleration exists, so no inertia term),
    optionally a wire-speed damping ``damping * l_dot`` [N s/m] that damps the
    swing of an underactuated hanging body (0 = the paper's pure tension
    command; settable later through ``compensator.damping``), and converts to
    currents by eq. 3 (:func:`~cubix_mission.control_kernels.direct_tension_kernel`).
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
        self.f_min, self.f_max = _bounds(robot, f_min, f_max)
        m = layout.num_wires
        buf = self._buf = _KernelBuffers(robot, layout, self.f_min, self.f_max)
        self.compensator = WinchCompensator(
            robot.winch, m, damping=damping, params=buf.winch_params()
        )
        self._targets = np.zeros(m)
        wo = buf.wire_out
        self.output = ControlOutput(
            tension_reference=wo[ck.W_TENSION_REF],
            tension_final=wo[ck.W_TENSION_FINAL],
            currents=wo[ck.W_CURRENT],
            clamped=buf.flags[ck.F_CLAMPED],
        )
        self._args = (buf.params, buf.wires, buf.inputs, self._targets, wo, buf.flags)
        _warm_up(ck.direct_tension_kernel, self._args, None)

    @property
    def kernel_arrays(self) -> tuple[Array, ...]:
        """``(params, wires, inputs, targets, wire_out, flags)``: the arguments of
        :func:`~cubix_mission.control_kernels.direct_tension_kernel`."""
        return self._args

    def step(self, state: RobotState, reference: Any) -> WinchCommand:
        """Currents for the tension targets ``reference`` (m,) [N].

        Raises:
            ValueError: not ``m`` finite targets, or wire speeds of the wrong shape.
        """
        m = self.layout.num_wires
        f = np.asarray(reference, dtype=float)
        if f.shape != (m,):
            raise ConfigError(f"tension targets must be {m} finite numbers [N], got {f!r}")
        self._targets[:] = f
        try:
            self._buf.speeds[:] = state.wire_speeds
            self._buf.paid_out[:] = state.wire_lengths
        except ValueError as e:
            raise ConfigError(
                f"wire_speeds [m/s] and wire_lengths [m] must have {self._buf.num_winches} "
                f"entries: {e}"
            ) from e
        if ck.direct_tension_kernel(*self._args) != 0:
            raise ConfigError(
                f"tension targets must be {m} finite numbers [N] and wire speeds and lengths "
                f"finite, "
                f"got {f!r}, wire speeds {np.asarray(state.wire_speeds).tolist()}"
            )
        return self.publish()

    def publish(self) -> WinchCommand:
        """The command of the tick the kernel last ran (also after a compiled cycle)."""
        return self._buf.command(self.output)

    @property
    def targets(self) -> Array:
        """(m,) the kernel's tension targets [N], layout order (a compiled cycle writes them)."""
        return self._targets

    @property
    def winch_index(self) -> NDArray[np.int64]:
        """(m,) the robot winch of each layout wire."""
        return self._buf.winch_index
