"""One integration step of :class:`sim.world.SimWorld` (the scheme is described there).

Generalized coordinates: body pose ``(p, R)`` and paid-out lengths ``L0`` (m);
generalized velocity ``x = [v; omega; dL0/dt]`` (6 + m). Every step assembles

.. math::

    A = M + k D, \\qquad A \\Delta x = k F

with ``k`` the kick (``h``, or ``h/2`` on the first step), solves it by
Cholesky (``A`` is symmetric positive definite: ``M`` is, ``D`` is positive
semi-definite by construction), applies drum constraints (brake, end stops) by
elimination and re-solves when a one-way element would pull the wrong way.

Sign conventions: a wire ``i`` is the damper row ``g_i = [-W_i; -e_i]`` (its
rate ``g_i^T x`` is the stretch rate ``L_dot - L0_dot``) with generalized force
``-g_i T_i``; a contact normal is the row ``-[e_z; r_k x e_z]`` (rate = rate of
penetration) with force ``-g F_n``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from sim.body import compute_bias_wrench, compute_mass_matrix, rotate_by_world_rotation_vector

if TYPE_CHECKING:
    from sim.contact import ContactRows
    from sim.world import SimWorld

__all__ = ["Integrator"]

Array = NDArray[np.float64]

_MAX_PASSES = 6


def _solve_spd(A: Array, b: Array) -> Array:
    _, x, info = lapack.dposv(A, b)
    if info != 0:  # not expected (A is SPD); fall back to LU rather than fail a run
        return np.linalg.solve(A, b)
    return x


class Integrator:
    """Preallocated buffers and the step for one world.

    Attributes (of the last step, for truth and events):
        contact: the contact rows that acted (None when nothing touched).
        contact_normal_forces: (n,) normal force per acting contact point [N].
        stop_reached: (m,) drums that arrived at an end stop this step.
    """

    def __init__(self, world: SimWorld) -> None:
        self.world = world
        m = world.num_winches
        self.m, self.n = m, 6 + m
        self._A = np.zeros((self.n, self.n))
        self._F = np.zeros(self.n)
        self._mass6 = np.zeros((6, 6))
        self._drum_diag = np.arange(6, self.n)
        self.contact: ContactRows | None = None
        self.contact_normal_forces = np.zeros(0)
        self.stop_reached = np.zeros(m, dtype=bool)

    def step(self, h: float) -> None:
        """Advance the world's state by ``h`` [s]."""
        w = self.world
        R, p, x, L0 = w.rotation, w.position, w._x, w.L0
        m = self.m
        kick = 0.5 * h if w._first_kick else h
        w._first_kick = False
        xi, rates = x[:6], x[6:]
        props = w._props
        wires, winches = w.wires, w.winches

        wires.update(R, p, xi, L0, rates)
        drum_force, drum_damping = winches.compute(rates)
        T = wires.tensions.copy()
        c_wire = wires.damping * wires.active
        W = wires.W

        # --- forces F (explicit) -------------------------------------------------
        F = self._F
        c = R @ props.com_in_body
        mg = props.mass * w.gravity
        v, omega = xi[:3], xi[3:]
        cl, ca = w.aero_linear_damping, w.aero_angular_damping
        v_com = v + np.array(
            [omega[1] * c[2] - omega[2] * c[1], omega[2] * c[0] - omega[0] * c[2],
             omega[0] * c[1] - omega[1] * c[0]]
        )  # fmt: skip
        f_air = -cl * v_com
        F[:6] = W @ T - compute_bias_wrench(props, R, omega)
        F[0] += f_air[0]
        F[1] += f_air[1]
        F[2] += f_air[2] - mg
        F[3] += c[1] * (f_air[2] - mg) - c[2] * f_air[1] - ca * omega[0]
        F[4] += c[2] * f_air[0] - c[0] * (f_air[2] - mg) - ca * omega[1]
        F[5] += c[0] * f_air[1] - c[1] * f_air[0] - ca * omega[2]
        F[6:] = T + drum_force

        # --- A = M + k D -----------------------------------------------------------
        A = self._A
        A.fill(0.0)
        A[:6, :6] = compute_mass_matrix(props, R, self._mass6)
        A[self._drum_diag, self._drum_diag] = winches.inertia + kick * (c_wire + drum_damping)
        Wc = W * c_wire
        A[:6, :6] += kick * (Wc @ W.T)
        A[:6, 6:] = kick * Wc
        A[6:, :6] = kick * Wc.T
        if cl > 0.0 or ca > 0.0:
            C = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
            A[:3, :3] += kick * cl * np.eye(3)
            A[:3, 3:6] -= kick * cl * C
            A[3:6, :3] += kick * cl * C
            A[3:6, 3:6] += kick * (ca * np.eye(3) - cl * (C @ C))
        contact = w.contact.compute(R, p, xi, w.contact_points_in_body)
        if contact is not None:
            G = contact.rows
            A[:6, :6] += kick * (G.T @ (contact.coefficients[:, None] * G))
            F[:6] -= G.T @ contact.forces
        b = kick * F

        # --- solve with drum constraints and one-way elements --------------------
        held = winches.braked.copy()
        target = np.zeros(m)  # prescribed drum rate where held
        capacity = w.wire_capacity
        dx = self._solve_constrained(A, b, held, target - rates)
        for _ in range(_MAX_PASSES):
            changed = False
            # one-way wires: T + c * d(stretch rate) must stay >= 0
            d_rate = -(dx[:6] @ W) - dx[6:]
            bad = wires.active & (T + c_wire * d_rate < 0.0)
            if bad.any():
                self._drop_wires(A, b, kick, bad, W, T, c_wire)
                wires.active &= ~bad
                T[bad] = 0.0
                c_wire = c_wire * ~bad
                changed = True
            if contact is not None:
                rate = contact.rows[0::3] @ dx[:6]
                normal = contact.forces[0::3] + contact.coefficients[0::3] * rate
                bad_c = normal < 0.0
                if bad_c.any():
                    contact = self._drop_contacts(A, b, kick, contact, bad_c)
                    changed = True
            # end stops: 0 <= L0 <= capacity
            new_rates = rates + dx[6:]
            L0_new = L0 + h * new_rates
            over = ~held & (L0_new > capacity)
            under = ~held & (L0_new < 0.0)
            if over.any() or under.any():
                held |= over | under
                target = np.where(over, (capacity - L0) / h, target)
                target = np.where(under, -L0 / h, target)
                changed = True
            if not changed:
                break
            dx = self._solve_constrained(A, b, held, target - rates)

        # --- report the forces that acted, then drift ----------------------------
        d_rate = -(dx[:6] @ W) - dx[6:]
        wires.tensions[:] = np.maximum(T + c_wire * d_rate, 0.0) * wires.active
        self.contact = contact
        if contact is not None:
            rate = contact.rows[0::3] @ dx[:6]
            self.contact_normal_forces = np.maximum(
                contact.forces[0::3] + contact.coefficients[0::3] * rate, 0.0
            )
        else:
            self.contact_normal_forces = np.zeros(0)
        x += dx
        x[6:][winches.braked] = 0.0
        x_now = w._x_now
        np.add(x, (0.5 * h / kick) * dx, out=x_now)
        x_now[6:][held] = x[6:][held]
        p += h * x[:3]
        w.rotation = rotate_by_world_rotation_vector(R, h * x[3:6])
        L0_old = L0.copy()
        L0 += h * x[6:]
        np.clip(L0, 0.0, capacity, out=L0)
        self.stop_reached = ((capacity <= L0) & (L0_old < capacity)) | (
            (L0 <= 0.0) & (L0_old > 0.0)
        )

    def _solve_constrained(self, A: Array, b: Array, held: Array, d_held: Array) -> Array:
        if not held.any():
            return _solve_spd(A, b)
        free = np.concatenate([np.ones(6, dtype=bool), ~held])
        fixed = ~free
        dx = np.zeros(self.n)
        dx[fixed] = d_held[held]
        Af = A[np.ix_(free, free)]
        bf = b[free] - A[np.ix_(free, fixed)] @ dx[fixed]
        dx[free] = _solve_spd(Af, bf)
        return dx

    @staticmethod
    def _drop_wires(A, b, kick, bad, W, T, c_wire) -> None:
        idx = np.flatnonzero(bad)
        Wv, cv, Tv = W[:, idx], c_wire[idx], T[idx]
        Wc = Wv * cv
        A[:6, :6] -= kick * (Wc @ Wv.T)
        A[:6, 6 + idx] -= kick * Wc
        A[6 + idx, :6] -= kick * Wc.T
        A[6 + idx, 6 + idx] -= kick * cv
        b[:6] -= kick * (Wv @ Tv)
        b[6 + idx] -= kick * Tv

    @staticmethod
    def _drop_contacts(A, b, kick, contact, bad_points):
        from sim.contact import ContactRows

        drop = np.repeat(bad_points, 3)
        G, cf, f = contact.rows[drop], contact.coefficients[drop], contact.forces[drop]
        A[:6, :6] -= kick * (G.T @ (cf[:, None] * G))
        b[:6] += kick * (G.T @ f)
        keep = ~drop
        if not keep.any():
            return None
        keep_pts = ~bad_points
        return ContactRows(
            contact.rows[keep],
            contact.coefficients[keep],
            contact.forces[keep],
            contact.clamped[keep],
            contact.groups[keep],
            contact.surfaces[keep_pts],
            contact.points[keep_pts],
        )
