"""Compiled 1 kHz control kernels: the numerics of the pose and direct-tension controllers.

Every kernel is ``@njit(cache=True)`` and takes and writes only numpy arrays and
scalars: preallocated outputs are passed in, nothing is returned but an int code.
Another ``@njit`` function (a batched 1 kHz loop) may call them directly; the
Python classes of :mod:`cubix_mission.control` build the arrays once
(:attr:`PoseController.kernel_arrays <cubix_mission.control.PoseController.kernel_arrays>`)
and wrap the calls.

Signatures (``m`` wires, ``n`` winches of the robot; all arrays float64 and
C-contiguous unless said otherwise)::

    pose_control_kernel(params, wires, inputs, memory, out, wire_out, flags, work) -> int
    pose_wrench_kernel(params, wires, inputs, memory, out, wire_out) -> int
    pose_finish_kernel(params, wires, memory, out, wire_out, flags) -> None
    direct_tension_kernel(params, wires, inputs, targets, wire_out, flags) -> int

- ``params`` (:data:`NUM_PARAMS`,) constants at the ``P_*`` offsets: PID gains
  ``kp, ki, kd`` (6 each: position [N/m, N/(m s), N s/m] then orientation
  [N m/rad, N m/(rad s), N m s/rad]), integral bounds (6) [m s, rad s], the
  tension QP's Lambda diagonal (6), ``dt`` [s], feedforward switch (0/1),
  gravity [m/s^2], mass [kg], CoM in body (3) [m], the 6x6 spatial inertia about
  the body centre in body axes (36, row-major, linear part first, pinocchio's
  ``Inertia.matrix()``), the QP iteration cap, then the winch block
  (:data:`NUM_WINCH_PARAMS` at ``P_WINCH``, see :mod:`cubix_mission.winch`).
- ``wires`` (:data:`NUM_WIRE_ROWS`, m) per-wire constants by row: exit point in
  body x, y, z [m], anchor in world x, y, z [m], ``f_min``, ``f_max`` [N], winch
  index (a float, into the robot's winches).
- ``inputs`` (:data:`NUM_INPUTS` + n,): measured position (3) [m], quat_xyzw
  (4, normalised here), linear (3) [m/s] and angular velocity (3) [rad/s] in
  world; reference position (3), rotation (9, row-major body -> world), linear
  and angular velocity (3 + 3), linear and angular acceleration (3 + 3) [m/s^2,
  rad/s^2]; then the measured wire speed of every winch (n) [m/s], then its
  measured paid-out length (n) [m] (the drum radius of eq. 3).
- ``memory`` (6 + m,) state kept between ticks: the PID integral (6) [m s,
  rad s], then the QP's working set (m; -1.0 on f_min, +1.0 on f_max, 0.0 free).
- ``out`` (:data:`NUM_OUT`,) written: pose error (6) [m, rad], feedback
  wrench (6), gravity wrench (6), reference wrench (6), achieved ``W f`` (6),
  residual (6) [N, N m], then tension status code, QP iterations, integrating
  (0/1), solver code (0 compiled active set; 1 OSQP, 2 quadprog when the
  caller solved the QP).
- ``wire_out`` (:data:`NUM_WIRE_OUT`, m) written by row: ``W`` (rows 0-5, paper
  eq. 1), reference wire speeds ``-W^T xi_ref`` [m/s], reference wire
  accelerations [m/s^2], measured wire speeds [m/s], reference tensions
  ``f_ref`` [N] (also the QP's warm start), ``f_final`` [N], currents [A],
  measured paid-out lengths [m].
- ``flags`` (3, m) bool written by row: on f_min, on f_max, current clamped.
- ``targets`` (m,) direct tension targets [N]; ``work``
  (:func:`~cubix_mission.tension.qp_work_size` (m),) scratch.

Return codes: a :mod:`cubix_mission.tension` status (``STATUS_OPTIMAL``,
``STATUS_UNREACHABLE``, or ``STATUS_FAILED``: the compiled QP did not converge,
the step was completed with the feasible iterate and status failed, which
stops integration; the Python wrapper then re-solves with OSQP and re-runs
:func:`pose_finish_kernel`); 0 for a successful wrench or direct step;
:data:`BAD_INPUT` (non-finite input or zero quaternion) or
:data:`DEGENERATE_WIRE` (an exit point on its anchor).

One tick of :func:`pose_control_kernel` (paper Sec. III-A, see
:mod:`cubix_mission.control`): :func:`pose_wrench_kernel` (errors with the SO(3)
log, PID, feedforward ``M(R) [a_ref; alpha_ref]``, gravity ``[m g e_z; (R c) x
m g e_z]``, ``W``, reference wire rates), the tension QP
(:func:`~cubix_mission.tension.tension_qp_kernel`), then :func:`pose_finish_kernel`
(winch compensation, eq. 3 currents with clamp flags, anti-windup integration).
A caller that solves the QP otherwise runs the first and the last with its
tensions, flags, achieved / residual wrench and status written in between.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cubix_mission.odometry_kernels import log_so3_of
from cubix_mission.tension import (
    STATUS_FAILED,
    STATUS_OPTIMAL,
    classify_tensions,
    solve_box_qp,
)
from cubix_mission.winch import NUM_WINCH_PARAMS, compensate_tensions, currents_from_tensions

__all__ = [
    "pose_control_kernel",
    "pose_wrench_kernel",
    "pose_finish_kernel",
    "direct_tension_kernel",
    "log_so3_kernel",
]

# -- params offsets ---------------------------------------------------------------------------
P_KP = 0
P_KI = 6
P_KD = 12
P_INTEGRAL_LIMIT = 18
P_WEIGHT = 24
P_DT = 30
P_FEEDFORWARD = 31
P_GRAVITY = 32
P_MASS = 33
P_COM = 34
P_INERTIA = 37
P_QP_MAX_ITER = 73
P_WINCH = 74
NUM_PARAMS = P_WINCH + NUM_WINCH_PARAMS

# -- wires rows --------------------------------------------------------------------------------
R_EXIT = 0
R_ANCHOR = 3
R_F_MIN = 6
R_F_MAX = 7
R_WINCH = 8
NUM_WIRE_ROWS = 9

# -- inputs offsets ----------------------------------------------------------------------------
I_POSITION = 0
I_QUAT = 3
I_VELOCITY = 7
I_OMEGA = 10
I_REF_POSITION = 13
I_REF_ROTATION = 16
I_REF_VELOCITY = 25
I_REF_OMEGA = 28
I_REF_ACCELERATION = 31
I_REF_ALPHA = 34
I_WIRE_SPEEDS = 37
NUM_INPUTS = 37  #: plus one wire speed and one paid-out length per winch

# -- memory offsets ----------------------------------------------------------------------------
M_INTEGRAL = 0
M_ACTIVE = 6

# -- out offsets -------------------------------------------------------------------------------
O_ERROR = 0
O_FEEDBACK = 6
O_GRAVITY = 12
O_REFERENCE = 18
O_ACHIEVED = 24
O_RESIDUAL = 30
O_STATUS = 36
O_ITERATIONS = 37
O_INTEGRATING = 38
O_SOLVER = 39
NUM_OUT = 40

# -- wire_out rows -----------------------------------------------------------------------------
W_MATRIX = 0
W_RATE_REF = 6
W_ACCELERATION_REF = 7
W_SPEED = 8
W_TENSION_REF = 9
W_TENSION_FINAL = 10
W_CURRENT = 11
W_PAID_OUT = 12
W_DIRECTION = 13
NUM_WIRE_OUT = 14

#: a target change [N] from one tick to the next that sets a wire's direction
DIRECTION_STEP = 1e-9

# -- flags rows --------------------------------------------------------------------------------
F_LOW = 0
F_HIGH = 1
F_CLAMPED = 2

# -- error codes -------------------------------------------------------------------------------
BAD_INPUT = -1
DEGENERATE_WIRE = -2


@njit(cache=True)
def log_so3_kernel(R, out):
    """Rotation vector (axis * angle, angle in [0, pi]) of the 3x3 ``R`` into ``out`` (3,)
    [rad] (:func:`cubix_mission.odometry_kernels.log_so3_of` on the flat matrix)."""
    log_so3_of(np.ascontiguousarray(R).reshape(9), out)


@njit(cache=True)
def _gather_speeds(wires, inputs, wire_out):
    n = (inputs.shape[0] - I_WIRE_SPEEDS) // 2
    for i in range(wires.shape[1]):
        k = int(wires[R_WINCH, i])
        if k < 0 or k >= n:
            return False
        v = inputs[I_WIRE_SPEEDS + k]
        paid = inputs[I_WIRE_SPEEDS + n + k]
        if not (math.isfinite(v) and math.isfinite(paid)):
            return False
        wire_out[W_SPEED, i] = v
        wire_out[W_PAID_OUT, i] = paid
    return True


@njit(cache=True)
def pose_wrench_kernel(params, wires, inputs, memory, out, wire_out):  # noqa: PLR0915
    """First half of a pose tick: errors, PID + feedforward + gravity -> reference
    wrench ``out[O_REFERENCE:]``, ``W`` and the reference wire rates into ``wire_out``,
    measured wire speeds gathered. Returns 0, :data:`BAD_INPUT` or :data:`DEGENERATE_WIRE`."""
    for k in range(I_WIRE_SPEEDS):
        if not math.isfinite(inputs[k]):
            return BAD_INPUT
    if not _gather_speeds(wires, inputs, wire_out):
        return BAD_INPUT
    qx, qy, qz, qw = inputs[I_QUAT], inputs[I_QUAT + 1], inputs[I_QUAT + 2], inputs[I_QUAT + 3]
    qn = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if qn == 0.0:
        return BAD_INPUT
    qx, qy, qz, qw = qx / qn, qy / qn, qz / qn, qw / qn
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (qy * qy + qz * qz)
    R[0, 1] = 2.0 * (qx * qy - qz * qw)
    R[0, 2] = 2.0 * (qx * qz + qy * qw)
    R[1, 0] = 2.0 * (qx * qy + qz * qw)
    R[1, 1] = 1.0 - 2.0 * (qx * qx + qz * qz)
    R[1, 2] = 2.0 * (qy * qz - qx * qw)
    R[2, 0] = 2.0 * (qx * qz - qy * qw)
    R[2, 1] = 2.0 * (qy * qz + qx * qw)
    R[2, 2] = 1.0 - 2.0 * (qx * qx + qy * qy)
    # e_R = log(R_ref R^T)
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += inputs[I_REF_ROTATION + 3 * i + k] * R[j, k]
            E[i, j] = s
    e = out[O_ERROR : O_ERROR + 6]
    log_so3_kernel(E, e[3:])
    for i in range(3):
        e[i] = inputs[I_REF_POSITION + i] - inputs[I_POSITION + i]
    # PID, in place in out[O_FEEDBACK:]
    integral = memory[M_INTEGRAL : M_INTEGRAL + 6]
    fb = out[O_FEEDBACK : O_FEEDBACK + 6]
    for i in range(6):
        if i < 3:
            ev = inputs[I_REF_VELOCITY + i] - inputs[I_VELOCITY + i]
        else:
            ev = inputs[I_REF_OMEGA + i - 3] - inputs[I_OMEGA + i - 3]
        fb[i] = params[P_KP + i] * e[i] + params[P_KI + i] * integral[i] + params[P_KD + i] * ev
    if params[P_FEEDFORWARD] != 0.0:
        # M_world acc = X M_body X^T acc with X = diag(R, R).
        ab = np.empty(6)
        for i in range(3):
            s0 = 0.0
            s1 = 0.0
            for k in range(3):
                s0 += R[k, i] * inputs[I_REF_ACCELERATION + k]
                s1 += R[k, i] * inputs[I_REF_ALPHA + k]
            ab[i], ab[3 + i] = s0, s1
        mb = np.empty(6)
        for i in range(6):
            s = 0.0
            for k in range(6):
                s += params[P_INERTIA + 6 * i + k] * ab[k]
            mb[i] = s
        for i in range(3):
            s0 = 0.0
            s1 = 0.0
            for k in range(3):
                s0 += R[i, k] * mb[k]
                s1 += R[i, k] * mb[3 + k]
            fb[i] += s0
            fb[3 + i] += s1
    # Gravity: [m g e_z; (R c) x (m g e_z)]
    weight = params[P_MASS] * params[P_GRAVITY]
    c0 = R[0, 0] * params[P_COM] + R[0, 1] * params[P_COM + 1] + R[0, 2] * params[P_COM + 2]
    c1 = R[1, 0] * params[P_COM] + R[1, 1] * params[P_COM + 1] + R[1, 2] * params[P_COM + 2]
    g = out[O_GRAVITY : O_GRAVITY + 6]
    g[0], g[1], g[2] = 0.0, 0.0, weight
    g[3], g[4], g[5] = c1 * weight, -c0 * weight, 0.0
    for i in range(6):
        out[O_REFERENCE + i] = fb[i] + g[i]
    # Wire matrix (eq. 1) and reference wire rates.
    p0, p1, p2 = inputs[I_POSITION], inputs[I_POSITION + 1], inputs[I_POSITION + 2]
    v0, v1, v2 = inputs[I_REF_VELOCITY], inputs[I_REF_VELOCITY + 1], inputs[I_REF_VELOCITY + 2]
    w0, w1, w2 = inputs[I_REF_OMEGA], inputs[I_REF_OMEGA + 1], inputs[I_REF_OMEGA + 2]
    a0, a1, a2 = (
        inputs[I_REF_ACCELERATION],
        inputs[I_REF_ACCELERATION + 1],
        inputs[I_REF_ACCELERATION + 2],
    )
    al0, al1, al2 = inputs[I_REF_ALPHA], inputs[I_REF_ALPHA + 1], inputs[I_REF_ALPHA + 2]
    for i in range(wires.shape[1]):
        b0, b1, b2 = wires[R_EXIT, i], wires[R_EXIT + 1, i], wires[R_EXIT + 2, i]
        r0 = R[0, 0] * b0 + R[0, 1] * b1 + R[0, 2] * b2
        r1 = R[1, 0] * b0 + R[1, 1] * b1 + R[1, 2] * b2
        r2 = R[2, 0] * b0 + R[2, 1] * b1 + R[2, 2] * b2
        d0 = wires[R_ANCHOR, i] - p0 - r0
        d1 = wires[R_ANCHOR + 1, i] - p1 - r1
        d2 = wires[R_ANCHOR + 2, i] - p2 - r2
        length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if length < 1e-9:
            return DEGENERATE_WIRE
        s0, s1, s2 = d0 / length, d1 / length, d2 / length
        m0, m1, m2 = r1 * s2 - r2 * s1, r2 * s0 - r0 * s2, r0 * s1 - r1 * s0
        wire_out[W_MATRIX, i], wire_out[W_MATRIX + 1, i], wire_out[W_MATRIX + 2, i] = s0, s1, s2
        wire_out[W_MATRIX + 3, i], wire_out[W_MATRIX + 4, i] = m0, m1
        wire_out[W_MATRIX + 5, i] = m2
        wire_out[W_RATE_REF, i] = -(s0 * v0 + s1 * v1 + s2 * v2 + m0 * w0 + m1 * w1 + m2 * w2)
        # u = v + omega x rho; udot = a + alpha x rho + omega x (omega x rho)
        x0, x1, x2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0
        u0, u1, u2 = v0 + x0, v1 + x1, v2 + x2
        ud0 = a0 + al1 * r2 - al2 * r1 + w1 * x2 - w2 * x1
        ud1 = a1 + al2 * r0 - al0 * r2 + w2 * x0 - w0 * x2
        ud2 = a2 + al0 * r1 - al1 * r0 + w0 * x1 - w1 * x0
        su = s0 * u0 + s1 * u1 + s2 * u2
        wire_out[W_ACCELERATION_REF, i] = (u0 * u0 + u1 * u1 + u2 * u2 - su * su) / length - (
            s0 * ud0 + s1 * ud1 + s2 * ud2
        )
    return 0


@njit(cache=True)
def _winch_currents(params, wire_out, flags, direction_row):
    """Winch compensation of the reference tensions, then eq. 3 currents with clamp flags;
    the gear's back-drive gain goes by the wire speeds of row ``direction_row``."""
    winch = params[P_WINCH : P_WINCH + NUM_WINCH_PARAMS]
    compensate_tensions(
        winch,
        wire_out[W_TENSION_REF],
        wire_out[W_SPEED],
        wire_out[W_ACCELERATION_REF],
        wire_out[W_RATE_REF],
        wire_out[W_TENSION_FINAL],
        wire_out[W_PAID_OUT],
    )
    currents_from_tensions(
        winch,
        wire_out[W_TENSION_FINAL],
        wire_out[W_CURRENT],
        flags[F_CLAMPED],
        wire_out[W_PAID_OUT],
        wire_out[direction_row],
    )


@njit(cache=True)
def pose_finish_kernel(params, wires, memory, out, wire_out, flags):
    """Second half of a pose tick, from the tensions in ``wire_out[W_TENSION_REF]``,
    the flags rows 0-1 and the status in ``out[O_STATUS]``: winch compensation,
    eq. 3 currents with clamp flags, anti-windup (integrate only if the status is
    optimal, no wire on f_max and no current clamped; bounded integral)."""
    _winch_currents(params, wire_out, flags, W_RATE_REF)  # the way each wire is to go
    integrating = int(out[O_STATUS]) == STATUS_OPTIMAL
    for i in range(wires.shape[1]):
        if flags[F_HIGH, i] or flags[F_CLAMPED, i]:
            integrating = False
    if integrating:
        dt = params[P_DT]
        for i in range(6):
            lim = params[P_INTEGRAL_LIMIT + i]
            x = memory[M_INTEGRAL + i] + out[O_ERROR + i] * dt
            memory[M_INTEGRAL + i] = min(max(x, -lim), lim)
    out[O_INTEGRATING] = 1.0 if integrating else 0.0


@njit(cache=True)
def pose_control_kernel(params, wires, inputs, memory, out, wire_out, flags, work):
    """One fused pose tick: :func:`pose_wrench_kernel`, the compiled tension QP
    (warm-started from ``wire_out[W_TENSION_REF]`` and ``memory[M_ACTIVE:]``), then
    :func:`pose_finish_kernel`. Returns the tension status code (see the module
    docstring) or a negative error code (nothing after the error is written)."""
    code = pose_wrench_kernel(params, wires, inputs, memory, out, wire_out)
    if code != 0:
        return code
    m = wires.shape[1]
    W = wire_out[W_MATRIX : W_MATRIX + 6]
    wrench = out[O_REFERENCE : O_REFERENCE + 6]
    f = wire_out[W_TENSION_REF]
    active = memory[M_ACTIVE : M_ACTIVE + m]
    iters = solve_box_qp(
        W,
        wrench,
        params[P_WEIGHT : P_WEIGHT + 6],
        wires[R_F_MIN],
        wires[R_F_MAX],
        f,
        active,
        work,
        int(params[P_QP_MAX_ITER]),
    )
    status = classify_tensions(
        W,
        wrench,
        wires[R_F_MIN],
        wires[R_F_MAX],
        f,
        out[O_ACHIEVED : O_ACHIEVED + 6],
        out[O_RESIDUAL : O_RESIDUAL + 6],
        flags[F_LOW],
        flags[F_HIGH],
    )
    if iters < 0:
        status = STATUS_FAILED
        for i in range(m):
            active[i] = 0.0
        iters = 0
    out[O_STATUS] = status
    out[O_ITERATIONS] = iters
    out[O_SOLVER] = 0.0
    pose_finish_kernel(params, wires, memory, out, wire_out, flags)
    return status


@njit(cache=True)
def direct_tension_kernel(params, wires, inputs, targets, wire_out, flags):
    """Direct tension tick: targets clipped to ``[f_min, f_max]`` into
    ``wire_out[W_TENSION_REF]``, friction compensation from the measured wire speeds
    (no inertia term: no reference acceleration), damping about zero wire speed,
    eq. 3 currents with clamp flags. Only the wire speeds and paid-out lengths of
    ``inputs`` are read.
    Returns 0 or :data:`BAD_INPUT`."""
    if not _gather_speeds(wires, inputs, wire_out):
        return BAD_INPUT
    for i in range(wires.shape[1]):
        f = targets[i]
        if not math.isfinite(f):
            return BAD_INPUT
        f = min(max(f, wires[R_F_MIN, i]), wires[R_F_MAX, i])
        # the way the wire is to go, from its target's last change (kept while it holds):
        # a falling target lets the wire out, a rising one winds it in
        previous = wire_out[W_TENSION_REF, i]
        if f < previous - DIRECTION_STEP:
            wire_out[W_DIRECTION, i] = 1.0
        elif f > previous + DIRECTION_STEP:
            wire_out[W_DIRECTION, i] = -1.0
        wire_out[W_TENSION_REF, i] = f
        wire_out[W_ACCELERATION_REF, i] = 0.0
        wire_out[W_RATE_REF, i] = 0.0
        flags[F_LOW, i] = f <= wires[R_F_MIN, i]
        flags[F_HIGH, i] = f >= wires[R_F_MAX, i]
    _winch_currents(params, wire_out, flags, W_DIRECTION)
    return 0
