"""The search: branch and bound equals brute force, margins equal feasibility's,
radial layouts are never returned."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cubix_mission.feasibility import capacity_margin
from cubix_mission.kinematics import wire_matrix
from cubix_mission.planning.candidates import candidates_of
from cubix_mission.planning.problem import build_problem
from cubix_mission.planning.search import brute_force, evaluate, search
from cubix_mission.planning.task import task_of
from cubix_mission.preflight import Disturbance
from tests.planning.sites import FRAME, load

# one xdist worker runs the whole module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("search")


@pytest.fixture(scope="module")
def frame():
    mission, _ = load(FRAME)
    task = task_of(mission, samples=3)
    cands = candidates_of(mission.environment, task.centre_xy())
    return mission, task, cands


def test_kernel_margin_equals_feasibility(frame):
    """The compiled margin against cubix_mission.feasibility on real wire matrices."""
    mission, task, cands = frame
    problem = build_problem(mission, task, cands)
    rng = np.random.default_rng(3)
    exits = np.asarray(mission.robot.exit_points_in_body)
    d = Disturbance()
    box = np.array([d.force] * 3 + [d.moment] * 3)
    for assign in [rng.permutation(8) for _ in range(4)] + [np.array([0, 1, 2, 3, 4, 5, -1, 7])]:
        used = np.nonzero(assign >= 0)[0]
        anchors = np.array([cands[a].position for a in assign[used]])
        expected = min(
            capacity_margin(
                wire_matrix(p.transform, exits[used], anchors),
                problem.f_min,
                problem.f_max,
                p.required,
                box,
            ).margin
            for p in task.poses
        )
        assert evaluate(problem, assign)[0] == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize(
    ("winches", "n_used"), [((0, 1, 2, 3, 4, 5), 6), ((0, 1, 2, 4, 5, 6, 7), 6)]
)
def test_branch_and_bound_equals_brute_force(frame, winches, n_used):
    mission, task, cands = frame
    problem = build_problem(mission, task, cands[:7], winches=winches)
    exact = brute_force(problem, n_used)
    found = search(problem, n_used, starts=1)
    assert exact.nodes > 500  # it did enumerate
    assert found.proven
    assert found.margin == pytest.approx(exact.margin, abs=1e-9)
    assert evaluate(problem, found.assign)[0] == pytest.approx(exact.margin, abs=1e-9)
    assert (found.assign >= 0).sum() == n_used


def test_branch_and_bound_alone_finds_the_optimum(frame):
    """Without the heuristic's incumbent the bound still prunes and stays exact."""
    from cubix_mission.planning.kernels import branch_and_bound

    mission, task, cands = frame
    problem = build_problem(mission, task, cands[:7], winches=(0, 1, 2, 3, 4, 5))
    exact = brute_force(problem, 6)
    assign, margin, nodes, finished = branch_and_bound(
        problem.cols, problem.required, problem.half_widths, problem.f_min,
        problem.f_max, problem.valid, 6, -np.inf, 0,
    )  # fmt: skip
    assert finished and margin == pytest.approx(exact.margin, abs=1e-9)
    assert nodes < sum(len(list(itertools.permutations(range(7), k))) for k in range(1, 7))


def _radial(mission, cands):
    """Each winch to the corner of its own octant (DESIGN pitfall: W loses rank)."""
    exits = np.asarray(mission.robot.exit_points_in_body)
    pos = np.array([c.position for c in cands]) - [0.0, 0.0, 0.6]
    return np.array([int(np.argmax(pos @ e)) for e in exits])


def test_radial_layout_is_never_returned(frame):
    mission, task, cands = frame
    problem = build_problem(mission, task, cands)
    radial = _radial(mission, cands)
    assert len(set(radial)) == 8 and evaluate(problem, radial)[0] == -np.inf
    found = search(problem)
    assert found.proven and found.margin > 0
    assert not np.array_equal(found.assign, radial)
    exits = np.asarray(mission.robot.exit_points_in_body)
    anchors = np.array([cands[a].position for a in found.assign])
    for p in task.poses:
        W = wire_matrix(p.transform, exits, anchors)
        assert np.linalg.matrix_rank(W, tol=1e-6) == 6
    # with only the radial pairs allowed there is nothing to return
    problem.valid[:] = False
    problem.valid[np.arange(8), radial] = True
    assert search(problem).margin == -np.inf


def test_task_box_adds_poses_with_its_payload(frame):
    from cubix_mission.dynamics import GRAVITY
    from cubix_mission.planning.task import TaskBox

    mission, _, _ = frame
    box = TaskBox(np.array([-0.1, -0.1, 0.4]), np.array([0.1, 0.1, 0.6]), (np.zeros(3),), 1.5, 2)
    task = task_of(mission, samples=3, box=box)
    boxed = [p for p in task.poses if p.where.startswith("task box")]
    assert len(task.poses) == 2 * 3 + 8 and len(boxed) == 8
    weight = (mission.robot.mass + 1.5) * GRAVITY
    assert all(p.required[2] == pytest.approx(weight) for p in boxed)
