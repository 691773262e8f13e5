"""Static equilibrium of a hanging body under direct tension commands.

With fewer wires than the pose controller needs (4 wires on two trees), the
body is not held at a pose: the winches pull with commanded tensions and the
body settles where the wires' wrench balances gravity, tilted as it must be
("self-levelling"). To bring it to a position ``p`` one needs the tensions ``f``
and the orientation ``R`` with

.. math:: W(R, p)\\, f = w_g(R, p), \\qquad f_{min} \\le f \\le f_{max}

(``w_g`` the wrench the wires must produce against gravity of body and payload,
:meth:`cubix_mission.dynamics.BodyModel.gravity_wrench`): 6 equations in the
``3 + m`` unknowns (roll, pitch, yaw and the ``m`` tensions). For ``m > 3`` the
solutions form a family; :func:`solve_equilibrium` takes the one whose tensions
are closest to ``f_ref`` (default: the middle of the bounds' lower half, so the
wires stay taut with little load), by SLSQP with the 6 balance equations as
equality constraints, then polishes the balance with a Newton step on the 6
equations in the orientation and the tensions' component along ``W``'s row
space (scipy ``root``), so the residual is at round-off level.

The result is an equilibrium; whether it is *stable* (a force-controlled
pendulum returns to it) is not checked here: the simulator's direct-tension
steps settle with ``control.tension_damping``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize, root

from cubix_mission.errors import ConfigError
from cubix_mission.kinematics import wire_matrix
from cubix_mission.spatial import matrix_from_rpy

__all__ = [
    "Equilibrium",
    "solve_equilibrium",
    "balance_residual",
    "targets_for_position",
    "hanging_problems",
]


@dataclass(frozen=True)
class Equilibrium:
    """A static equilibrium at a position.

    Attributes:
        position: body centre [m, world].
        rpy: roll, pitch, yaw [rad].
        tensions: (m,) [N], within the bounds.
        residual: ``|W f - w_g|`` at the pose [N, N m] (max over the 6 rows).
        ok: balance reached and tensions within bounds.
        message: what failed, if anything.
    """

    position: np.ndarray
    rpy: np.ndarray
    tensions: np.ndarray
    residual: float
    ok: bool
    message: str = ""


def balance_residual(body, exits_in_body, anchors, position, rpy, tensions) -> np.ndarray:
    """``W(R, p) f - w_g(R, p)`` (6,) [N, N m]."""
    R = matrix_from_rpy(rpy)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, position
    W = wire_matrix(T, exits_in_body, anchors)
    return W @ tensions - body.gravity_wrench(R, np.asarray(position, float))


def solve_equilibrium(
    body,
    exits_in_body,
    anchors,
    position,
    f_min: float,
    f_max: float,
    f_ref=None,
    rpy_guess=(0.0, 0.0, 0.0),
    tolerance: float = 1e-9,
    max_iterations: int = 500,
) -> Equilibrium:
    """The equilibrium at ``position`` with tensions closest to ``f_ref`` (module docstring).

    Args:
        body: :class:`~cubix_mission.dynamics.BodyModel` (payload hooked as needed).
        exits_in_body: (m, 3) exit points of the wires [m]; anchors: (m, 3) [m].
        position: (3,) where the body should hang [m].
        f_min, f_max: tension bounds [N].
        f_ref: (m,) preferred tensions [N].
    """
    exits = np.asarray(exits_in_body, float)
    anchors = np.asarray(anchors, float)
    position = np.asarray(position, float)
    m = len(anchors)
    ref = np.full(m, f_min + 0.25 * (f_max - f_min)) if f_ref is None else np.asarray(f_ref)
    scale = max(f_max, 1.0)

    def balance(x):
        return balance_residual(body, exits, anchors, position, x[:3], x[3:] * scale) / scale

    x0 = np.concatenate([np.asarray(rpy_guess, float), ref / scale])
    bounds = [(-np.pi / 2, np.pi / 2)] * 3 + [(f_min / scale, f_max / scale)] * m
    try:
        return _solve(balance, x0, bounds, ref, scale, position, f_min, f_max, tolerance,
                      max_iterations, m)  # fmt: skip
    except ConfigError as e:  # a wire of zero length on the way (exit point on its anchor)
        return Equilibrium(
            position, x0[:3], np.clip(ref, f_min, f_max), np.inf, False,
            f"no equilibrium at {np.round(position, 3).tolist()} m: {e}",
        )  # fmt: skip


def _solve(balance, x0, bounds, ref, scale, position, f_min, f_max, tolerance, max_iterations, m):
    res = minimize(
        lambda x: float(np.sum((x[3:] - ref / scale) ** 2)),
        x0,
        method="SLSQP",
        bounds=bounds,
        constraints=[{"type": "eq", "fun": balance}],
        options={"ftol": 1e-14, "maxiter": max_iterations},
    )
    x = res.x
    if res.success or np.max(np.abs(balance(x))) < 1e-3:
        x = _polish(balance, x, m)
    rpy, f = x[:3], x[3:] * scale
    residual = float(np.max(np.abs(balance(x)))) * scale
    inside = bool(np.all(f >= f_min - 1e-9) and np.all(f <= f_max + 1e-9))
    ok = residual < max(tolerance * scale, 1e-7) and inside
    message = ""
    if not ok:
        need = "tensions outside the bounds" if not inside else f"residual {residual:.2g} N"
        message = (
            f"no equilibrium at {np.round(position, 3).tolist()} m with tensions in "
            f"[{f_min:g}, {f_max:g}] N ({need}): the wires cannot hold the body there"
        )
    return Equilibrium(position, rpy, np.clip(f, f_min, f_max), residual, ok, message)


def _polish(balance, x, m: int) -> np.ndarray:
    """Newton on the 6 balance equations in the orientation and the part of the
    tensions the balance sees (the others stay as SLSQP chose them)."""
    if m < 3:
        return x
    J = _jacobian(balance, x)[:, 3:]  # d balance / d f (6 x m)
    _, _, Vt = np.linalg.svd(J)
    basis = Vt[: min(3, m)].T  # tension directions that change the balance most

    def eq(z):
        return balance(np.concatenate([z[:3], x[3:] + basis @ z[3:]]))

    z0 = np.zeros(3 + basis.shape[1])
    z0[:3] = x[:3]
    if len(z0) != 6:
        return x
    sol = root(eq, z0, method="hybr", options={"xtol": 1e-14})
    if not sol.success and np.max(np.abs(eq(sol.x))) > np.max(np.abs(balance(x))):
        return x
    return np.concatenate([sol.x[:3], x[3:] + basis @ sol.x[3:]])


def _jacobian(fun, x, h: float = 1e-7) -> np.ndarray:
    f0 = fun(x)
    out = np.empty((len(f0), len(x)))
    for k in range(len(x)):
        d = np.zeros_like(x)
        d[k] = h
        out[:, k] = (fun(x + d) - fun(x - d)) / (2 * h)
    return out


def targets_for_position(
    robot, wires, payload, position, f_min: float, f_max: float, max_iterations: int = 500
):
    """Tension targets that hold the body at ``position`` (``tension`` steps with
    ``to: {position}``): ``(targets wire -> N, Equilibrium)`` for the attached
    ``wires`` (WireSpec) with ``payload`` (an environment Payload, or None) hooked."""
    from cubix_mission.dynamics import BodyModel

    body = BodyModel(robot)
    if payload is not None:
        body.set_payload(payload.mass, payload.hook_offset_in_body, payload.inertia_about_com)
    ordered = sorted(wires, key=lambda w: w.winch)
    exits = np.asarray(robot.exit_points_in_body, float)[[w.winch for w in ordered]]
    anchors = np.array([w.anchor_position for w in ordered], float).reshape(-1, 3)
    eq = solve_equilibrium(
        body, exits, anchors, position, f_min, f_max, max_iterations=max_iterations
    )
    return {w.name: float(f) for w, f in zip(ordered, eq.tensions, strict=True)}, eq


def hanging_problems(robot, environment, eq: Equilibrium) -> list[str]:
    """What is wrong with the body hanging at ``eq``'s pose: a corner under the ground
    or above the ceiling (the balance assumed it hangs free), empty if nothing."""
    R = matrix_from_rpy(eq.rpy)
    z = (R @ np.asarray(robot.corners_in_body, float).T)[2] + eq.position[2]
    at = np.round(eq.position, 3).tolist()
    out = []
    ground = environment.ground.height
    if z.min() < ground - 1e-3:
        out.append(
            f"at {at} m the body would hang with its lowest corner at z={z.min():.3f} m, "
            f"under the ground ({ground:g} m): it would rest on the ground instead (give a "
            f"higher position, or 'targets' below its weight to set it down)"
        )
    if environment.ceiling is not None and z.max() > environment.ceiling + 1e-3:
        out.append(
            f"at {at} m the body would reach z={z.max():.3f} m, above the ceiling "
            f"({environment.ceiling:g} m)"
        )
    return out


def reachable_region(mission, points: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Where direct tension can hold the body with ``mission``'s own wires: the
    positions of a ``points``-per-axis grid over the anchors' box (z from just above
    the ground to the highest anchor) that have an equilibrium within the bounds.

    Returns:
        (grid positions (N, 3) [m], reachable mask (N,)).
    """
    robot = mission.robot
    anchors = np.array([w.anchor_position for w in mission.wires], float).reshape(-1, 3)
    lo, hi = anchors.min(axis=0), anchors.max(axis=0)
    ground = mission.environment.ground.height + robot.size
    axes = [np.linspace(lo[k] + 0.1 * (hi[k] - lo[k]), hi[k] - 0.1 * (hi[k] - lo[k]), points)
            for k in range(2)]  # fmt: skip
    axes.append(np.linspace(ground, max(ground, hi[2] - 0.1), points))
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
    f_min, f_max = mission.control.tension_bounds(robot)
    ok = np.array(
        [targets_for_position(robot, mission.wires, None, p, f_min, f_max, 60)[1].ok for p in grid]
    )
    return grid, ok
