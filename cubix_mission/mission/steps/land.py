"""``land``: a drone lands where it is."""

from __future__ import annotations

from cubix_mission.mission.context import RunContext
from cubix_mission.mission.steps.base import StepStatus
from cubix_mission.mission.steps.drone_step import DroneStep

__all__ = ["LandStep"]


class LandStep(DroneStep):
    """Land where the drone is; succeeds on the ground and disarmed."""

    kind = "land"
    default_timeout = 30.0

    def pause_refusal(self) -> str | None:
        return f"step {self.spec.name}: a drone's landing cannot be paused"

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        rt = self.runtime(ctx)
        rt.pilot.fly(None)
        rt.link.land()

    def update(self, ctx: RunContext) -> StepStatus:
        rt = self.runtime(ctx)
        lost = self.link_lost(ctx, rt)
        if lost:
            return self.fail(lost)
        rec = rt.last
        if rec is not None and not rec.state.flying and not rec.state.armed:
            return self.succeed(f"{rt.name} landed")
        return StepStatus.RUNNING
