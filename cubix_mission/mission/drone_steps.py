"""Mission steps that fly the flying anchors: takeoff, land, deploy_anchor, release_anchor.

The anchoring cycle (``docs/flying-anchors.md``): the wire's end is clipped to
its drone before the run (``drones[].carries``), and while it is not anchored
its winch pays out at a low back-tension (``control.payout_tension``).

- ``deploy_anchor``: the drone takes off if it is not flying, approaches the
  pillar (on odometry until it sees a tag), wraps the wire at least ``turns``
  full turns plus ``crossing_deg`` round it at ``height`` with ``clearance``, and
  departs along the wire. It succeeds when the path is flown: the wire joins
  the controller's layout with its anchor at the corner the wire first touches
  (computed from the pillar in the tag map and the robot's exit point). Whether
  the anchor *holds* is for ``tension_up`` to find out (it fails when the wire
  reels in more than ``max_reel_in``: the loop slipped).
- ``release_anchor``: the wire leaves the layout and its winch pays out, so the
  wire goes slack and the anchor drops out of the knot; after ``slack_time`` the
  drone flies the loop backwards, unwinding it.
- ``takeoff`` / ``land``: as the link does them.

A drone step's ``update`` only watches: the executor runs every drone's pilot at
its command rate (:class:`cubix_mission.mission.drones.DroneRuntime`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from cubix_mission.mission.context import RunContext
from cubix_mission.mission.steps import STEP_CLASSES, Step, StepFailure, StepStatus
from drone.estimator import TagMap
from drone.guidance import FlightPhase, WrapFlight

__all__ = ["TakeoffStep", "LandStep", "DeployAnchorStep", "ReleaseAnchorStep", "DRONE_STEPS"]

#: a drone link silent this long fails the step that flies it [s]
LINK_TIMEOUT = 2.0


class _DroneStep(Step):
    """Shared: find the drone's runtime, watch its link."""

    def runtime(self, ctx: RunContext):
        name = self.spec.params["drone"]
        rt = ctx.drones.get(name)
        if rt is None:
            raise StepFailure(f"drone {name} has no link in this run")
        return rt

    def setup(self, ctx: RunContext) -> None:
        crash = self.runtime(ctx).crash_fault(ctx)
        if crash:
            raise StepFailure(crash)

    def link_lost(self, ctx: RunContext, rt) -> str | None:
        """Why the drone is gone: crashed (at once), or its link silent for
        ``LINK_TIMEOUT``; None while it is there."""
        crash = rt.crash_fault(ctx)
        if crash:
            return crash
        rec = rt.last
        if rec is None or rec.state.ok:
            self._silent_since = None
            return None
        now = ctx.clock.now()
        self._silent_since = getattr(self, "_silent_since", None) or now
        if now - self._silent_since > LINK_TIMEOUT:
            silent = now - self._silent_since
            return f"drone {rt.name}: link lost for {silent:.1f} s ({rec.state.message})"
        return None


class TakeoffStep(_DroneStep):
    """Take off to the link's hover height."""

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


class LandStep(_DroneStep):
    """Land where the drone is."""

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


def _tag_map(ctx: RunContext, pillar: str) -> TagMap:
    return TagMap.from_pillar(next(p for p in ctx.mission.environment.pillars if p.name == pillar))


def _exit_point(ctx: RunContext, winch: int) -> np.ndarray:
    s = ctx.state
    return s.rotation @ ctx.robot.exit_points_in_body[winch] + s.position_in_world


class DeployAnchorStep(_DroneStep):
    """Wrap the drone's wire round a pillar (module docstring)."""

    def setup(self, ctx: RunContext) -> None:
        super().setup(ctx)
        wire = self.spec.params["wire"]
        if wire in ctx.attached:
            raise StepFailure(f"wire {wire} is anchored already (release it first)")

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        p = self.spec.params
        rt = self.runtime(ctx)
        wire = ctx.mission.wire(p["wire"])
        tag_map = _tag_map(ctx, p["pillar"])
        estimator = rt.pilot.estimator_for(tag_map)
        robot_xy = tag_map.pillar_from_world(_exit_point(ctx, wire.winch))[:2]
        guidance = replace(rt.spec.guidance, departure=p["departure"])
        self.target = 2.0 * math.pi * p["turns"] + p["crossing"]
        self.flight = WrapFlight(
            estimator,
            guidance,
            height=p["height"],
            clearance=p["clearance"],
            robot_xy=robot_xy,
            direction=p["direction"],
            winding=self.target,
        )
        self.tag_map = tag_map
        rt.owner = self.spec.name
        rt.pilot.fly(self.flight)
        rec = rt.last
        if rec is None or not rec.state.flying:
            rt.link.takeoff()

    def update(self, ctx: RunContext) -> StepStatus:
        rt = self.runtime(ctx)
        lost = self.link_lost(ctx, rt)
        if lost:
            return self.fail(lost)
        f = self.flight
        if f.phase is FlightPhase.FAILED:
            return self.fail(f"{rt.name}: {f.message}")
        if f.phase is not FlightPhase.DONE:
            return StepStatus.RUNNING
        p = self.spec.params
        plan = f.plan
        corner = self.tag_map.world_from_pillar([*plan.first_contact, 0.0])
        anchor = np.array([corner[0], corner[1], p["height"]])
        wire = replace(ctx.mission.wire(p["wire"]), anchor_position=anchor)
        ctx.attach(wire)
        ctx.deployed[wire.name] = plan
        return self.succeed(
            f"{rt.name} wrapped {wire.name} round {p['pillar']}: predicted winding "
            f"{math.degrees(plan.predicted_winding):.0f} deg (target "
            f"{math.degrees(self.target):.0f}); anchor at "
            f"[{anchor[0]:.3f}, {anchor[1]:.3f}, {anchor[2]:.3f}] m"
        )

    def stop(self, ctx: RunContext) -> None:
        rt = ctx.drones.get(self.spec.params["drone"])
        if rt is not None:
            rt.pilot.fly(None)  # hover where it is (tethered by its wire)
            rt.owner = None


class ReleaseAnchorStep(_DroneStep):
    """Slacken the wire so the anchor drops free, then fly the loop backwards."""

    def setup(self, ctx: RunContext) -> None:
        super().setup(ctx)
        wire = self.spec.params["wire"]
        if wire not in ctx.deployed:
            raise StepFailure(f"wire {wire} was not deployed by a drone in this run")

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        p = self.spec.params
        ctx.detach(p["wire"])  # its winch pays out: the wire goes slack
        self.flight = None
        rt = self.runtime(ctx)
        rt.owner = self.spec.name
        rt.pilot.fly(None)

    def update(self, ctx: RunContext) -> StepStatus:
        p = self.spec.params
        rt = self.runtime(ctx)
        lost = self.link_lost(ctx, rt)
        if lost:
            return self.fail(lost)
        if self.flight is None:
            if self.elapsed(ctx) < p["slack_time"]:
                return StepStatus.RUNNING
            plan = ctx.deployed[p["wire"]]
            pillar = ctx.mission.wire(p["wire"]).pillar
            estimator = rt.pilot.estimator_for(_tag_map(ctx, pillar))
            self.flight = WrapFlight(
                estimator,
                rt.spec.guidance,
                height=float(plan.path.pieces[2][1][2]),
                clearance=plan.path.curve.clearance,
                robot_xy=np.zeros(2),
                direction=-plan.direction,
                unwrap_of=plan,
            )
            rt.pilot.fly(self.flight)
        f = self.flight
        if f.phase is FlightPhase.FAILED:
            return self.fail(f"{rt.name}: {f.message}")
        if f.phase is FlightPhase.DONE:
            ctx.deployed.pop(p["wire"], None)
            pillar = ctx.mission.wire(p["wire"]).pillar
            return self.succeed(f"{rt.name} unwound {p['wire']} from {pillar}")
        return StepStatus.RUNNING

    def stop(self, ctx: RunContext) -> None:
        rt = ctx.drones.get(self.spec.params["drone"])
        if rt is not None:
            rt.pilot.fly(None)
            rt.owner = None


DRONE_STEPS = {
    "takeoff": TakeoffStep,
    "land": LandStep,
    "deploy_anchor": DeployAnchorStep,
    "release_anchor": ReleaseAnchorStep,
}

STEP_CLASSES.update(DRONE_STEPS)
