"""Preflight of the start state: does everything fit where the mission puts it?

Before the first step the body, the anchors, the payloads and the drones must be
where they can physically be (:func:`check_start`):

- the body is above the ground and below the ceiling, and overlaps no tree
  trunk, pillar, platform top or payload box (touching is allowed: the body
  resting on the ground or a platform);
- every anchor of a wire tied by hand is outside the body, not under the
  ground, and within the drum's wire from its exit point (:func:`check_anchor`,
  also used at each ``attach_anchor`` step from the plan's pose);
- payload boxes are not under the ground;
- drones rest outside pillars, trunks and the body, not under the ground.

Boxes are tested with the separating-axis theorem (the body is an oriented box,
pillars, platform tops and payloads axis-aligned); a trunk is a vertical
cylinder. Distances [m], world frame.
"""

from __future__ import annotations

import numpy as np

from cubix_mission.obstacles import PLATFORM_THICKNESS

__all__ = ["boxes_overlap", "check_start", "check_anchor", "TOUCH"]

#: interpenetration allowed before two solids count as overlapping [m] (contact)
TOUCH = 0.002


def boxes_overlap(
    center_a: np.ndarray,
    rotation_a: np.ndarray,
    half_a: np.ndarray,
    center_b: np.ndarray,
    rotation_b: np.ndarray,
    half_b: np.ndarray,
    tolerance: float = TOUCH,
) -> bool:
    """Do two oriented boxes overlap by more than ``tolerance`` [m]?

    Separating-axis test over the 15 candidate axes (3 + 3 face normals, 9 edge
    cross products): the boxes are apart if their projections on one axis are
    separated (or overlap by at most ``tolerance``).
    """
    A, B = np.asarray(rotation_a, float), np.asarray(rotation_b, float)
    d = np.asarray(center_b, float) - np.asarray(center_a, float)
    axes = [A[:, i] for i in range(3)] + [B[:, i] for i in range(3)]
    for i in range(3):
        for j in range(3):
            c = np.cross(A[:, i], B[:, j])
            n = np.linalg.norm(c)
            if n > 1e-9:
                axes.append(c / n)
    for u in axes:
        ra = float(np.sum(np.asarray(half_a) * np.abs(A.T @ u)))
        rb = float(np.sum(np.asarray(half_b) * np.abs(B.T @ u)))
        if abs(float(d @ u)) >= ra + rb - tolerance:
            return False
    return True


def _point_box_distance(point, center, rotation, half) -> float:
    """Distance from a point to an oriented box (0 inside) [m]."""
    local = np.abs(rotation.T @ (np.asarray(point, float) - center))
    return float(np.linalg.norm(np.maximum(local - half, 0.0)))


def _inside_box(point, center, rotation, half, margin: float = TOUCH) -> bool:
    local = np.abs(rotation.T @ (np.asarray(point, float) - center))
    return bool(np.all(local < np.asarray(half) - margin))


def _xyz(v) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ") m"


def check_start(mission, transform_body_to_world: np.ndarray) -> list[str]:
    """Everything wrong with the start state (module docstring); empty if flyable."""
    robot, env = mission.robot, mission.environment
    R, p = transform_body_to_world[:3, :3], transform_body_to_world[:3, 3]
    half = np.full(3, 0.5 * robot.size)
    corners = (R @ robot.corners_in_body.T).T + p
    ground = env.ground.height
    out = []
    low, high = float(corners[:, 2].min()), float(corners[:, 2].max())
    if low < ground - TOUCH:
        out.append(
            f"the body starts {ground - low:.3f} m under the ground (lowest corner at "
            f"z={low:.3f} m, ground at {ground} m): start.position"
        )
    if env.ceiling is not None and high > env.ceiling + TOUCH:
        out.append(
            f"the body starts above the ceiling (top corner at z={high:.3f} m, ceiling "
            f"at {env.ceiling} m)"
        )
    out += _body_against_obstacles(env, p, R, half, low, high)
    for wire in mission.wires:
        if wire.pillar is None:  # a deployed wire's anchor comes from the drone's wrap
            out += check_anchor(mission, wire, transform_body_to_world)
    for payload in env.payloads:
        bottom = float(payload.position[2] - 0.5 * payload.size[2])
        if bottom < ground - TOUCH:
            out.append(
                f"payload {payload.name} is {ground - bottom:.3f} m under the ground "
                f"(bottom at z={bottom:.3f} m)"
            )
    for drone in getattr(mission, "drones", ()):
        out += _drone_start(env, drone, p, R, half)
    return out


def _body_against_obstacles(env, p, R, half, low, high) -> list[str]:
    out = []
    eye = np.eye(3)
    for tree in env.trees:
        z_lo, z_hi = max(low, env.ground.height), min(high, tree.height)
        if z_lo > z_hi:
            continue  # the body is above the tree
        axis = [np.array([*tree.position, z]) for z in np.linspace(z_lo, z_hi, 41)]
        if min(_point_box_distance(q, p, R, half) for q in axis) < tree.radius - TOUCH:
            out.append(
                f"the body starts inside the trunk of tree {tree.name} (axis at "
                f"({tree.position[0]:.3f}, {tree.position[1]:.3f}) m, radius {tree.radius} m)"
            )
    for pillar in env.pillars:
        c = np.array([*pillar.position, 0.5 * (pillar.z_bottom + pillar.z_top)])
        h = np.array([*(0.5 * np.asarray(pillar.size)), 0.5 * (pillar.z_top - pillar.z_bottom)])
        if boxes_overlap(p, R, half, c, eye, h):
            out.append(f"the body starts inside pillar {pillar.name}")
    for platform in env.platforms:
        c = np.asarray(platform.center, float) - [0.0, 0.0, 0.5 * PLATFORM_THICKNESS]
        h = np.array([*(0.5 * np.asarray(platform.size)), 0.5 * PLATFORM_THICKNESS])
        if boxes_overlap(p, R, half, c, eye, h):
            out.append(
                f"the body overlaps the top of platform {platform.name} (top at "
                f"z={platform.top} m): put it on the top or beside it"
            )
    for payload in env.payloads:
        if boxes_overlap(p, R, half, payload.position, eye, 0.5 * np.asarray(payload.size)):
            out.append(f"the body overlaps payload {payload.name} at {_xyz(payload.position)}")
    return out


def check_anchor(mission, wire, transform_body_to_world: np.ndarray) -> list[str]:
    """Can ``wire`` be tied to its anchor with the body at this pose?"""
    robot = mission.robot
    R, p = transform_body_to_world[:3, :3], transform_body_to_world[:3, 3]
    anchor = np.asarray(wire.anchor_position, float)
    out = []
    if _inside_box(anchor, p, R, np.full(3, 0.5 * robot.size)):
        out.append(f"the anchor of wire {wire.name} at {_xyz(anchor)} is inside the body")
        return out
    if anchor[2] < mission.environment.ground.height - TOUCH:
        out.append(f"the anchor of wire {wire.name} at {_xyz(anchor)} is under the ground")
    exit_in_world = R @ robot.exit_points_in_body[wire.winch] + p
    length = float(np.linalg.norm(anchor - exit_in_world))
    if length > robot.winch.wire_capacity:
        out.append(
            f"wire {wire.name} needs {length:.2f} m to reach its anchor at {_xyz(anchor)}, "
            f"more than the {robot.winch.wire_capacity} m on its drum"
        )
    return out


def _drone_start(env, drone, p, R, half) -> list[str]:
    q = np.asarray(drone.start_position, float)
    where = f"drone {drone.name} starts at {_xyz(q)}"
    out = []
    if q[2] < env.ground.height - TOUCH:
        out.append(f"{where}, under the ground ({env.ground.height} m)")
    for pillar in env.pillars:
        local = np.abs(q[:2] - np.asarray(pillar.position, float))
        if np.all(local < 0.5 * np.asarray(pillar.size)) and (
            pillar.z_bottom <= q[2] <= pillar.z_top
        ):
            out.append(f"{where}, inside pillar {pillar.name}")
    for tree in env.trees:
        if np.linalg.norm(q[:2] - tree.position) < tree.radius and q[2] <= tree.height:
            out.append(f"{where}, inside the trunk of tree {tree.name}")
    if _inside_box(q, p, R, half, margin=0.0):
        out.append(f"{where}, inside the body")
    return out
