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

from sim.body import compute_mass_matrix, rotate_by_world_rotation_vector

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

    The body's mass matrix and air damping are constant in body axes
    (``M = B M_b B^T`` with ``B = diag(R, R)``), so they are built once per mass
    change and rotated each step.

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
        self._B = np.zeros((6, 6))
        self._f_body = np.zeros(6)
        self._dx = np.zeros(self.n)
        self._zero_rates = np.zeros(m)
        self._com = [0.0, 0.0, 0.0]
        self._drum_diag = np.arange(6, self.n)
        self._cache_key: tuple | None = None
        self._body_matrices: dict[float, Array] = {}
        self._air_body = np.zeros((6, 6))
        self._free_index: dict[bytes, tuple] = {}
        self.contact: ContactRows | None = None
        self.contact_normal_forces = np.zeros(0)
        self.stop_reached = np.zeros(m, dtype=bool)

    def _body_matrix(self, props, cl: float, ca: float, kick: float) -> Array:
        """``M_b + kick D_air,b`` in body axes, cached per mass properties and kick."""
        key = (props, cl, ca)  # holding props keeps the identity check valid
        cached = self._cache_key
        if cached is None or cached[0] is not props or cached[1:] != key[1:]:
            self._cache_key = key
            self._body_matrices = {}
            M_b = compute_mass_matrix(props, np.eye(3))
            c = props.com_in_body
            C = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
            J = np.hstack([np.eye(3), -C])  # CoM velocity = J xi
            D = cl * (J.T @ J)
            D[3:, 3:] += ca * np.eye(3)
            self._air_body = D
            self._mass_body = M_b
            self._com = props.com_in_body.tolist()
        K = self._body_matrices.get(kick)
        if K is None:
            K = self._mass_body + kick * self._air_body
            self._body_matrices[kick] = K
        return K

    def step(self, h: float) -> None:
        """Advance the world's state by ``h`` [s]."""
        w = self.world
        R, p, x, L0 = w.rotation, w.position, w._x, w.L0
        kick = 0.5 * h if w._first_kick else h
        w._first_kick = False
        xi, rates = x[:6], x[6:]
        props = w._props
        wires, winches = w.wires, w.winches
        B = self._B
        B[:3, :3] = R
        B[3:, 3:] = R
        K_b = self._body_matrix(props, w.aero_linear_damping, w.aero_angular_damping, kick)

        # --- body forces in body axes: weight, air, gyroscopic (python floats) ----
        xi_b = xi @ B  # = B^T xi
        f_air = (self._air_body @ xi_b).tolist()
        wx, wy, wz = xi_b[3:].tolist()
        cx, cy, cz = self._com
        mass = props.mass
        mg = mass * w.gravity
        gx, gy, gz = -mg * R[2, 0], -mg * R[2, 1], -mg * R[2, 2]  # weight in body axes
        # centripetal a_c = w x (w x c); bias = [m a_c; w x I w + m c x a_c]
        ux, uy, uz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
        ax, ay, az = wy * uz - wz * uy, wz * ux - wx * uz, wx * uy - wy * ux
        Ix, Iy, Iz = (props.inertia_about_com @ xi_b[3:]).tolist()
        f_b = self._f_body
        f_b[0] = gx - mass * ax - f_air[0]
        f_b[1] = gy - mass * ay - f_air[1]
        f_b[2] = gz - mass * az - f_air[2]
        f_b[3] = (cy * gz - cz * gy) - (wy * Iz - wz * Iy) - mass * (cy * az - cz * ay) - f_air[3]
        f_b[4] = (cz * gx - cx * gz) - (wz * Ix - wx * Iz) - mass * (cz * ax - cx * az) - f_air[4]
        f_b[5] = (cx * gy - cy * gx) - (wx * Iy - wy * Ix) - mass * (cx * ay - cy * ax) - f_air[5]
        F = self._F
        F[:6] = B @ f_b
        F[:6] += w.external_wrench_in_world

        # --- A = M + k D -----------------------------------------------------------
        # With every drum braked the drum rows are not needed (the body alone moves).
        A = self._A
        A[:6, :6] = B @ K_b @ B.T
        all_held = winches.all_braked
        if not all_held:
            drum_force, drum_damping = winches.compute(rates)
            A[self._drum_diag, self._drum_diag] = winches.inertia + kick * drum_damping
            F[6:] = drum_force
        any_wire = wires.any_transmitting
        if any_wire:
            wires.update(R, p, xi, L0, rates)
            T = wires.tensions.copy()
            c_wire = wires.damping * wires.active
            W = wires.W
            F[:6] += W @ T
            Wc = W * c_wire
            A[:6, :6] += kick * (Wc @ W.T)
            if not all_held:
                F[6:] += T
                A[:6, 6:] = kick * Wc
                A[6:, :6] = A[:6, 6:].T
                A[self._drum_diag, self._drum_diag] += kick * c_wire
        elif not all_held:
            A[:6, 6:] = 0.0
            A[6:, :6] = 0.0
        contact = None
        if p[2] - w.contact_radius <= w.surfaces.highest:
            contact = w.contact.compute(R, p, xi, w.contact_points_in_body)
        if contact is not None:
            G = contact.rows
            A[:6, :6] += kick * (G.T @ (contact.coefficients[:, None] * G))
            F[:6] -= G.T @ contact.forces
        b = kick * F

        # --- solve with drum constraints and one-way elements --------------------
        held = winches.braked
        target = self._zero_rates  # prescribed drum rate where held
        capacity = w.wire_capacity
        if all_held:
            dx = self._dx
            dx[:6] = _solve_spd(A[:6, :6], b[:6])
            dx[6:] = -rates
        else:
            dx = self._solve_constrained(A, b, held, target - rates)
        for _ in range(_MAX_PASSES):
            changed = False
            if any_wire:  # one-way wires: T + c * d(stretch rate) must stay >= 0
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
                bad_c = contact.forces[0::3] + contact.coefficients[0::3] * rate < 0.0
                if bad_c.any():
                    contact = self._drop_contacts(A, b, kick, contact, bad_c)
                    changed = True
            if not all_held:  # end stops: 0 <= L0 <= capacity
                L0_new = L0 + h * (rates + dx[6:])
                over = ~held & (L0_new > capacity)
                under = ~held & (L0_new < 0.0)
                if over.any() or under.any():
                    held = held | over | under
                    target = np.where(over, (capacity - L0) / h, target)
                    target = np.where(under, -L0 / h, target)
                    changed = True
            if not changed:
                break
            if all_held:
                dx[:6] = _solve_spd(A[:6, :6], b[:6])
            else:
                dx = self._solve_constrained(A, b, held, target - rates)

        # --- report the forces that acted, then drift ----------------------------
        if any_wire:
            d_rate = -(dx[:6] @ W) - dx[6:]
            wires.tensions[:] = np.maximum(T + c_wire * d_rate, 0.0) * wires.active
        self.contact = contact
        if contact is not None:
            rate = contact.rows[0::3] @ dx[:6]
            self.contact_normal_forces = np.maximum(
                contact.forces[0::3] + contact.coefficients[0::3] * rate, 0.0
            )
        elif self.contact_normal_forces.size:
            self.contact_normal_forces = np.zeros(0)
        x += dx
        x_now = w._x_now
        np.add(x, (0.5 * h / kick) * dx, out=x_now)
        if all_held:
            x_now[6:] = 0.0
        elif held.any():
            x_now[6:][held] = x[6:][held]
        p += h * x[:3]
        w.rotation = rotate_by_world_rotation_vector(R, h * x[3:6])
        if not all_held:
            L0_old = L0.copy()
            L0 += h * x[6:]
            np.minimum(np.maximum(L0, 0.0, out=L0), capacity, out=L0)
            at_end = np.greater_equal(L0, capacity) & np.less(L0_old, capacity)
            at_zero = np.less_equal(L0, 0.0) & np.greater(L0_old, 0.0)
            self.stop_reached = at_end | at_zero
        elif self.stop_reached.any():
            self.stop_reached[:] = False

    def _solve_constrained(self, A: Array, b: Array, held: Array, d_held: Array) -> Array:
        """Solve ``A dx = b`` with ``dx`` prescribed (``d_held``) on the held drums."""
        key = held.tobytes()
        index = self._free_index.get(key)
        if index is None:
            free = np.concatenate([np.ones(6, dtype=bool), ~held])
            f_idx, c_idx = np.flatnonzero(free), np.flatnonzero(~free)
            index = (f_idx, c_idx, np.ix_(f_idx, f_idx), np.ix_(f_idx, c_idx), c_idx - 6)
            self._free_index[key] = index
        f_idx, c_idx, ff, fc, held_idx = index
        if c_idx.size == 0:
            return _solve_spd(A, b)
        dx = np.empty(self.n)
        d_c = d_held[held_idx]
        dx[c_idx] = d_c
        if f_idx.size == 6:  # every drum held: the body alone
            dx[:6] = _solve_spd(A[:6, :6], b[:6] - A[:6, 6:] @ d_c)
        else:
            dx[f_idx] = _solve_spd(A[ff], b[f_idx] - A[fc] @ d_c)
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
