"""``identify_payload``: weigh the hooked payload from the wires' wrench.

Issue 16, item 5. After ``attach_payload`` the controller's model has the
environment's numbers for the payload; this step raises the body by ``rise`` [m]
over ``duration`` [s] on the pose controller and averages, over the middle half
of that move, the wrench of the tensions the winches hold (``W (f_final + F_f)``,
the final tensions less the friction the compensation overcomes) and the
attitude; it estimates the payload's mass and CoM (:mod:`cubix_mission.payload_id`)
and gives them to the controller (``RunContext.set_payload_identified``). It
fails when the estimate is further than ``max_error`` (a fraction) from the
nominal mass, which says the wrong box was hooked, or none.

Why a slow rise and not a hold: a back-drivable gear holds a wire at rest with
anything between the driving pull and ``1/(mu mu_b)`` (~2x) of it, so at rest the
current does not say the tension (docs/robot.md). While every wire moves, the
controller's eq. 3 with the gear's gain for its direction gives the tension asked
for, and over the middle half of the rise (symmetric about its midpoint) the
trajectory's acceleration averages to zero, so the mean wrench is the weight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cubix_mission.mission.context import ControlMode, RunContext
from cubix_mission.mission.steps.base import Step, StepParams, StepStatus
from cubix_mission.mission.steps.parsing import ParseContext, all_set
from cubix_mission.payload_id import estimate_payload
from cubix_mission.spatial import matrix_from_quat_xyzw
from cubix_mission.trajectory import Pose, Trajectory
from cubix_mission.yamlio import Reader

__all__ = ["IdentifyPayloadStep"]


@dataclass(frozen=True)
class IdentifyPayloadParams(StepParams):
    """``rise`` [m] of the body over ``duration`` [s] (the wrench is averaged over its
    middle half); ``max_error``: the largest accepted ``|m - m_nominal| / m_nominal``."""

    rise: float
    duration: float
    max_error: float

    @classmethod
    def parse(cls, p: Reader, ctx: ParseContext) -> IdentifyPayloadParams | None:
        rise = p.number("rise", 0.05, lo=-0.5, hi=0.5, unit="m")
        duration = p.number("duration", 2.0, lo=0.2, hi=60.0, unit="s")
        max_error = p.number("max_error", 0.5, lo=0.0, lo_open=True, hi=10.0)
        if rise is not None and abs(rise) < 0.005:
            p.error(
                f"rise must be at least 5 mm either way (every wire must move), got {rise}", "rise"
            )
            return None
        return cls(rise, duration, max_error) if all_set(rise, duration, max_error) else None


class IdentifyPayloadStep(Step):
    """Weigh the hooked payload on a slow rise; the controller compensates the estimate."""

    kind = "identify_payload"
    Params = IdentifyPayloadParams
    params: IdentifyPayloadParams
    drives_body = True

    @classmethod
    def timeout_for(cls, params: IdentifyPayloadParams) -> float:
        return params.duration + 10.0

    def least_duration(self) -> float:
        return self.params.duration

    def preflight(self, plan, verdict) -> None:
        if plan.payload is None:
            verdict.fail("no payload is hooked: identify_payload follows attach_payload")
        if plan.pose is None:
            verdict.fail("identify_payload rises on the pose controller: a move comes first")
        else:  # the plan goes on from the top of the rise
            rise = np.array([0.0, 0.0, self.params.rise])
            plan.pose = Pose(np.asarray(plan.pose.position) + rise, plan.pose.rotation)

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        self._wrench = np.zeros(6)
        self._rotation = np.zeros((3, 3))
        self._samples = 0
        self._traj = None
        if ctx.mode is ControlMode.POSE and ctx.reference is not None:
            ref = ctx.reference
            pose = Pose(np.asarray(ref.position), np.asarray(ref.rotation))
            up = Pose(pose.position + np.array([0.0, 0.0, self.params.rise]), pose.rotation)
            self._traj = Trajectory.between(pose, up, self.params.duration)

    def update(self, ctx: RunContext) -> StepStatus:
        if ctx.payload is None:
            return self.fail("no payload is hooked")
        if self._traj is None or ctx.pose_controller is None:
            return self.fail("identify_payload needs the pose controller holding a pose")
        s = self.elapsed(ctx) / self.params.duration
        ctx.set_pose_reference(self._traj.sample(min(s, 1.0)), self.spec.name)
        c = ctx.pose_controller
        if 0.25 <= s <= 0.75 and c.output.tension_final is not None and ctx.state is not None:
            # what the winches hold: the final tensions less the friction they overcome
            # (the drum damping and inertia terms are real pulls on the wires)
            speeds = np.asarray(ctx.state.wire_speeds)[list(c.layout.winches)]
            held = c.output.tension_final + c.compensator.friction_at(speeds)
            self._wrench += c.wire_matrix @ held
            self._rotation += matrix_from_quat_xyzw(ctx.state.quat_xyzw)
            self._samples += 1
        if s < 1.0:
            return StepStatus.RUNNING
        return self._finish(ctx)

    def _finish(self, ctx: RunContext) -> StepStatus:
        if self._samples == 0:
            return self.fail("no controller output to average")
        u, _, vt = np.linalg.svd(self._rotation / self._samples)
        rotation = u @ vt  # the mean attitude, back on SO(3)
        payload = ctx.mission.environment.payload(ctx.payload)
        robot = ctx.robot
        est = estimate_payload(
            self._wrench / self._samples,
            rotation,
            robot.mass,
            robot.com_in_body,
            ctx.pose_controller.body.gravity,
            payload.hook_offset_in_body,
        )
        error = abs(est.mass - payload.mass) / payload.mass
        if error > self.params.max_error:
            return self.fail(
                f"{payload.name} weighs {est.mass:.3f} kg on the rise, not {payload.mass:.3f} kg "
                f"(off by {error:.0%} > max_error {self.params.max_error:.0%}): "
                "another load, a snagged hook, or none"
            )
        ctx.set_payload_identified(est.mass, est.com_in_body)
        ctx.pose_controller.reset()  # the model now holds what the integral held
        c = est.com_in_body
        where = f"CoM ({c[0]:+.4f}, {c[1]:+.4f}, {c[2]:+.4f}) m in body" + (
            "" if est.com_estimated else " (nominal: too light to place)"
        )
        return self.succeed(
            f"{payload.name}: {est.mass:.3f} kg (nominal {payload.mass:.3f}), {where}; "
            f"horizontal force {est.horizontal_force:.2f} N"
        )
