"""``takeoff``: a drone takes off to its link's hover height."""

from __future__ import annotations

from cubix_mission.mission.context import RunContext
from cubix_mission.mission.steps.base import StepStatus
from cubix_mission.mission.steps.drone_step import DroneStep

__all__ = ["TakeoffStep"]


class TakeoffStep(DroneStep):
    """Take off to the link's hover height; succeeds airborne and settled."""

    kind = "takeoff"
    default_timeout = 20.0

    def pause_refusal(self) -> str | None:
        return f"step {self.spec.name}: a drone's takeoff cannot be paused"

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        rt = self.runtime(ctx)
        rt.pilot.fly(None)
        rt.link.takeoff()

    def update(self, ctx: RunContext) -> StepStatus:
        rt = self.runtime(ctx)
        lost = self.link_lost(ctx, rt)
        if lost:
            return self.fail(lost)
        rec = rt.last
        settled = rec is not None and abs(float(rec.state.velocity_in_odom[2])) < 0.05
        if settled and rec.state.flying and self.elapsed(ctx) > 1.0:
            return self.succeed(f"{rt.name} airborne at {rec.state.position_in_odom[2]:.2f} m")
        return StepStatus.RUNNING
