"""Each step kind's preflight (its ``preflight`` and ``least_duration``), through
:func:`cubix_mission.preflight.check_mission` on small missions."""

from __future__ import annotations

import pytest

from cubix_mission.preflight import check_mission, planned_duration

from .helpers import DRONES, FRAME, HEAD, mission

TIE = "  - attach_anchor: {name: tie, wires: all}\n"


def problems(tmp_path, steps: str, head: str = FRAME) -> dict[str, list[str]]:
    report = check_mission(mission(tmp_path, steps, head), samples=6)
    return {v.name: v.problems for v in report.steps}


def test_a_plan_in_order_has_no_problems(tmp_path):
    found = problems(
        tmp_path,
        TIE
        + """  - tension_up: {name: taut}
  - move: {name: up, to: {position: [0.0, 0.0, 0.3]}, duration: 3.0}
  - hold: {name: stay, duration: 0.5}
""",
    )
    assert all(not p for p in found.values()), found


@pytest.mark.parametrize(
    "steps,name,problem",
    [
        (TIE + TIE.replace("tie", "again"), "again", "wire w0 is attached already"),
        ("  - tension_up: {name: taut}\n", "taut", "are not attached before this tension_up step"),
        (
            "  - tension: {name: pull, targets: {w0: 10.0}}\n",
            "pull",
            "wires w0 are not attached before this tension step (attach them first)",
        ),
        (
            "  - move: {name: up, to: {position: [0.0, 0.0, 0.3]}, duration: 3.0}\n",
            "up",
            "no wires attached: a move needs the pose controller",
        ),
        (
            TIE + "  - move: {name: up, to: {position: [0.0, 0.0, 0.3]}, duration: 0.05}\n",
            "up",
            "above the winding speed 242 mm/s; shortest feasible duration",
        ),
        ("  - release_payload: {name: drop}\n", "drop", "no payload is hooked"),
        (
            "  - attach_payload: {name: a, payload: box}\n"
            "  - attach_payload: {name: b, payload: box}\n",
            "b",
            "payload box is hooked already: release it first",
        ),
        (
            "  - hold: {name: stay, duration: 5.0, timeout: 1.0}\n",
            "stay",
            "timeout 1 s is shorter than the step's own 5.0 s",
        ),
        (
            TIE + "  - parallel:\n      name: both\n      steps:\n"
            "        - hold: {duration: 1.0}\n        - tension_up: {}\n",
            "both",
            "would drive the body at the same time (a parallel group may hold at most one of "
            "tension_up, move, tension, hold, calibrate_anchors, identify_payload)",
        ),
    ],
)
def test_each_kind_reports_what_the_plan_forbids(tmp_path, steps, name, problem):
    found = problems(tmp_path, steps)
    assert any(problem in p for p in found[name]), found


def test_a_payload_changes_the_weight_the_moves_are_checked_with(tmp_path):
    lift = "  - move: {name: up, to: {position: [0.0, -0.22, 0.4]}, duration: 3.0}\n"
    hook = "  - attach_payload: {name: hook, payload: box}\n"
    plain = check_mission(mission(tmp_path, TIE + lift, FRAME), samples=6)
    loaded = check_mission(mission(tmp_path, TIE + hook + lift, FRAME), samples=6)
    margin = {r.name: r.worst_margin for r in plain.steps}["up"]
    # the box's weight moves the margin (here up: the wires pull above their f_min)
    assert abs({r.name: r.worst_margin for r in loaded.steps}["up"] - margin) > 0.5


def test_after_direct_tension_a_move_is_checked_from_its_first_via(tmp_path):
    report = check_mission(
        mission(
            tmp_path,
            "  - attach_anchor: {wires: all}\n"
            "  - tension: {targets: {left_w: 6.0}, ramp: 0.5}\n"
            "  - move: {name: go, to: {position: [0.0, 0.0, 0.5]}, duration: 4.0}\n",
            HEAD,
        ),
        samples=4,
    )
    go = next(v for v in report.steps if v.name == "go")
    assert any("starts where direct tension control left the robot" in n for n in go.notes)


def test_least_durations_of_the_kinds(tmp_path):
    steps = mission(
        tmp_path,
        TIE
        + """  - tension_up: {settle_time: 0.7}
  - move: {to: {position: [0.0, 0.0, 0.3]}, duration: 3.0, settle: 0.25}
  - tension: {targets: {w0: 10.0}, ramp: 1.5, hold: 2.0}
  - parallel: {steps: [{hold: {duration: 1.0}}, {attach_payload: {payload: box}}]}
""",
        FRAME,
    ).steps
    assert [planned_duration(s) for s in steps] == [0.0, 0.7, 3.25, 3.5, 1.0]


DEPLOYS = """  - parallel:
      name: both
      steps:
        - deploy_anchor: {name: a, drone: d_a, wire: w_a, height: 1.7}
        - deploy_anchor: {name: b, drone: d_b, wire: w_b, height: 1.7%s}
"""


def test_deploys_are_checked_for_wire_length_and_against_each_other(tmp_path):
    report = check_mission(mission(tmp_path, DEPLOYS % "", DRONES), samples=4)
    verdicts = {v.name: v for v in report.steps}
    assert report.flyable, report.format()
    assert verdicts["a"].notes[0].startswith("wire w_a: 1.73 m to the pillar + 2.33 m wound")
    crowded = check_mission(mission(tmp_path, DEPLOYS % ", clearance: 1.5", DRONES), samples=4)
    both = {v.name: v for v in crowded.steps}["both"]
    assert any("b and a fly 1.5 m and 0.4 m round pillars" in p for p in both.problems)


def test_a_release_of_a_wire_never_deployed_is_refused(tmp_path):
    steps = "  - release_anchor: {name: free, drone: d_a, wire: w_a}\n" + DEPLOYS % ""
    found = problems(tmp_path, steps, DRONES)
    assert found["free"] == ["wire w_a is released but was never deployed"]
