"""Preflight check: is a (schema-valid) mission flyable, before anything moves?

Walks the mission's plan step by step (:class:`PreflightPlan`), tracking which
wires are attached and whether a payload is hooked; each step kind checks its
own steps (its ``preflight``, :mod:`cubix_mission.mission.steps`). A ``move``
samples its whole spline (:mod:`cubix_mission.preflight_path`):

- wire length within the drum's capacity (5.3 m of wire) at every sample;
- winch speed limit (:func:`~cubix_mission.wire_speed.check_wire_speeds`);
- no wire cuts through the body (the straight wire from its exit point must
  stay outside the cube), a pillar or a tree trunk (other than the one it is
  tied to); a wire through a platform's top is reported as a warning (the
  simulator models platforms as their top slab only);
- wrench feasibility: the capacity margin (hyperplane shifting,
  :func:`~cubix_mission.feasibility.capacity_margin`) for gravity of the body
  and any hooked payload plus a disturbance box stays above ``min_margin``
  (like the paper's red circle, a pose where the controller's wrench cannot
  be produced is reported with the wire that limits it and where);

and for direct ``tension`` steps, that the targets are within the bounds.

Before the steps, the start state (:mod:`cubix_mission.preflight_geometry`:
the body above the ground, below the ceiling and clear of trunks, pillars,
platforms and payloads; anchors outside the body and within the drum; drones
outside pillars) and the plan's order and timing: wires are attached before
they are tensioned, moved on or released and attached only once, a payload is
hooked before it is released and only one at a time, a ``parallel`` group
drives the body from at most one child, no step's ``timeout`` is shorter than
its own moves, ramps and holds, and ``max_duration`` covers them all.
A ``move`` after direct-tension steps starts where physics leaves the robot,
which the plan does not know: its spline is checked from its first via pose
(or only at its target).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cubix_mission.dynamics import BodyModel
from cubix_mission.feasibility import Disturbance
from cubix_mission.kinematics import WireLayout
from cubix_mission.mission.model import Mission, StepSpec
from cubix_mission.mission.steps.move import pose_from_spec
from cubix_mission.mission.steps.registry import build_step
from cubix_mission.preflight_geometry import check_start
from cubix_mission.trajectory import Pose

__all__ = [
    "Disturbance",
    "StepVerdict",
    "PreflightReport",
    "PreflightPlan",
    "check_mission",
    "check_rest",
    "planned_duration",
]


@dataclass
class StepVerdict:
    index: int
    name: str
    kind: str
    ok: bool = True
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    worst_margin: float | None = None

    def fail(self, message: str) -> None:
        self.ok = False
        self.problems.append(message)


@dataclass
class PreflightReport:
    mission: str
    steps: list[StepVerdict]

    @property
    def flyable(self) -> bool:
        return all(s.ok for s in self.steps)

    def format(self) -> str:
        lines = [f"preflight of {self.mission}: {'flyable' if self.flyable else 'NOT flyable'}"]
        for s in self.steps:
            mark = "ok  " if s.ok else "FAIL"
            margin = (
                "" if s.worst_margin is None else f" (worst capacity margin {s.worst_margin:.1f} N)"
            )
            index = "--" if s.index < 0 else f"{s.index:>2}"
            lines.append(f"  [{mark}] {index} {s.name} ({s.kind}){margin}")
            lines += [f"         - {p}" for p in s.problems]
            lines += [f"         . {n}" for n in s.notes]
        return "\n".join(lines)


class PreflightPlan:
    """What the walk knows before each step: the attached wires, the body's pose (None
    after direct tension control: physics decides), the hooked payload, the tension
    range; a step kind's ``preflight`` reads and updates it."""

    def __init__(self, mission: Mission, disturbance: Disturbance, samples: int = 60):
        self.mission = mission
        self.robot = mission.robot
        self.dist = disturbance
        #: samples along each spline
        self.samples = samples
        self.attached: dict[str, object] = {}
        self.pose: Pose | None = pose_from_spec(mission.start)
        self.start_pose = self.pose
        self.body = BodyModel(self.robot)
        self.payload = None
        self.f_min, self.f_max = mission.control.tension_bounds(self.robot)
        self.verdicts: list[StepVerdict] = []

    def layout(self) -> WireLayout:
        wires = sorted(self.attached.values(), key=lambda w: w.winch)
        return WireLayout(
            tuple(w.winch for w in wires),
            np.array([w.anchor_position for w in wires]).reshape(-1, 3),
            tuple(w.name for w in wires),
        )

    def check(self, spec: StepSpec) -> StepVerdict:
        """Check one step (its own timeout, then its kind's ``preflight``) and record
        its verdict; a group checks its children through this too."""
        v = StepVerdict(spec.index, spec.name, spec.kind)
        self.verdicts.append(v)
        step = build_step(spec)
        own = step.least_duration()
        if spec.timeout < own:
            v.fail(f"timeout {spec.timeout:g} s is shorter than the step's own {own:.1f} s")
        step.preflight(self, v)
        return v


def check_mission(
    mission: Mission, disturbance: Disturbance | None = None, samples: int = 60
) -> PreflightReport:
    """Check every step of ``mission``; see the module docstring for what is checked."""
    plan = PreflightPlan(mission, disturbance or Disturbance(), samples)
    start = StepVerdict(-1, "start", "setup")
    for problem in check_start(mission, plan.pose.transform):
        start.fail(problem)
    planned = sum(planned_duration(s) for s in mission.steps)
    if planned > mission.max_duration:
        start.fail(
            f"max_duration {mission.max_duration:g} s is shorter than the plan's own "
            f"{planned:.1f} s of moves, ramps and holds"
        )
    plan.verdicts.append(start)
    for spec in mission.steps:
        plan.check(spec)
    from cubix_mission.planning.advice import advise_plan  # check points to plan

    report = PreflightReport(mission.name, plan.verdicts)
    advise_plan(mission, report)
    return report


def check_rest(
    mission: Mission,
    after: StepSpec,
    anchors: dict[str, np.ndarray],
    disturbance: Disturbance | None = None,
    samples: int = 60,
) -> list[StepVerdict] | None:
    """The preflight of the top-level steps after ``after`` with some wires' anchors
    moved to ``anchors`` [m, world] (a calibration's): the plan walks the mission up to
    ``after`` as :func:`check_mission` does, then takes the new anchors. Returns the
    failed verdicts (empty: the rest is flyable), or None when ``after`` is not a
    top-level step (inside a ``parallel`` group the plan's state there is not known)."""
    if not any(s is after for s in mission.steps):
        return None
    plan = PreflightPlan(mission, disturbance or Disturbance(), samples)
    steps = iter(mission.steps)
    for spec in steps:
        plan.check(spec)
        if spec is after:
            break
    for name, position in anchors.items():
        if name in plan.attached:
            wire = plan.attached[name]
            plan.attached[name] = replace(wire, anchor_position=np.asarray(position, float))
    return [v for v in (plan.check(spec) for spec in steps) if not v.ok]


def planned_duration(spec: StepSpec) -> float:
    """The least time a step takes by its own parameters [s] (moves, ramps, holds)."""
    return build_step(spec).least_duration()
