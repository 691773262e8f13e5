"""``plan``: the wire layout with the largest worst-case capacity margin for a task.

:func:`plan_mission` builds the problem (:mod:`.problem`), searches it
(:mod:`.search`), refines heights chosen on ranges, writes the mission with the
chosen wires (:mod:`.writer`) and re-checks that mission with the real
preflight (:func:`cubix_mission.preflight.check_mission`): a layout is only
returned as flyable if that independent check agrees. When nothing works,
:mod:`.diagnosis` says which requirement is impossible.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from cubix_mission.feasibility import capacity_margin
from cubix_mission.kinematics import wire_matrix
from cubix_mission.planning.candidates import (
    RANGE_LEVELS,
    Candidate,
    candidates_of,
    pillar_candidates,
    pillar_notes,
    tree_point,
)
from cubix_mission.planning.diagnosis import diagnose
from cubix_mission.planning.problem import Problem, build_problem, max_matching
from cubix_mission.planning.search import SearchResult, evaluate, search
from cubix_mission.planning.task import TaskBox, task_of
from cubix_mission.planning.writer import ties_wires, write_mission
from cubix_mission.tension import DEFAULT_CHAR_LENGTH

__all__ = ["PlannedWire", "PlanResult", "plan_mission", "recheck"]


@dataclass(frozen=True)
class PlannedWire:
    winch: int
    candidate: Candidate


@dataclass
class PlanResult:
    """What ``plan`` found.

    Attributes:
        wires: the chosen (winch, candidate) pairs, in winch order ([] if none).
        margin: worst capacity margin over the task's poses [N] (search samples).
        limiting: "pose, wires on bounds" text of the limiting facet.
        proven: the search was exhaustive (the margin is the optimum).
        seconds: search time [s]; nodes, evaluations: search effort.
        text: the planned mission (YAML) or None.
        report: the preflight report of ``text`` (independently re-run) or None.
        problems: why no layout works (empty if one does).
        notes: what the planner left out or assumed.
    """

    wires: list[PlannedWire]
    margin: float
    limiting: str
    proven: bool
    seconds: float
    nodes: int = 0
    evaluations: int = 0
    text: str | None = None
    report: object = None
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    candidates: int = 0
    poses: list = field(default_factory=list)  #: the task's poses (TaskPose)

    @property
    def flyable(self) -> bool:
        return bool(self.wires) and self.report is not None and self.report.flyable


def _search_off_platforms(problem, n, max_nodes, starts, time_limit, notes) -> SearchResult:
    """The search, first with wires kept off platform tops (the check warns about
    them); with them only if that finds no layout with a margin >= 0."""
    valid = problem.valid
    strict = valid & ~problem.over_platform
    if problem.over_platform[valid].any() and max_matching(strict) >= n:
        problem.valid = strict
        result = search(problem, n, max_nodes=max_nodes, starts=starts, time_limit=time_limit)
        problem.valid = valid
        if np.isfinite(result.margin) and result.margin >= 0:
            notes.append("wires kept off the platforms' tops")
            return result
        notes.append("no layout with the wires off the platforms' tops: some cross them")
    return search(problem, n, max_nodes=max_nodes, starts=starts, time_limit=time_limit)


def _limiting(problem: Problem, assign: np.ndarray, mission) -> str:
    m, p, _, flat = evaluate(problem, assign)
    pose = problem.task.poses[p]
    used = [i for i in range(len(assign)) if assign[i] >= 0]
    winches = [problem.winches[i] for i in used]
    anchors = np.array([problem.candidates[assign[i]].position for i in used])
    exits = np.asarray(mission.robot.exit_points_in_body, float)[winches]
    W = wire_matrix(pose.transform, exits, anchors)
    L = DEFAULT_CHAR_LENGTH
    scale = np.array([1, 1, 1, L, L, L])  # back from the normalised wrench space
    res = capacity_margin(
        W, problem.f_min, problem.f_max, problem.required[p] * scale, problem.half_widths * scale
    )
    if flat:
        return f"{pose.where}: W has rank {res.rank} < 6 (radial or coplanar wires)"
    bounds = ", ".join(f"w{winches[i]} on f_{b}" for i, b in res.limiting_wires)
    return f"{pose.where}: {bounds or 'the bounds'}"


def _refine_ranges(mission, problem: Problem, assign: np.ndarray) -> list[Candidate]:
    """Chosen candidates, with heights on ranges refined one wire at a time (the
    others fixed): the wire's column is recomputed for each trial height and its
    per-wire checks re-run."""
    chosen = [problem.candidates[a] if a >= 0 else None for a in assign]
    used = [i for i, c in enumerate(chosen) if c is not None]
    cols = np.stack([problem.cols[:, i, assign[i]] for i in used], axis=1)  # (P, m, 6)
    trees = {t.name: t for t in mission.environment.trees}
    for k, i in enumerate(used):
        cand = chosen[i]
        if cand.range is None or cand.range[3] - cand.range[2] < 1e-6:
            continue
        tree_name, _, low, high, toward = cand.range

        def at(z, cand=cand, tree_name=tree_name, toward=toward):
            pos = tree_point(trees[tree_name], float(z), toward)
            name = f"{cand.name.split('@')[0]}@{z:.3f}"
            return Candidate(name, pos, "range", tree_name, cand.range)

        def column(z, i=i):
            one = build_problem(mission, problem.task, [at(z)], [problem.winches[i]])
            return one.cols[:, 0, 0] if one.valid[0, 0] else None

        def score(z, k=k):
            col = column(z)
            if col is None:
                return np.inf
            trial = cols.copy()
            trial[:, k] = col
            return -_columns_margin(problem, trial)

        res = minimize_scalar(
            score, bounds=(low, high), method="bounded", options={"xatol": 0.02, "maxiter": 12}
        )
        if res.fun < score(float(cand.position[2])):
            chosen[i] = at(res.x)
            cols[:, k] = column(res.x)
    return chosen


def _columns_margin(problem: Problem, cols: np.ndarray) -> float:
    """Exact margin of the layout whose (P, m, 6) columns are given."""
    from cubix_mission.planning.kernels import assignment_margin

    m = cols.shape[1]
    table = np.ascontiguousarray(cols[:, :, None, :])
    return float(
        assignment_margin(
            table, problem.required, problem.half_widths, problem.f_min, problem.f_max,
            np.zeros(m, np.int64),
        )[0]
    )  # fmt: skip


def _margin_of(mission, problem: Problem, chosen: list[Candidate | None]) -> float:
    """Margin of a layout given by candidates (pair checks included: -inf if any fails)."""
    used = [i for i, c in enumerate(chosen) if c is not None]
    sub = build_problem(
        mission, problem.task, [chosen[i] for i in used], [problem.winches[i] for i in used]
    )
    if not all(sub.valid[k, k] for k in range(len(used))):
        return -np.inf
    return evaluate(sub, np.arange(len(used)))[0]


def plan_mission(
    mission,
    data: dict,
    n_wires: int | None = None,
    box: TaskBox | None = None,
    samples: int = 12,
    max_nodes: int = 0,
    check: bool = True,
    time_limit: float | None = 20.0,
    levels: int = RANGE_LEVELS,
) -> PlanResult:
    """Plan ``mission``'s wires (``data``: its YAML as plain data, for writing)."""
    t0 = time.perf_counter()
    deployable = not ties_wires(data.get("steps"))
    notes = pillar_notes(mission.environment, deployable)
    if n_wires is not None and 3 <= n_wires < 6 and len(mission.wires) == n_wires:
        problems = [
            f"{n_wires} wires cannot hold a pose under the pose controller (W has rank < 6): "
            f"drive them by tension steps ('tension: {{to: {{position: [...]}}}}', "
            f"docs/planning.md)",
            region_text(mission),
        ]
        return PlanResult([], -np.inf, "", False, time.perf_counter() - t0, problems=problems)
    task = task_of(mission, samples=samples, box=box)
    if not task.poses:
        return PlanResult(
            [],
            -np.inf,
            "",
            False,
            0.0,
            problems=["the mission has no move steps and no task: section: nothing to plan for"],
            notes=notes,
        )
    candidates = candidates_of(mission.environment, task.centre_xy(), levels)
    if deployable:
        candidates += pillar_candidates(mission.environment, levels)
    n = mission.robot.num_winches if n_wires is None else n_wires
    problem = build_problem(mission, task, candidates) if candidates else None
    if problem is None or n > len(candidates) or n < 6:
        problems = diagnose(mission, problem, candidates, n, None)
        return PlanResult(
            [],
            -np.inf,
            "",
            False,
            time.perf_counter() - t0,
            problems=problems,
            notes=notes,
            candidates=len(candidates),
        )
    if max_matching(problem.valid) < n:
        problems = diagnose(mission, problem, candidates, n, None)
        return PlanResult(
            [],
            -np.inf,
            "",
            True,
            time.perf_counter() - t0,
            problems=problems,
            notes=notes,
            candidates=len(candidates),
        )
    starts = 4 if len(candidates) <= n else 12
    result = _search_off_platforms(problem, n, max_nodes, starts, time_limit, notes)
    seconds = time.perf_counter() - t0
    if not np.isfinite(result.margin) or result.margin < 0 or np.all(result.assign < 0):
        problems = diagnose(mission, problem, candidates, n, result)
        return PlanResult(
            [],
            result.margin,
            "",
            result.proven,
            seconds,
            result.nodes,
            result.evaluations,
            problems=problems,
            notes=notes,
            candidates=len(candidates),
        )
    chosen = _refine_ranges(mission, problem, result.assign)
    wires = [PlannedWire(problem.winches[i], c) for i, c in enumerate(chosen) if c is not None]
    margin = _margin_of(mission, problem, chosen)
    out = PlanResult(
        wires,
        margin,
        _limiting(problem, result.assign, mission),
        result.proven,
        time.perf_counter() - t0,
        result.nodes,
        result.evaluations,
        notes=notes,
        candidates=len(candidates),
    )
    out.poses = task.poses
    out.text = write_mission(mission, data, wires, margin)
    if check:
        out.report = recheck(out.text, mission)
        if not out.report.flyable:
            out.problems.append(
                "the planned layout does not pass the preflight check (see its report): "
                "try more samples along the moves (--samples)"
            )
    return out


def region_text(mission, points: int = 4) -> str:
    """Where the mission's own (under-actuated) wires can hold the body by tension."""
    from cubix_mission.planning.equilibrium import reachable_region

    if any(not np.all(np.isfinite(w.anchor_position)) for w in mission.wires):
        return "the reachable region needs every anchor's position (drone-deployed wires)"
    grid, ok = reachable_region(mission, points)
    if not ok.any():
        return f"direct tension holds the body at none of {len(grid)} grid points"
    inside = grid[ok]
    spans = ", ".join(
        f"{a} {inside[:, k].min():.2f}..{inside[:, k].max():.2f}" for k, a in enumerate("xyz")
    )
    return (
        f"direct tension with these wires holds the body (tensions within the bounds) at "
        f"{int(ok.sum())} of {len(grid)} grid points over the anchors' box: {spans} m"
    )


def recheck(text: str, mission):
    """The preflight of the written mission, loaded from its text like a user's file."""
    from pathlib import Path

    from cubix_mission.mission.schema import parse_mission
    from cubix_mission.preflight import check_mission
    from cubix_mission.yamlio import load_yaml

    doc = load_yaml(mission.source, text=text)
    return check_mission(parse_mission(doc, text, base_dir=Path(mission.source).parent))
