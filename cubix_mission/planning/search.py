"""The search for the assignment with the largest worst-case capacity margin.

Two stages, both on the compiled kernels of :mod:`cubix_mission.planning.kernels`:

1. **Heuristic** (:func:`local_search`): random valid starts, each improved by
   first-improvement local search over the moves "swap the anchors of two
   winches", "move a winch to a free candidate" and (with fewer wires than
   winches) "hand a wire to an unused winch", until no move improves the worst
   margin. A layout whose ``W`` loses rank somewhere scores by the number of such
   poses, so the search climbs out of radial (flat) layouts first.
2. **Branch and bound** (:func:`kernels.branch_and_bound`) seeded with the
   heuristic's margin: exhaustive with pruning, so for 8 winches over 8 fixed
   anchors it returns the optimum of all 8! assignments. With many candidates it
   runs under a node budget and the result says whether it was proven optimal.

Candidates on a height range are sampled at a few heights for both stages; the
heights of the chosen ones are then refined one at a time with
``scipy.optimize.minimize_scalar`` (bounded), the other wires fixed
(:mod:`cubix_mission.planning.planner`).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

from cubix_mission.planning.kernels import assignment_margin, branch_and_bound
from cubix_mission.planning.problem import Problem

__all__ = ["SearchResult", "evaluate", "local_search", "search", "brute_force"]

#: score of a layout flat (rank < 6) at one pose: below every real margin
FLAT_SCORE = -1.0e6


@dataclass
class SearchResult:
    """Best assignment found: ``assign[i]`` candidate index of winch ``i`` (-1 unused)."""

    assign: np.ndarray
    margin: float
    proven: bool
    nodes: int
    evaluations: int
    seconds: float


def evaluate(problem: Problem, assign: np.ndarray) -> tuple[float, int, np.ndarray, int]:
    """Exact margin of one assignment: (margin [N], limiting pose, normal, flat poses)."""
    m, p, e, flat = assignment_margin(
        problem.cols,
        problem.required,
        problem.half_widths,
        problem.f_min,
        problem.f_max,
        np.asarray(assign, np.int64),
    )
    return float(m), int(p), e, int(flat)


def _score(problem: Problem, assign: np.ndarray) -> float:
    m, _, _, flat = evaluate(problem, assign)
    return FLAT_SCORE * flat if flat else m


def _random_start(problem: Problem, n_used: int, rng) -> np.ndarray | None:
    I, A = problem.valid.shape
    for _ in range(50):
        assign = np.full(I, -1, np.int64)
        used = rng.choice(I, n_used, replace=False)
        taken: set[int] = set()
        for i in rng.permutation(used):
            options = [a for a in np.nonzero(problem.valid[i])[0] if a not in taken]
            if not options:
                break
            assign[i] = rng.choice(options)
            taken.add(int(assign[i]))
        else:
            return assign
    return None


def _neighbours(problem: Problem, assign: np.ndarray):
    I, A = problem.valid.shape
    taken = set(int(a) for a in assign if a >= 0)
    for i, j in itertools.combinations(range(I), 2):  # swap (also used <-> unused)
        a, b = assign[i], assign[j]
        if a == b or (b >= 0 and not problem.valid[i, b]) or (a >= 0 and not problem.valid[j, a]):
            continue
        out = assign.copy()
        out[i], out[j] = b, a
        yield out
    for i in range(I):  # move to a free candidate
        if assign[i] < 0:
            continue
        for a in range(A):
            if a not in taken and problem.valid[i, a]:
                out = assign.copy()
                out[i] = a
                yield out


def local_search(
    problem: Problem,
    n_used: int,
    starts: int = 4,
    seed: int = 0,
    time_limit: float = 20.0,
    target: float = np.inf,
) -> SearchResult:
    """The heuristic of the module docstring; deterministic for a given ``seed``;
    stops as soon as a margin reaches ``target``."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    best, best_score, evaluations = None, -np.inf, 0
    for _ in range(starts):
        assign = _random_start(problem, n_used, rng)
        if assign is None:
            break
        score = _score(problem, assign)
        evaluations += 1
        improved = True
        while improved and time.perf_counter() - t0 < time_limit:
            improved = False
            for candidate in _neighbours(problem, assign):
                s = _score(problem, candidate)
                evaluations += 1
                if s > score + 1e-9:
                    assign, score, improved = candidate, s, True
                    break
            if score >= target:
                break
        if score > best_score:
            best, best_score = assign, score
        if time.perf_counter() - t0 > time_limit or best_score >= target:
            break
    if best is None:
        return SearchResult(np.full(problem.valid.shape[0], -1), -np.inf, False, 0, 0, 0.0)
    margin = best_score if best_score > FLAT_SCORE / 2 else -np.inf
    return SearchResult(best, margin, False, 0, evaluations, time.perf_counter() - t0)


def search(
    problem: Problem,
    n_used: int | None = None,
    max_nodes: int = 0,
    starts: int = 4,
    seed: int = 0,
    target: float = np.inf,
    time_limit: float | None = None,
) -> SearchResult:
    """Heuristic, then branch and bound seeded with its margin (module docstring).

    ``max_nodes`` 0 searches exhaustively; otherwise the result's ``proven`` says
    whether the budget sufficed. With a finite ``target`` the search only asks
    "is some margin >= target?": it stops at the first such assignment (not
    proven optimal) and the bound prunes everything below the target. With
    ``time_limit`` [s] the node budget is set from the node rate of a short first
    run so the whole search ends within about that time.
    """
    I = problem.valid.shape[0]
    n_used = I if n_used is None else n_used
    if not 6 <= n_used <= min(I, problem.valid.shape[1]):
        raise ValueError(f"cannot search for {n_used} wires with {I} winches")
    # the kernels compile (or load from numba's cache) before the clock starts: on the
    # first plan after an install the compile took the time budget (three_trees: no
    # flyable layout, -1.0 N, against 57.8 N once cached)
    start = _random_start(problem, n_used, np.random.default_rng(seed))
    if start is not None:
        _score(problem, start)
    t0 = time.perf_counter()
    limit = 20.0 if time_limit is None else 0.3 * time_limit
    heuristic = local_search(
        problem, n_used, starts=starts, seed=seed, target=target, time_limit=limit
    )
    if heuristic.margin >= target:
        heuristic.seconds = time.perf_counter() - t0
        return heuristic
    incumbent = heuristic.margin - 1e-9 if np.isfinite(heuristic.margin) else -np.inf
    if np.isfinite(target):
        incumbent = max(incumbent, target - 1e-9)

    def run(budget: int):
        return branch_and_bound(
            problem.cols,
            problem.required,
            problem.half_widths,
            problem.f_min,
            problem.f_max,
            problem.valid,
            n_used,
            incumbent,
            budget,
        )

    if time_limit is None:
        assign, margin, nodes, finished = run(max_nodes)
    else:
        t_compile = time.perf_counter()
        run(1)  # compiles the kernel on a cold cache: not part of the time budget
        t0 += time.perf_counter() - t_compile
        t1 = time.perf_counter()
        probe = 2000
        assign, margin, nodes, finished = run(probe)
        spent = time.perf_counter() - t1
        left = time_limit - (time.perf_counter() - t0)
        if not finished and left > 0:
            # deeper nodes cost more than the probe's first ones: keep a safety factor
            budget = max(probe + 1, int(0.5 * probe / max(spent, 1e-6) * left))
            budget = budget if max_nodes <= 0 else min(budget, max_nodes)
            assign, margin, nodes, finished = run(budget)
    if np.all(assign < 0) or margin <= heuristic.margin:
        assign, margin = heuristic.assign, heuristic.margin
    return SearchResult(
        np.asarray(assign),
        float(margin),
        bool(finished),
        int(nodes),
        heuristic.evaluations,
        time.perf_counter() - t0,
    )


def brute_force(problem: Problem, n_used: int | None = None) -> SearchResult:
    """Every assignment of ``n_used`` winches to distinct valid candidates, each
    evaluated exactly: the reference the branch and bound must match."""
    t0 = time.perf_counter()
    I, A = problem.valid.shape
    n_used = I if n_used is None else n_used
    best, best_margin, count = np.full(I, -1), -np.inf, 0
    for winches in itertools.combinations(range(I), n_used):
        for anchors in itertools.permutations(range(A), n_used):
            if not all(problem.valid[i, a] for i, a in zip(winches, anchors, strict=True)):
                continue
            assign = np.full(I, -1, np.int64)
            assign[list(winches)] = anchors
            m = evaluate(problem, assign)[0]
            count += 1
            if m > best_margin:
                best, best_margin = assign, m
    return SearchResult(best, best_margin, True, count, count, time.perf_counter() - t0)
