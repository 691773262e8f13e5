"""A planning problem: the column table of every (winch, candidate) pair at every
task pose, and which pairs the per-wire checks allow.

Everything the preflight checks except the capacity margin is a property of one
wire, so of one (winch, candidate) pair: the wire length against the drum, the
wire cutting through the body, through a trunk, pillar or platform (other than
the tree it is tied to), and the winding speed along each move. Those are
evaluated once per pair (:func:`build_problem`); the search then only combines
columns. The margin's inputs are those of :func:`cubix_mission.preflight.check_mission`:
tension bounds of the mission, gravity of body and payload, the disturbance box
of :class:`~cubix_mission.preflight.Disturbance`, moments divided by ``L_c``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cubix_mission.feasibility import Disturbance
from cubix_mission.obstacles import obstacles_of
from cubix_mission.planning.candidates import (
    WRAP_CLEARANCE,
    Candidate,
    deploy_direction,
    wound_length,
)
from cubix_mission.planning.task import Task
from cubix_mission.tension import DEFAULT_CHAR_LENGTH

__all__ = ["Problem", "build_problem", "max_matching", "SPEED_SAFETY"]

#: fraction of the winding speed the sampled wire speeds may reach (the preflight
#: refines the peak between samples; this keeps the planner on the safe side)
SPEED_SAFETY = 0.95


@dataclass
class Problem:
    """Inputs of the search (see module docstring).

    Attributes:
        cols: (P, I, A, 6) normalised columns [-, -, -, -/L_c...].
        required: (P, 6) normalised required wrenches [N].
        half_widths: (6,) normalised disturbance box [N].
        f_min, f_max: tension bounds [N].
        valid: (I, A) pairs the per-wire checks allow.
        why_invalid: (I, A) the first reason a pair is not allowed ('' if it is).
        over_platform: (I, A) pairs whose wire crosses a platform's top somewhere
            (allowed, as the check only warns, but avoided when possible).
        winches: (I,) robot winch indices.
        candidates: the A candidates.
        task: the poses.
    """

    cols: np.ndarray
    required: np.ndarray
    half_widths: np.ndarray
    f_min: float
    f_max: float
    valid: np.ndarray
    why_invalid: np.ndarray
    over_platform: np.ndarray
    winches: tuple[int, ...]
    candidates: list[Candidate]
    task: Task


def _segment_enters_cube(p: np.ndarray, q: np.ndarray, half: float) -> bool:
    """Does the segment p->q (body frame, p on the surface) pass through the cube's
    interior? The preflight's test: slabs, the first 1 mm of the segment skipped."""
    d = q - p
    t0, t1 = 1e-3 / max(np.linalg.norm(d), 1e-9), 1.0
    lo, hi = -half + 1e-6, half - 1e-6
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if not lo < p[k] < hi:
                return False
            continue
        a, b = sorted(((lo - p[k]) / d[k], (hi - p[k]) / d[k]))
        t0, t1 = max(t0, a), min(t1, b)
        if t0 >= t1:
            return False
    return True


def _columns(transforms: np.ndarray, exits_body: np.ndarray, anchors: np.ndarray, L: float):
    """(P, I, A, 6) columns, (P, I, A) lengths and (P, I, A, 3) exit points."""
    R, p = transforms[:, :3, :3], transforms[:, :3, 3]
    rho = np.einsum("pij,nj->pni", R, exits_body)  # (P, I, 3)
    exits = rho + p[:, None, :]
    d = anchors[None, None, :, :] - exits[:, :, None, :]  # (P, I, A, 3)
    lengths = np.linalg.norm(d, axis=-1)
    s = d / np.maximum(lengths, 1e-12)[..., None]
    moment = np.cross(rho[:, :, None, :], s) / L
    return np.concatenate([s, moment], axis=-1), lengths, exits


def build_problem(
    mission, task: Task, candidates: list[Candidate], winches=None, disturbance=None
) -> Problem:
    """The column table and the pair checks for ``mission``'s robot and bounds."""
    robot = mission.robot
    dist = disturbance or Disturbance()
    L = DEFAULT_CHAR_LENGTH
    winches = tuple(range(robot.num_winches)) if winches is None else tuple(winches)
    exits_body = np.asarray(robot.exit_points_in_body, float)[list(winches)]
    anchors = np.array([c.position for c in candidates]).reshape(-1, 3)
    T = np.array([p.transform for p in task.poses])
    cols, lengths, exits = _columns(T, exits_body, anchors, L)
    scale = np.array([1.0, 1.0, 1.0, 1 / L, 1 / L, 1 / L])
    required = np.array([p.required for p in task.poses]) * scale
    half = np.array([dist.force] * 3 + [dist.moment] * 3) * scale
    I, A = len(winches), len(candidates)
    why = np.full((I, A), "", dtype=object)

    def refuse(i, a, reason):
        if not why[i, a]:
            why[i, a] = reason

    capacity = robot.winch.wire_capacity
    start_len = np.linalg.norm(
        anchors[None, :, :] - (exits_body @ task.start[:3, :3].T + task.start[:3, 3])[:, None, :],
        axis=-1,
    )
    too_long = (lengths.max(axis=0) > capacity) | (start_len > capacity)
    for i, a in zip(*np.nonzero(too_long), strict=True):
        refuse(i, a, f"needs more than the {capacity} m of wire on the drum")
    _deploy_checks(mission, task, candidates, exits_body, np.maximum(lengths.max(0), start_len),
                   refuse)  # fmt: skip
    for a, cand in enumerate(candidates):
        if cand.position[2] < mission.environment.ground.height:
            for i in range(I):
                refuse(i, a, "under the ground")
    half_size = 0.5 * robot.size
    platforms = {p.name for p in mission.environment.platforms}
    obstacles = [o for o in obstacles_of(mission.environment) if o.name not in platforms]
    slabs = [o for o in obstacles_of(mission.environment) if o.name in platforms]
    over_platform = np.zeros((I, A), bool)
    for pi, pose in enumerate(task.poses):
        Rt, pt = pose.transform[:3, :3], pose.transform[:3, 3]
        anchors_body = (anchors - pt) @ Rt  # (A, 3) in body
        for i in range(I):
            for a in range(A):
                if why[i, a]:
                    continue
                if _segment_enters_cube(exits_body[i], anchors_body[a], half_size):
                    refuse(i, a, f"cuts through the body at {pose.where}")
                    continue
                for o in obstacles:
                    if o.name != candidates[a].owner and o.hit_by(exits[pi, i], anchors[a]):
                        refuse(i, a, f"passes through {o.name} at {pose.where}")
                        break
                if not over_platform[i, a]:
                    over_platform[i, a] = any(o.hit_by(exits[pi, i], anchors[a]) for o in slabs)
    _speed_checks(task, exits_body, anchors, robot.winch.winding_speed, refuse)
    f_min = mission.control.f_min if mission.control.f_min is not None else robot.f_min
    f_max = mission.control.f_max if mission.control.f_max is not None else robot.f_max
    return Problem(
        np.ascontiguousarray(cols),
        np.ascontiguousarray(required),
        half,
        float(f_min),
        float(f_max),
        why == "",
        why,
        over_platform,
        winches,
        list(candidates),
        task,
    )


def _deploy_checks(mission, task: Task, candidates, exits_body, longest, refuse) -> None:
    """Pillar edges: only for winches a drone's wrap holds there, with the wound
    wire within the drum (``longest``: (I, A) longest straight run [m])."""
    pillars = {p.name: p for p in mission.environment.pillars}
    exits = exits_body @ task.start[:3, :3].T + task.start[:3, 3]
    capacity = mission.robot.winch.wire_capacity
    for a, cand in enumerate(candidates):
        if cand.deploy is None:
            continue
        pillar = pillars[cand.deploy[0]]
        crowded = _crowding(pillar, pillars.values())
        wound = wound_length(pillar)
        for i, exit_w in enumerate(exits):
            if crowded:
                refuse(i, a, crowded)
                continue
            if deploy_direction(pillar, exit_w, cand.position) is None:
                refuse(i, a, f"a wrap round {pillar.name} from this exit holds at another edge")
            elif longest[i, a] + wound > capacity:
                refuse(i, a, f"needs more than the {capacity} m of wire with {wound:.2f} m wound")


def _crowding(pillar, pillars) -> str:
    """Why a drone cannot wrap ``pillar`` (another pillar within its flight's
    clearance plus the drone, as the deploy step's check has it), or ''."""
    from cubix_mission.mission.steps.deploy_anchor import DRONE_RADIUS

    need = WRAP_CLEARANCE + DRONE_RADIUS
    for other in pillars:
        if other.name == pillar.name:
            continue
        d = np.abs(np.asarray(pillar.position, float) - np.asarray(other.position, float))
        gap = d - 0.5 * (np.asarray(pillar.size, float) + np.asarray(other.size, float))
        gap = float(np.linalg.norm(np.maximum(gap, 0.0)))
        if gap < need:
            return f"a wrap round {pillar.name} passes {gap:.2f} m from pillar {other.name}"
    return ""


def _speed_checks(task: Task, exits_body, anchors, speed_limit: float, refuse) -> None:
    """Sampled wire speeds of every pair along every move (60 samples each)."""
    for move in task.moves:
        traj = move.trajectory
        times = np.linspace(traj.start_time, traj.end_time, 60)
        T = np.array([traj.sample(t).transform for t in times])
        _, lengths, _ = _columns(T, exits_body, anchors, 1.0)
        rates = np.abs(np.gradient(lengths, times, axis=0)).max(axis=0)  # (I, A)
        for i, a in zip(*np.nonzero(rates > SPEED_SAFETY * speed_limit), strict=True):
            refuse(i, a, f"winds {rates[i, a] * 1000:.0f} mm/s in move {move.name}")


def max_matching(valid: np.ndarray) -> int:
    """Most winches that can get distinct allowed candidates at once."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    match = maximum_bipartite_matching(csr_matrix(valid.astype(np.int8)), perm_type="column")
    return int((match >= 0).sum())
