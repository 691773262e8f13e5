"""Compiled evaluation of the cubic SO(3) splines of :mod:`cubix_mission.trajectory`.

The control loop samples its pose reference at every control tick (1 kHz); a
batched loop samples it from compiled code. One implementation serves both:
:meth:`cubix_mission.trajectory.Trajectory.sample` and
:meth:`~cubix_mission.trajectory.CubicSegment.evaluate` call these kernels.

Signatures (float64, C-contiguous)::

    evaluate_segment(coefficients, rotation_s, tau, out) -> None
    sample_trajectory(knots, coefficients, rotations, holds, t, out) -> None

- ``coefficients`` (4, 6) of one segment (rows c0..c3 of ``y(tau) = c0 + c1 tau +
  c2 tau^2 + c3 tau^3``, ``y = [position; phi]``), or (K, 4, 6) for K segments;
- ``rotation_s`` (3, 3) the segment's start rotation, or ``rotations`` (K, 3, 3);
- ``knots`` (K + 1,) absolute knot times [s];
- ``holds`` (2, 12): the first and the last pose (position, then the rotation
  row-major), held at rest before the start and after the end;
- ``out`` (:data:`REFERENCE_SIZE`,) written: position (3) [m], rotation body ->
  world (9, row-major), linear velocity (3) [m/s], angular velocity (3)
  [rad/s], linear acceleration (3) [m/s^2], angular acceleration (3) [rad/s^2],
  all in world. This is the reference block of the controller kernels' inputs
  (:mod:`cubix_mission.control_kernels`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["REFERENCE_SIZE", "evaluate_segment", "sample_trajectory"]

#: Length of a packed reference (see the module docstring).
REFERENCE_SIZE = 24

#: Below this angle [rad] the SO(3) coefficient functions use Taylor series.
SMALL_ANGLE = 0.1


@njit(cache=True)
def so3_coefficients(theta):
    """``sin(t)/t, (1-cos t)/t^2, (t-sin t)/t^3`` and ``a'/t, b'/t`` for ``J_r``,
    ``Jdot_r`` (``J_r = I - a K + b K^2``)."""
    t2 = theta * theta
    if theta < SMALL_ANGLE:
        s = 1.0 - t2 / 6.0 + t2 * t2 / 120.0 - t2**3 / 5040.0
        a = 0.5 - t2 / 24.0 + t2 * t2 / 720.0 - t2**3 / 40320.0
        b = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0 - t2**3 / 362880.0
        da = -1.0 / 12.0 + t2 / 180.0 - t2 * t2 / 6720.0 + t2**3 / 453600.0
        db = -1.0 / 60.0 + t2 / 1260.0 - t2 * t2 / 60480.0 + t2**3 / 4989600.0
        return s, a, b, da, db
    sin_t, cos_t = math.sin(theta), math.cos(theta)
    t4 = t2 * t2
    return (
        sin_t / theta,
        (1.0 - cos_t) / t2,
        (theta - sin_t) / (t2 * theta),
        (theta * sin_t - 2.0 * (1.0 - cos_t)) / t4,
        (3.0 * sin_t - 2.0 * theta - theta * cos_t) / (t4 * theta),
    )


@njit(cache=True)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def evaluate_segment(c, Rs, tau, out):
    """One segment at local time ``tau`` [s] into ``out`` (module docstring)."""
    y = np.empty(6)
    yd = np.empty(6)
    ydd = np.empty(6)
    for j in range(6):
        y[j] = c[0, j] + tau * (c[1, j] + tau * (c[2, j] + tau * c[3, j]))
        yd[j] = c[1, j] + tau * (2.0 * c[2, j] + 3.0 * tau * c[3, j])
        ydd[j] = 2.0 * c[2, j] + 6.0 * tau * c[3, j]
    x, yy, z = y[3], y[4], y[5]
    theta = math.sqrt(x * x + yy * yy + z * z)
    s, a, b, da, db = so3_coefficients(theta)
    # exp([phi]) = I + s K + a K^2 (Rodrigues with s = sin t / t, a = (1 - cos t) / t^2)
    xx, yy2, zz, xy, xz, yz = x * x, yy * yy, z * z, x * yy, x * z, yy * z
    E = np.empty((3, 3))
    E[0, 0] = 1.0 - a * (yy2 + zz)
    E[0, 1] = a * xy - s * z
    E[0, 2] = a * xz + s * yy
    E[1, 0] = a * xy + s * z
    E[1, 1] = 1.0 - a * (xx + zz)
    E[1, 2] = a * yz - s * x
    E[2, 0] = a * xz - s * yy
    E[2, 1] = a * yz + s * x
    E[2, 2] = 1.0 - a * (xx + yy2)
    p0, p1, p2 = y[3], y[4], y[5]
    d0, d1, d2 = yd[3], yd[4], yd[5]
    e0, e1, e2 = ydd[3], ydd[4], ydd[5]
    # omega_body = J_r phid = phid - a (phi x phid) + b phi x (phi x phid)
    pxd = _cross(p0, p1, p2, d0, d1, d2)
    ppd = _cross(p0, p1, p2, pxd[0], pxd[1], pxd[2])
    # alpha_body = J_r phidd + Jdot_r phid, with
    # Jdot_r phid = -(a'/t)(phi.phid)(phi x phid) + (b'/t)(phi.phid) phi x (phi x phid)
    #               + b phid x (phi x phid)
    pxdd = _cross(p0, p1, p2, e0, e1, e2)
    ppdd = _cross(p0, p1, p2, pxdd[0], pxdd[1], pxdd[2])
    dxp = _cross(d0, d1, d2, pxd[0], pxd[1], pxd[2])
    dot = p0 * d0 + p1 * d1 + p2 * d2
    phid = (d0, d1, d2)
    phidd = (e0, e1, e2)
    omega_b = np.empty(3)
    alpha_b = np.empty(3)
    for k in range(3):
        omega_b[k] = phid[k] - a * pxd[k] + b * ppd[k]
        alpha_b[k] = (
            phidd[k]
            - a * pxdd[k]
            + b * ppdd[k]
            - da * dot * pxd[k]
            + db * dot * ppd[k]
            + b * dxp[k]
        )
    for i in range(3):
        out[i] = y[i]
        out[12 + i] = yd[i]
        out[18 + i] = ydd[i]
        w = 0.0
        al = 0.0
        for j in range(3):
            r = Rs[i, 0] * E[0, j] + Rs[i, 1] * E[1, j] + Rs[i, 2] * E[2, j]
            out[3 + 3 * i + j] = r
        for j in range(3):
            w += out[3 + 3 * i + j] * omega_b[j]
            al += out[3 + 3 * i + j] * alpha_b[j]
        out[15 + i] = w
        out[21 + i] = al


@njit(cache=True)
def _hold(pose, out):
    for i in range(12):
        out[i] = pose[i]
    for i in range(12, 24):
        out[i] = 0.0


@njit(cache=True)
def sample_trajectory(knots, coefficients, rotations, holds, t, out):
    """The reference at absolute time ``t`` [s] into ``out``, clamped: before the first
    knot the first pose at rest, after the last the last pose at rest (``t`` equal
    to the last knot still gives the final twist)."""
    n = coefficients.shape[0]
    if t < knots[0]:
        _hold(holds[0], out)
        return
    if t > knots[n]:
        _hold(holds[1], out)
        return
    k = np.searchsorted(knots, t, side="right") - 1
    if k > n - 1:
        k = n - 1
    evaluate_segment(coefficients[k], rotations[k], t - knots[k], out)
