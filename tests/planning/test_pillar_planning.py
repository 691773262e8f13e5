"""Drone-deployed wires in ``plan``: a pillar's edges near its tags are candidates for
the winches whose wire a wrap holds there; the written mission has a drone and a
``deploy_anchor`` step per such wire, and the schema resolves each wire's anchor to
the edge that was planned."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cubix_mission.cli import main
from cubix_mission.mission.schema import load_mission
from cubix_mission.planning.candidates import (
    candidates_of,
    pillar_candidates,
    pillar_heights,
    pillar_notes,
)
from cubix_mission.planning.problem import build_problem
from cubix_mission.planning.task import task_of
from cubix_mission.preflight import check_mission
from cubix_mission.spatial import matrix_from_rpy
from tests.planning.sites import load

TAGS = """\
      tags:
        - {{id: {0}, face: "+x", size: 0.12, height: 1.77}}
        - {{id: {1}, face: "-x", size: 0.12, height: 1.77}}
        - {{id: {2}, face: "+y", size: 0.12, height: 1.77}}
        - {{id: {3}, face: "-y", size: 0.12, height: 1.77}}
"""

#: six fixed points and two hanging pillars 1.7 m apart: 8 winches need both pillars
HALL = (
    """\
name: small_hall
environment:
  ceiling: 2.6
  anchors:
    - {name: hook_a, kind: hook, position: [1.3, -1.0, 2.5]}
    - {name: hook_d, kind: hook, position: [0.2, 1.4, 2.5]}
    - {name: floor_a, position: [1.3, -1.0, 0.1]}
    - {name: floor_b, position: [1.3, 1.0, 0.1]}
    - {name: floor_c, position: [-0.7, -1.3, 0.1]}
    - {name: floor_d, position: [-0.7, 1.3, 0.1]}
  pillars:
    - name: pillar_w
      position: [-1.4, 1.2]
      z_bottom: 0.6
      z_top: 2.6
      anchor_heights: [1.77, 1.77]
"""
    + TAGS.format(0, 1, 2, 3)
    + """\
    - name: pillar_s
      position: [-1.4, -1.2]
      z_bottom: 0.6
      z_top: 2.6
      anchor_heights: [1.77, 1.77]
"""
    + TAGS.format(4, 5, 6, 7)
    + """\
start:
  position: [0.0, 0.0, 0.13]
wires: []
steps:
  - move:
      name: lift
      to: {position: [0.0, 0.0, 0.7]}
      duration: 6.0
"""
)


def test_wrap_heights_stay_within_reach_of_the_tags():
    """A drone loses tags 0.37 m away while it wraps: only heights within 0.075 m of
    a tag are offered (and the tags' own height); a pillar without tags offers none."""
    mission, _ = load(HALL.replace("anchor_heights: [1.77, 1.77]", "anchor_heights: [1.4, 2.0]"))
    pillar = mission.environment.pillars[0]
    assert pillar_heights(pillar) == pytest.approx([1.7, 1.77])  # of 1.4, 1.55, 1.7, 1.85, 2.0
    bare, _ = load(HALL.replace(TAGS.format(0, 1, 2, 3), ""))
    names = {c.deploy[0] for c in pillar_candidates(bare.environment)}
    assert names == {"pillar_s"}
    (note,) = pillar_notes(bare.environment)
    assert "pillar_w" in note and "no AprilTags" in note
    far, _ = load(HALL.replace("anchor_heights: [1.77, 1.77]", "anchor_heights: [1.0, 1.5]"))
    assert not pillar_candidates(far.environment)
    notes = pillar_notes(far.environment)
    assert len(notes) == 2 and all("tags are at 1.77 m" in n for n in notes)
    tied = pillar_notes(mission.environment, deployable=False)
    assert len(tied) == 2 and all("not planned" in n for n in tied)


def supporting(exit_xy, corner_xy, corners) -> bool:
    """Independent: a wire from ``exit_xy`` first touches the convex section at
    ``corner_xy`` iff every other corner lies on one side of the line through them."""
    d = corner_xy - exit_xy
    sides = [np.sign(d[0] * (c[1] - exit_xy[1]) - d[1] * (c[0] - exit_xy[0])) for c in corners]
    sides = [s for c, s in zip(corners, sides, strict=True) if np.linalg.norm(c - corner_xy) > 1e-9]
    return len(set(sides)) == 1


def test_an_edge_is_offered_only_to_winches_whose_wire_a_wrap_holds_there():
    mission, _ = load(HALL)
    task = task_of(mission, samples=4)
    cands = candidates_of(mission.environment, task.centre_xy())
    edges = pillar_candidates(mission.environment)
    problem = build_problem(mission, task, cands + edges)
    exits = np.asarray(mission.robot.exit_points_in_body) + task.start[:3, 3]
    pillars = {p.name: p for p in mission.environment.pillars}
    seen = set()
    for a, c in enumerate(edges, start=len(cands)):
        corners = [e.position[:2] for e in edges if e.deploy[0] == c.deploy[0]][:4]
        assert pillars[c.deploy[0]].size == pytest.approx([0.35, 0.70])
        for i, exit_w in enumerate(exits):
            held = supporting(exit_w[:2], c.position[:2], corners)
            other_edge = "holds at another edge" in problem.why_invalid[i, a]
            assert other_edge == (not held), (c.name, i)
            seen.add(held)
    assert seen == {True, False}


def test_plan_deploys_the_pillar_wires_where_it_planned_them(tmp_path, capsys):
    path, out = tmp_path / "hall.yaml", tmp_path / "planned.yaml"
    path.write_text(HALL)
    args = ["--samples", "4", "--time-limit", "0", "--json", "--write", str(out)]
    assert main(["plan", str(path), *args]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["flyable"] and doc["proven_optimal"] and doc["margin"] > 30.0, doc["problems"]
    deployed = {w["winch"]: w for w in doc["wires"] if w["deployed_round"]}
    assert {w["deployed_round"] for w in deployed.values()} == {"pillar_w", "pillar_s"}
    # independently: load the written file like a user's, re-run the check
    written = load_mission(out)
    assert check_mission(written).flyable
    assert written.max_duration == 240.0 * 2 + 300.0  # room for both deploys' timeouts
    # pillars 1.7 m apart: both wraps at once, before the tension-up
    kinds = [s.kind for s in written.steps]
    assert kinds == ["attach_anchor", "parallel", "tension_up", "move"]
    assert [c.kind for c in written.steps[1].children] == ["deploy_anchor"] * 2
    carried = {d.carries for d in written.drones}
    R = matrix_from_rpy(written.start.rpy)
    for wire in written.wires:
        if wire.winch not in deployed:
            assert wire.pillar is None
            continue
        planned = deployed[wire.winch]
        assert wire.pillar == planned["deployed_round"] and wire.name in carried
        # the schema resolves the anchor from the deploy step's height and direction
        np.testing.assert_allclose(wire.anchor_position, planned["position"], atol=1e-9)
        exit_xy = (R @ written.robot.exit_points_in_body[wire.winch] + written.start.position)[:2]
        assert np.linalg.norm(exit_xy - np.array(planned["position"][:2])) > 1.0


def test_drones_for_the_same_pillar_start_apart():
    """Two wires to one pillar: the second drone starts 0.35 m from the first, on the
    same 0.5 m circle round the robot, as near the pillar's heading as that allows."""
    from cubix_mission.planning.writer import _drone_spot

    centre, heading = np.array([0.2, -0.1]), np.radians(150.0)
    first = _drone_spot(centre, heading, [])
    second = _drone_spot(centre, heading, [first])
    np.testing.assert_allclose(first, centre + 0.5 * np.array([np.cos(heading), np.sin(heading)]))
    assert np.linalg.norm(second - centre) == pytest.approx(0.5)
    assert 0.35 <= np.linalg.norm(second - first) < 0.45


def test_pillars_too_close_for_a_drone_to_wrap_are_not_offered():
    """The deploy step refuses a wrap whose 0.4 m clearance (+ the drone) reaches
    another pillar: the planner does not offer those edges."""
    close = HALL.replace("position: [-1.4, -1.2]", "position: [-1.4, 0.1]")
    mission, _ = load(close)
    task = task_of(mission, samples=4)
    edges = pillar_candidates(mission.environment)
    problem = build_problem(mission, task, edges)
    assert not problem.valid.any()
    assert all("passes 0.40 m from pillar" in w for w in problem.why_invalid.ravel())
    mission, _ = load(HALL)  # 1.7 m apart: wrappable
    edges = pillar_candidates(mission.environment)
    assert build_problem(mission, task_of(mission, samples=4), edges).valid.any()


def test_wraps_of_pillars_closer_than_two_flights_run_one_after_the_other():
    from cubix_mission.planning.writer import _apart

    mission, _ = load(HALL)
    w, s = mission.environment.pillars
    assert _apart([w, s]) and not _apart([w, w])
    near, _ = load(
        HALL.replace("position: [-1.4, -1.2]", "position: [-1.4, -0.9]").replace(
            "position: [-1.4, 1.2]", "position: [-1.4, 0.9]"
        )
    )
    assert not _apart(list(near.environment.pillars))  # 1.1 m: the step's rule, no margin
