"""``move``: a cubic spline pose move (paper Sec. III-A) under the pose controller."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cubix_mission.mission.context import ControlMode, RunContext
from cubix_mission.mission.model import PoseSpec
from cubix_mission.mission.steps.base import Step, StepFailure, StepParams, StepStatus
from cubix_mission.mission.steps.checks import no_pose_controller, winding_speed_problem
from cubix_mission.mission.steps.parsing import ParseContext, all_set, pose, pose_of
from cubix_mission.preflight_path import check_path
from cubix_mission.spatial import log_so3, matrix_from_rpy
from cubix_mission.trajectory import Pose, Trajectory
from cubix_mission.yamlio import Reader

__all__ = ["MoveStep", "continuing_pose", "pose_from_spec"]


def pose_from_spec(spec: PoseSpec) -> Pose:
    return Pose(np.asarray(spec.position, float), matrix_from_rpy(spec.rpy))


@dataclass(frozen=True)
class MoveParams(StepParams):
    """Attributes:
    to: the target pose.
    duration: spline duration [s].
    via: poses passed through on the way.
    settle: time after the spline before the pose is checked [s].
    tolerance: position tolerance [m].
    tolerance_angle: orientation tolerance [rad] (``tolerance_deg`` in YAML).
    """

    to: PoseSpec
    duration: float
    via: tuple[PoseSpec, ...]
    settle: float
    tolerance: float
    tolerance_angle: float

    @classmethod
    def parse(cls, p: Reader, ctx: ParseContext) -> MoveParams | None:
        to = pose(p, "to")
        duration = p.number("duration", lo=0.0, lo_open=True, hi=3600.0, unit="s")
        vias = []
        for vpath, vdata in p.items("via", required=False):
            via = pose_of(p.sub(vpath, vdata))
            if via is None:
                return None
            vias.append(via)
        settle = p.number("settle", 0.5, lo=0.0, hi=600.0, unit="s")
        tol = p.number("tolerance", 0.02, lo=0.0, lo_open=True, hi=10.0, unit="m")
        tol_deg = p.number("tolerance_deg", 3.0, lo=0.0, lo_open=True, hi=180.0, unit="deg")
        if not all_set(to, duration, settle, tol, tol_deg):
            return None
        return cls(to, duration, tuple(vias), settle, tol, float(np.radians(tol_deg)))


def continuing_pose(ctx: RunContext) -> Pose:
    """Where a new pose path starts: the previous reference's end under pose control
    (no jump in the reference), else the body's estimated pose."""
    if ctx.mode is ControlMode.POSE and ctx.reference is not None:
        return Pose(np.asarray(ctx.reference.position), np.asarray(ctx.reference.rotation))
    s = ctx.state
    return Pose(s.position_in_world.copy(), s.rotation)


class MoveStep(Step):
    """Cubic spline (paper Sec. III-A) from the current pose to ``to`` in ``duration``,
    through optional via poses; refused before it starts if a wire would exceed
    the winding speed limit."""

    kind = "move"
    Params = MoveParams
    params: MoveParams
    drives_body = True

    @classmethod
    def timeout_for(cls, params: MoveParams) -> float:
        return params.duration + params.settle + 10.0

    def least_duration(self) -> float:
        return self.params.duration + self.params.settle

    def preflight(self, plan, verdict) -> None:
        """The spline from the plan's pose: winding speed, then the sampled path
        (:func:`~cubix_mission.preflight_path.check_path`)."""
        p = self.params
        problem = no_pose_controller(plan.attached)
        if problem:
            verdict.fail(problem)
            return
        poses = [pose_from_spec(x) for x in p.via] + [pose_from_spec(p.to)]
        if plan.pose is not None:
            poses.insert(0, plan.pose)
        else:
            verdict.notes.append(
                "starts where direct tension control left the robot: checked from its first "
                "via pose"
            )
        plan.pose = poses[-1]
        layout = plan.layout()
        if len(poses) == 1:
            traj = Trajectory.between(poses[0], poses[0], 1e-3)
        else:
            traj = Trajectory.through(poses, p.duration)
            problem = winding_speed_problem(traj, layout, plan.robot, p.duration)
            if problem:
                verdict.fail(problem)
        check_path(plan, traj, layout, verdict, plan.samples)

    def setup(self, ctx: RunContext) -> None:
        problem = no_pose_controller(ctx.attached)
        if problem:
            raise StepFailure(problem)

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        p = self.params
        here = continuing_pose(ctx)
        poses = [here, *(pose_from_spec(v) for v in p.via), pose_from_spec(p.to)]
        t0 = ctx.clock.now()
        self.trajectory = Trajectory.through(poses, p.duration, start_time=t0, stop_at_vias=False)
        problem = winding_speed_problem(self.trajectory, ctx.layout, ctx.robot, p.duration)
        if problem:
            raise StepFailure(problem)
        self.end_time = t0 + self.trajectory.duration
        if ctx.pose_controller is not None:
            # A new move starts from a fresh integral: contact (setting a payload down)
            # may have wound it up, and the model carries the known loads.
            ctx.pose_controller.reset()
        ctx.set_pose_reference(self.trajectory.sample(t0), self.spec.name, self.trajectory)

    def shift_time(self, dt: float) -> None:
        super().shift_time(dt)
        self.trajectory = self.trajectory.with_start_time(self.trajectory.start_time + dt)
        self.end_time += dt

    def update(self, ctx: RunContext) -> StepStatus:
        now = ctx.clock.now()
        ref = self.trajectory.sample(now)
        ctx.set_pose_reference(ref, self.spec.name, self.trajectory)
        p = self.params
        if now < self.end_time + p.settle:
            return StepStatus.RUNNING
        s = ctx.state
        err = float(np.linalg.norm(ref.position - s.position_in_world))
        ang = float(np.linalg.norm(log_so3(ref.rotation @ s.rotation.T)))
        if err <= p.tolerance and ang <= p.tolerance_angle:
            return self.succeed(f"reached within {err * 1000:.1f} mm, {np.degrees(ang):.2f} deg")
        if now > self.end_time + p.settle + 2.0:
            return self.fail(
                f"target not reached: {err * 1000:.1f} mm (tolerance "
                f"{p.tolerance * 1000:.0f} mm), {np.degrees(ang):.2f} deg"
            )
        return StepStatus.RUNNING
