"""Rotation about the vertical: the one yaw helper of the code base.

Every frame here is z up (``world``, ``odom``, level FLU ``body``), so a heading
``psi`` [rad, counter-clockwise about z] acts as

.. math::

    R_z(\\psi) = \\begin{bmatrix} c & -s & 0 \\\\ s & c & 0 \\\\ 0 & 0 & 1 \\end{bmatrix},
    \\qquad c = \\cos\\psi,\\ s = \\sin\\psi.

:func:`matrix_from_yaw` gives the matrix (to compose or to apply to many
vectors), :func:`rotate_by_yaw` applies it to one vector without a matrix
product; the inverse is the rotation by ``-psi`` (exact: ``cos`` is even and
``sin`` odd in floating point too). :func:`yaw_from_matrix` is the heading of a
rotation. The drone side, the mission side and the simulator all use these.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["matrix_from_yaw", "rotate_by_yaw", "yaw_from_matrix"]


def matrix_from_yaw(yaw: float) -> np.ndarray:
    """``Rz(yaw)`` (3x3) for a heading ``yaw`` [rad]."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotate_by_yaw(vector, yaw: float) -> np.ndarray:
    """``Rz(yaw) @ vector`` for one 3-vector (``z`` unchanged), as a new array.

    Use ``-yaw`` for the inverse: a world vector in a frame turned by ``yaw``.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    x, y, z = vector.tolist() if type(vector) is np.ndarray else (float(v) for v in vector)
    return np.array([c * x - s * y, s * x + c * y, z])


def yaw_from_matrix(rotation) -> float:
    """Heading of a rotation about z: ``atan2(R[1,0], R[0,0])`` [rad]."""
    return math.atan2(float(rotation[1, 0]), float(rotation[0, 0]))
