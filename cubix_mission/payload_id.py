"""Payload identification (issue 16, item 5): mass and centre of mass of a hooked
payload from the wrench the wires hold at rest.

At rest the wires' wrench about the body centre, in world, balances gravity of the
body and the payload::

    w = [F; tau],   F = (m_b + m_p) g e_z,
    tau = (R c_b m_b + p m_p) x g e_z = g [(M c)_y, -(M c)_x, 0]

with ``R`` the body's rotation, ``c_b`` the body's CoM in body axes, ``p`` the
payload's CoM relative to the body centre in world and ``M c = R c_b m_b + p m_p``
the first moment. So ``m_p = F_z / g - m_b`` and the horizontal components of
``p`` follow from ``tau_x``, ``tau_y``; the vertical one is not observable at one
attitude (a vertical force has no lever along itself) and keeps the payload's
nominal. The wrench is the one the commanded tensions realise (``W f``), averaged
over a hold, so the estimate also takes up the body's own weighing error: it is
the payload the controller has to add to its body model to hold still with no
integral action.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PayloadEstimate", "estimate_payload", "MIN_MASS"]

Array = NDArray[np.float64]

#: below this estimated mass [kg] the payload's centre of mass is not estimated (its
#: lever is the torque divided by a weight near zero): the nominal is kept
MIN_MASS = 0.05


@dataclass(frozen=True)
class PayloadEstimate:
    """A payload's mass [kg] and CoM in body axes [m] from a held wrench.

    ``com_estimated`` is False when the mass was too small to place the CoM
    (:data:`MIN_MASS`: the nominal is kept); ``horizontal_force`` [N] is the held
    wrench's horizontal force, which rest makes zero (a check).
    """

    mass: float
    com_in_body: Array
    com_estimated: bool
    horizontal_force: float


def estimate_payload(
    wrench_in_world: ArrayLike,
    rotation: ArrayLike,
    body_mass: float,
    body_com_in_body: ArrayLike,
    gravity: float,
    nominal_com_in_body: ArrayLike,
) -> PayloadEstimate:
    """The payload that, with the described body, makes ``wrench_in_world`` [N, N m]
    (6,) the gravity wrench at ``rotation`` (3x3, body -> world); module docstring."""
    w = np.asarray(wrench_in_world, dtype=float)
    R = np.asarray(rotation, dtype=float)
    if w.shape != (6,) or R.shape != (3, 3) or not np.all(np.isfinite(w)):
        raise ValueError(f"a finite 6-vector wrench and a 3x3 rotation, got {w!r}")
    weight = w[2]
    mass = weight / gravity - body_mass
    nominal = np.asarray(nominal_com_in_body, dtype=float)
    horizontal = float(np.hypot(w[0], w[1]))
    if mass < MIN_MASS:
        return PayloadEstimate(float(mass), nominal.copy(), False, horizontal)
    first_moment = np.array([-w[4] / gravity, w[3] / gravity])  # (M c)_x, (M c)_y
    body_moment = (R @ np.asarray(body_com_in_body, dtype=float))[:2] * body_mass
    p = R @ nominal  # the nominal's vertical offset in world
    p[:2] = (first_moment - body_moment) / mass
    return PayloadEstimate(float(mass), R.T @ p, True, horizontal)
