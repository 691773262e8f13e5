"""Compiled numerics of the odometry pipeline (numba ``@njit``, arrays and scalars only).

The one implementation of the odometry filter: :class:`cubix_mission.odometry.OdometryFilter`
is a thin Python shell around these kernels, and a batched njit loop can call
them directly. filterpy's ``KalmanFilter`` is the reference the tests compare with.

The filter of :class:`~cubix_mission.odometry.OdometryFilter` (state ``[x; xdot]``
per block, F, Q, H, R all of the form ``A kron I3``, and a diagonal ``P0`` with
the same values on the three axes) keeps ``P = P2 kron I3``: the three axes of
a block share one 2x2 covariance and one gain. Each block is therefore three
closed-form scalar constant-velocity filters, with Joseph-form updates as in
filterpy.

Array layouts (float64, C order; rotations row-major, 9 entries):

- ``sample`` (:data:`SAMPLE_SIZE` = 20), one camera sample:
  ``[0]`` t [s], ``[1]`` confidence (NaN = unknown), ``[2:11]`` R camera->odom,
  ``[11:14]`` camera position in odom [m], ``[14:17]`` camera velocity in odom
  [m/s], ``[17:20]`` angular velocity in odom [rad/s].
- ``params`` (:data:`FILTER_PARAMS_SIZE` = 35), constant configuration:
  ``[0:9]`` R body->camera, ``[9:12]`` body centre in camera [m] (the inverse
  mounting), ``[12:21]`` R odom->world, ``[21:24]`` odom origin in world [m],
  ``[24]`` position_noise [m], ``[25]`` orientation_noise [rad], ``[26]``
  linear_velocity_noise [m/s], ``[27]`` angular_velocity_noise [rad/s], ``[28]``
  acceleration_noise [m/s^2/sqrt(Hz)], ``[29]`` angular_acceleration_noise,
  ``[30]`` fuse_velocity (1.0 / 0.0), ``[31]`` max_prediction [s], ``[32]``
  reset_distance [m], ``[33]`` reset_angle [rad], ``[34]`` reset_gap [s].
  Built by :func:`filter_params`.
- ``state`` (:data:`FILTER_STATE_SIZE` = 30), written by the kernels:
  ``[0]`` time of the last fused sample (NaN = not initialised), ``[1:4]`` p,
  ``[4:7]`` v (world), ``[7:10]`` rotation error d, ``[10:13]`` omega (world),
  ``[13:16]`` translation covariance per axis ``(P_xx, P_xv, P_vv)``,
  ``[16:19]`` rotation covariance per axis, ``[19:28]`` R_ref, ``[28]``
  rejected count, ``[29]`` reset count (counts as floats).
- ``body`` (:data:`BODY_SIZE` = 23), a body state in world: ``[0:3]`` position
  [m], ``[3:12]`` R body->world, ``[12:15]`` velocity of the centre [m/s],
  ``[15:18]`` angular velocity [rad/s], ``[18:22]`` quat_xyzw (w >= 0),
  ``[22]`` age of the estimate [s].

Kernels (all ``@njit(cache=True)``, callable from other njit functions):

- ``compute_body_from_camera(sample, params, body) -> None``: the rigid-body
  map with the lever-arm term; fills ``body[0:22]`` (uses ``params[0:24]``).
- ``odometry_filter_update(state, params, sample) -> int``: fuse one sample;
  returns :data:`UPDATE_REJECTED` (0), :data:`UPDATE_FUSED` (1),
  :data:`UPDATE_INITIALISED` (2) or :data:`UPDATE_RESET` (3, a jump).
- ``odometry_filter_estimate(state, params, t, body) -> bool``: predict to
  ``t`` (latency compensation), fill ``body``; False if not initialised.
- ``quat_xyzw_from_rotation(R9, out4) -> None``, ``exp_so3_into(phi, out9)``,
  ``log_so3_of(R9, out3)``: SO(3) helpers on flat arrays, the same formulas and
  branches as :mod:`cubix_mission.spatial`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "SAMPLE_SIZE",
    "FILTER_PARAMS_SIZE",
    "FILTER_STATE_SIZE",
    "BODY_SIZE",
    "UPDATE_REJECTED",
    "UPDATE_FUSED",
    "UPDATE_INITIALISED",
    "UPDATE_RESET",
    "filter_params",
    "new_filter_state",
    "compute_body_from_camera",
    "odometry_filter_update",
    "odometry_filter_estimate",
    "quat_xyzw_from_rotation",
    "exp_so3_into",
    "log_so3_of",
]

SAMPLE_SIZE = 20
FILTER_PARAMS_SIZE = 35
FILTER_STATE_SIZE = 30
BODY_SIZE = 23

UPDATE_REJECTED = 0  #: confidence 0 or a timestamp not after the last one
UPDATE_FUSED = 1  #: predicted and updated
UPDATE_INITIALISED = 2  #: first sample, or after a gap above reset_gap
UPDATE_RESET = 3  #: innovation above reset_distance / reset_angle: re-initialised


def filter_params(
    transform_body_to_camera: np.ndarray,
    transform_odom_to_world: np.ndarray,
    noises: tuple[float, float, float, float, float, float],
    fuse_velocity: bool,
    max_prediction: float,
    reset_distance: float,
    reset_angle: float,
    reset_gap: float,
) -> np.ndarray:
    """The ``params`` array (module docstring) from validated values.

    ``noises``: position, orientation, linear velocity, angular velocity,
    acceleration and angular acceleration noise, in that order.
    """
    p = np.empty(FILTER_PARAMS_SIZE)
    p[0:9] = transform_body_to_camera[:3, :3].ravel()
    p[9:12] = transform_body_to_camera[:3, 3]
    p[12:21] = transform_odom_to_world[:3, :3].ravel()
    p[21:24] = transform_odom_to_world[:3, 3]
    p[24:30] = noises
    p[30] = 1.0 if fuse_velocity else 0.0
    p[31:35] = (max_prediction, reset_distance, reset_angle, reset_gap)
    return p


def new_filter_state() -> np.ndarray:
    """An uninitialised ``state`` array (t = NaN, counts 0)."""
    s = np.zeros(FILTER_STATE_SIZE)
    s[0] = math.nan
    s[19:28] = np.eye(3).ravel()
    return s


# ------------------------------------------------------------------ SO(3) on flat arrays


@njit(cache=True)
def _mat3(a, ia, b, ib, out, io):
    """``out[io:io+9] = a[ia:ia+9] @ b[ib:ib+9]`` (row-major 3x3)."""
    for i in range(3):
        for j in range(3):
            out[io + 3 * i + j] = (
                a[ia + 3 * i] * b[ib + j]
                + a[ia + 3 * i + 1] * b[ib + 3 + j]
                + a[ia + 3 * i + 2] * b[ib + 6 + j]
            )


@njit(cache=True)
def _mat3_vec(a, ia, x, ix, out, io):
    """``out[io:io+3] = a[ia:ia+9] @ x[ix:ix+3]``."""
    for i in range(3):
        out[io + i] = (
            a[ia + 3 * i] * x[ix] + a[ia + 3 * i + 1] * x[ix + 1] + a[ia + 3 * i + 2] * x[ix + 2]
        )


@njit(cache=True)
def exp_so3_into(phi, out):
    """Rodrigues: ``out[0:9] = exp([phi]x)`` (as :func:`cubix_mission.spatial.exp_so3`)."""
    x, y, z = phi[0], phi[1], phi[2]
    theta = math.sqrt(x * x + y * y + z * z)
    if theta < 1e-8:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    # I + a K + b K^2 with K = [phi]x, K^2 = phi phi^T - theta^2 I
    out[0] = 1.0 + b * (-y * y - z * z)
    out[1] = -a * z + b * x * y
    out[2] = a * y + b * x * z
    out[3] = a * z + b * x * y
    out[4] = 1.0 + b * (-x * x - z * z)
    out[5] = -a * x + b * y * z
    out[6] = -a * y + b * x * z
    out[7] = a * x + b * y * z
    out[8] = 1.0 + b * (-x * x - y * y)


@njit(cache=True)
def log_so3_of(R, out):
    """``out[0:3] = log(R)`` (angle in [0, pi]), as :func:`cubix_mission.spatial.log_so3`."""
    cos_theta = max(-1.0, min(1.0, 0.5 * (R[0] + R[4] + R[8] - 1.0)))
    theta = math.acos(cos_theta)
    v0, v1, v2 = R[7] - R[5], R[2] - R[6], R[3] - R[1]
    if theta < 1e-6:
        out[0], out[1], out[2] = 0.5 * v0, 0.5 * v1, 0.5 * v2
        return
    if math.pi - theta < 1e-4:
        # Near pi the antisymmetric part vanishes: take the axis from R + I.
        k = 0
        if 0.5 * (R[4] + 1.0) > 0.5 * (R[0] + 1.0):
            k = 1
        if 0.5 * (R[8] + 1.0) > 0.5 * (R[3 * k + k] + 1.0):
            k = 2
        bkk = max(0.5 * (R[3 * k + k] + 1.0), 1e-300)
        ax = np.empty(3)
        for i in range(3):
            ax[i] = 0.5 * (R[3 * i + k] + (1.0 if i == k else 0.0)) / math.sqrt(bkk)
        n = math.sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2])
        sign = 1.0 if (ax[0] * v0 + ax[1] * v1 + ax[2] * v2) >= 0.0 else -1.0
        for i in range(3):
            out[i] = sign * theta * ax[i] / n
        return
    f = theta / (2.0 * math.sin(theta))
    out[0], out[1], out[2] = f * v0, f * v1, f * v2


@njit(cache=True)
def quat_xyzw_from_rotation(R, out):
    """``out[0:4]`` = unit quaternion xyzw, w >= 0 (as ``spatial.quat_xyzw_from_matrix``)."""
    tr = R[0] + R[4] + R[8]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x, y, z, w = (R[7] - R[5]) / s, (R[2] - R[6]) / s, (R[3] - R[1]) / s, 0.25 * s
    elif R[0] > R[4] and R[0] > R[8]:
        s = 2.0 * math.sqrt(1.0 + R[0] - R[4] - R[8])
        x, y, z, w = 0.25 * s, (R[1] + R[3]) / s, (R[2] + R[6]) / s, (R[7] - R[5]) / s
    elif R[4] > R[8]:
        s = 2.0 * math.sqrt(1.0 + R[4] - R[0] - R[8])
        x, y, z, w = (R[1] + R[3]) / s, 0.25 * s, (R[5] + R[7]) / s, (R[2] - R[6]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[8] - R[0] - R[4])
        x, y, z, w = (R[2] + R[6]) / s, (R[5] + R[7]) / s, 0.25 * s, (R[3] - R[1]) / s
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if w < 0.0:
        n = -n
    out[0], out[1], out[2], out[3] = x / n, y / n, z / n, w / n


# ------------------------------------------------------------------ camera -> body


@njit(cache=True)
def compute_body_from_camera(sample, params, body):
    """Body pose and twist in world from a camera sample (fills ``body[0:22]``).

    .. math::

        T_{b \\to w} = T_{o \\to w} T_{c \\to o} T_{b \\to c}, \\quad
        \\omega = R_{o \\to w} \\omega_c, \\quad
        v = R_{o \\to w} v_c + \\omega \\times (p_b - p_c)
    """
    R_cw = np.empty(9)
    _mat3(params, 12, sample, 2, R_cw, 0)
    p_cw = np.empty(3)
    _mat3_vec(params, 12, sample, 11, p_cw, 0)
    for i in range(3):
        p_cw[i] += params[21 + i]
    _mat3(R_cw, 0, params, 0, body, 3)  # R body->world
    lever = np.empty(3)  # body centre minus camera, world
    _mat3_vec(R_cw, 0, params, 9, lever, 0)
    for i in range(3):
        body[i] = lever[i] + p_cw[i]
    _mat3_vec(params, 12, sample, 17, body, 15)  # omega in world
    _mat3_vec(params, 12, sample, 14, body, 12)
    wx, wy, wz = body[15], body[16], body[17]
    body[12] += wy * lever[2] - wz * lever[1]
    body[13] += wz * lever[0] - wx * lever[2]
    body[14] += wx * lever[1] - wy * lever[0]
    quat_xyzw_from_rotation(body[3:12], body[18:22])


# ------------------------------------------------------------------ the filter


@njit(cache=True)
def _initialise(state, params, t, body):
    rates = params[30] != 0.0
    for i in range(3):
        state[1 + i] = body[i]
        state[4 + i] = body[12 + i] if rates else 0.0
        state[7 + i] = 0.0
        state[10 + i] = body[15 + i] if rates else 0.0
    # Without a velocity measurement the first rate is unknown: 1 m/s (rad/s) std.
    for block in range(2):
        value_noise, rate_noise = params[24 + block], params[26 + block]
        j = 13 + 3 * block
        state[j] = value_noise * value_noise
        state[j + 1] = 0.0
        state[j + 2] = rate_noise * rate_noise if rates else 1.0
    for i in range(9):
        state[19 + i] = body[3 + i]
    state[0] = t


@njit(cache=True)
def _predict(state, ix, iv, ip, dt, q):
    """``x <- F x``, ``P <- F P F^T + Q`` for the three axes of one block."""
    for i in range(3):
        state[ix + i] += dt * state[iv + i]
    a, b, c = state[ip], state[ip + 1], state[ip + 2]
    state[ip] = a + 2.0 * dt * b + dt * dt * c + q * dt * dt * dt / 3.0
    state[ip + 1] = b + dt * c + q * dt * dt / 2.0
    state[ip + 2] = c + q * dt


@njit(cache=True)
def _correct(state, ix, iv, ip, zx, zv, r1, r2, rates):
    """Kalman update of one block (Joseph form) on ``z = [x; v]`` or ``z = x``."""
    a, b, c = state[ip], state[ip + 1], state[ip + 2]
    if rates:
        s11, s22 = a + r1, c + r2
        det = s11 * s22 - b * b
        k11, k12 = (a * s22 - b * b) / det, b * r1 / det
        k21, k22 = b * r2 / det, (c * s11 - b * b) / det
    else:
        k11, k12, k21, k22 = a / (a + r1), 0.0, b / (a + r1), 0.0
    for i in range(3):
        yx = zx[i] - state[ix + i]
        yv = zv[i] - state[iv + i] if rates else 0.0
        state[ix + i] += k11 * yx + k12 * yv
        state[iv + i] += k21 * yx + k22 * yv
    # P <- M P M^T + K R K^T with M = I - K H
    m11, m12, m21, m22 = 1.0 - k11, -k12, -k21, 1.0 - k22
    t11, t12 = m11 * a + m12 * b, m11 * b + m12 * c
    t21, t22 = m21 * a + m22 * b, m21 * b + m22 * c
    state[ip] = t11 * m11 + t12 * m12 + k11 * k11 * r1 + k12 * k12 * r2
    state[ip + 1] = t11 * m21 + t12 * m22 + k11 * k21 * r1 + k12 * k22 * r2
    state[ip + 2] = t21 * m21 + t22 * m22 + k21 * k21 * r1 + k22 * k22 * r2


@njit(cache=True)
def odometry_filter_update(state, params, sample):
    """Fuse one camera sample (the rules of ``OdometryFilter``); return an ``UPDATE_*`` code."""
    t = sample[0]
    t_last = state[0]
    initialised = not math.isnan(t_last)
    if sample[1] == 0.0 or (initialised and t <= t_last):
        state[28] += 1.0
        return UPDATE_REJECTED
    body = np.empty(BODY_SIZE)
    compute_body_from_camera(sample, params, body)
    if not initialised or t - t_last > params[34]:
        _initialise(state, params, t, body)
        return UPDATE_INITIALISED
    dt = t - t_last
    qp, qr = params[28] * params[28], params[29] * params[29]
    _predict(state, 1, 4, 13, dt, qp)
    _predict(state, 7, 10, 16, dt, qr)
    # rotation innovation d = log(R_meas R_ref^T)
    Rt = np.empty(9)
    for i in range(3):
        for j in range(3):
            Rt[3 * i + j] = state[19 + 3 * j + i]
    E = np.empty(9)
    _mat3(body, 3, Rt, 0, E, 0)
    d = np.empty(3)
    log_so3_of(E, d)
    jump2 = turn2 = 0.0
    for i in range(3):
        jump2 += (body[i] - state[1 + i]) ** 2
        turn2 += (d[i] - state[7 + i]) ** 2
    if math.sqrt(jump2) > params[32] or math.sqrt(turn2) > params[33]:
        state[29] += 1.0
        _initialise(state, params, t, body)
        return UPDATE_RESET
    rates = params[30] != 0.0
    r_p, r_v, r_d, r_w = params[24] ** 2, params[26] ** 2, params[25] ** 2, params[27] ** 2
    _correct(state, 1, 4, 13, body[0:3], body[12:15], r_p, r_v, rates)
    _correct(state, 7, 10, 16, d, body[15:18], r_d, r_w, rates)
    # fold d into R_ref and reset it
    exp_so3_into(state[7:10], E)
    _mat3(E, 0, state, 19, Rt, 0)
    for i in range(9):
        state[19 + i] = Rt[i]
    for i in range(3):
        state[7 + i] = 0.0
    state[0] = t
    return UPDATE_FUSED


@njit(cache=True)
def odometry_filter_estimate(state, params, t, body):
    """Predict to time ``t`` [s] over ``h = clip(t - t_last, 0, max_prediction)``.

    ``p + h v`` and ``exp([d + h omega]x) R_ref``; ``body[22]`` is the age
    ``max(t - t_last, 0)``. Returns False (``body`` untouched) if not initialised.
    """
    t_last = state[0]
    if math.isnan(t_last):
        return False
    age = max(t - t_last, 0.0)
    h = min(age, params[31])
    phi = np.empty(3)
    for i in range(3):
        body[i] = state[1 + i] + h * state[4 + i]
        phi[i] = state[7 + i] + h * state[10 + i]
        body[12 + i] = state[4 + i]
        body[15 + i] = state[10 + i]
    E = np.empty(9)
    exp_so3_into(phi, E)
    _mat3(E, 0, state, 19, body, 3)
    quat_xyzw_from_rotation(body[3:12], body[18:22])
    body[22] = age
    return True
