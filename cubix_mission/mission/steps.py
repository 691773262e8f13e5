"""Mission steps: one class per step kind, with the py_trees-style lifecycle.

The executor calls ``setup`` once (checks that need the run's state), ``start``
when the step begins (and again on a retry), ``update`` every control tick
until it returns something other than ``RUNNING``, and ``stop`` when it ends
for any reason. ``update`` never blocks: it reads ``ctx.state`` and changes the
context's control mode; the executor computes and sends the command.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from cubix_mission.dynamics import GRAVITY
from cubix_mission.errors import CubixError
from cubix_mission.mission.context import ControlMode, RunContext, TensionRamp
from cubix_mission.mission.model import OnFailure, PoseSpec, StepSpec
from cubix_mission.spatial import log_so3, matrix_from_rpy
from cubix_mission.trajectory import Pose, Trajectory
from cubix_mission.wire_speed import check_wire_speeds

__all__ = ["StepStatus", "Step", "build_step", "STEP_CLASSES"]


class StepStatus(enum.Enum):
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class Step(ABC):
    """Base of all ``*Step`` classes: a spec, a message, and the lifecycle."""

    def __init__(self, spec: StepSpec) -> None:
        self.spec = spec
        self.message = ""
        self.t_start = 0.0

    def setup(self, ctx: RunContext) -> None:  # noqa: B027 - optional hook
        """Checks before the first start; raise :class:`StepFailure` to fail."""

    def start(self, ctx: RunContext) -> None:
        self.t_start = ctx.clock.now()
        self.message = ""

    @abstractmethod
    def update(self, ctx: RunContext) -> StepStatus:
        """One tick; return RUNNING until done."""

    def stop(self, ctx: RunContext) -> None:  # noqa: B027 - optional hook
        """Called once when the step ends (success, failure, timeout, abort)."""

    def elapsed(self, ctx: RunContext) -> float:
        return ctx.clock.now() - self.t_start

    def fail(self, message: str) -> StepStatus:
        self.message = message
        return StepStatus.FAILED

    def succeed(self, message: str = "") -> StepStatus:
        self.message = message
        return StepStatus.SUCCEEDED


class StepFailure(CubixError):
    """A step cannot run (raised from ``setup`` / ``start``)."""


class AttachAnchorStep(Step):
    """Tie wire ends to known anchor points (by hand on hardware, by the world in sim)."""

    def update(self, ctx: RunContext) -> StepStatus:
        if ctx.site is None:
            return self.fail("this backend has no site to attach wires (no simulator/operator)")
        for name in self.spec.params["wires"]:
            wire = ctx.mission.wire(name)
            if name in ctx.attached:
                continue
            ctx.site.attach_wire(wire.winch, wire.anchor_position, self.spec.params["slack"])
            ctx.attach(wire)
        if ctx.mode is ControlMode.TENSION:
            ctx.set_tension_targets({})  # new wires join at f_min
        return self.succeed(f"attached {', '.join(self.spec.params['wires'])}")


class TensionUpStep(Step):
    """Wind the named wires at a low tension until taut.

    Succeeds when every wire's length has stopped changing (|speed| below
    ``settle_speed`` for ``settle_time``); fails when a wire reels in more than
    ``max_reel_in`` (its anchor did not hold).
    """

    def setup(self, ctx: RunContext) -> None:
        missing = [w for w in self.spec.params["wires"] if w not in ctx.attached]
        if missing:
            raise StepFailure(f"wires not attached: {', '.join(missing)} (attach them first)")

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        p = self.spec.params
        ctx.set_tension_targets({w: p["tension"] for w in p["wires"]})
        # Wind against a wire-speed damping: the drum reaches only a few cm/s while the
        # wire is slack, so it does not snap the wire when it comes taut.
        self._saved_damping = ctx.set_tension_damping(p["damping"])
        self._winches = [ctx.mission.wire(w).winch for w in p["wires"]]
        self._l0 = ctx.state.wire_lengths[self._winches].copy()
        self._still_since: float | None = None

    def stop(self, ctx: RunContext) -> None:
        ctx.set_tension_damping(self._saved_damping)

    def update(self, ctx: RunContext) -> StepStatus:
        p = self.spec.params
        speeds = np.abs(ctx.state.wire_speeds[self._winches])
        reeled = self._l0 - ctx.state.wire_lengths[self._winches]
        if np.any(reeled > p["max_reel_in"]):
            i = int(np.argmax(reeled))
            return self.fail(
                f"wire {p['wires'][i]} reeled in {reeled[i]:.2f} m without becoming taut "
                f"(limit {p['max_reel_in']} m): its anchor did not hold"
            )
        now = ctx.clock.now()
        if np.all(speeds < p["settle_speed"]) and self.elapsed(ctx) > 0.2:
            if self._still_since is None:
                self._still_since = now
            elif now - self._still_since >= p["settle_time"]:
                ctx.taut.update(p["wires"])
                self._calibrate_deployed(ctx)
                return self.succeed(
                    f"{len(self._winches)} wires taut at {p['tension']:.0f} N; "
                    f"reeled in {', '.join(f'{x:.3f}' for x in reeled)} m"
                )
        else:
            self._still_since = None
        return StepStatus.RUNNING

    def _calibrate_deployed(self, ctx: RunContext) -> None:
        """A wire a drone wrapped round a pillar is paid out beyond its anchor (the loop):
        once taut, its encoder length minus the exit-to-anchor distance is that part."""
        s = ctx.state
        for name in self.spec.params["wires"]:
            if name in ctx.deployed and name in ctx.attached:
                wire = ctx.attached[name]
                exit_w = (
                    s.rotation @ ctx.robot.exit_points_in_body[wire.winch] + s.position_in_world
                )
                geometric = float(np.linalg.norm(wire.anchor_position - exit_w))
                ctx.length_offsets[name] = float(s.wire_lengths[wire.winch]) - geometric


def _pose_of(spec: PoseSpec) -> Pose:
    return Pose(np.asarray(spec.position, float), matrix_from_rpy(spec.rpy))


class MoveStep(Step):
    """Cubic spline (paper Sec. III-A) from the current pose to ``to`` in ``duration``,
    through optional via poses; refused before it starts if a wire would exceed
    the winding speed limit."""

    def setup(self, ctx: RunContext) -> None:
        if ctx.pose_controller is None:
            raise StepFailure("no wires attached: a move needs the pose controller")

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        p = self.spec.params
        s = ctx.state
        here = Pose(s.position_in_world.copy(), s.rotation)
        if ctx.mode is ControlMode.POSE and ctx.reference is not None:
            # continue from where the previous reference ended (no jump in the reference)
            here = Pose(np.asarray(ctx.reference.position), np.asarray(ctx.reference.rotation))
        poses = [here, *(_pose_of(v) for v in p["via"]), _pose_of(p["to"])]
        t0 = ctx.clock.now()
        self.trajectory = Trajectory.through(
            poses, p["duration"], start_time=t0, stop_at_vias=False
        )
        layout = ctx.layout
        check = check_wire_speeds(
            self.trajectory,
            layout.exit_points(ctx.robot.exit_points_in_body),
            layout.anchors_in_world,
            ctx.robot.winch.winding_speed,
        )
        if not check.feasible:
            wire = layout.names[check.worst_wire]
            raise StepFailure(
                f"move needs {check.peak_speed * 1000:.0f} mm/s on wire {wire}, above the "
                f"winding speed limit {ctx.robot.winch.winding_speed * 1000:.0f} mm/s; "
                f"shortest feasible duration {check.shortest_feasible_duration:.2f} s "
                f"(asked {p['duration']:.2f} s)"
            )
        self.end_time = t0 + self.trajectory.duration
        if ctx.pose_controller is not None:
            # A new move starts from a fresh integral: contact (setting a payload down)
            # may have wound it up, and the model carries the known loads.
            ctx.pose_controller.reset()
        ctx.set_pose_reference(self.trajectory.sample(t0), self.spec.name, self.trajectory)

    def update(self, ctx: RunContext) -> StepStatus:
        now = ctx.clock.now()
        ref = self.trajectory.sample(now)
        ctx.set_pose_reference(ref, self.spec.name, self.trajectory)
        p = self.spec.params
        if now < self.end_time + p["settle"]:
            return StepStatus.RUNNING
        s = ctx.state
        err = float(np.linalg.norm(ref.position - s.position_in_world))
        ang = float(np.linalg.norm(log_so3(ref.rotation @ s.rotation.T)))
        if err <= p["tolerance"] and ang <= p["tolerance_angle"]:
            return self.succeed(f"reached within {err * 1000:.1f} mm, {np.degrees(ang):.2f} deg")
        if now > self.end_time + p["settle"] + 2.0:
            return self.fail(
                f"target not reached: {err * 1000:.1f} mm (tolerance "
                f"{p['tolerance'] * 1000:.0f} mm), {np.degrees(ang):.2f} deg"
            )
        return StepStatus.RUNNING


class TensionStep(Step):
    """Ramp direct tension targets linearly over ``ramp`` seconds, then hold (the ramp
    is evaluated at every control tick, :class:`~cubix_mission.mission.context.TensionRamp`),
    then check what the body did.

    At the end of ramp + hold the step fails, with what was measured (odometry):

    - by default, when the body did not respond at all: the targets pull up by more
      than the model's weight (body + hooked payload) times ``1 + RESPONSE_MARGIN``,
      evaluated along the wires at the measured pose, but the body rose less than
      ``LIFT_OFF_RISE`` during the step (a heavier body than modelled, a snagged
      body, slipping drums);
    - with ``expect: {lift_off: true}`` unless the body rose at least
      ``LIFT_OFF_RISE`` (``false``: unless it stayed within it);
    - with ``expect: {position: [x, y, z], tolerance: m}`` unless the body is within
      ``tolerance`` of ``position``.
    """

    #: rise that counts as lifting off [m]
    LIFT_OFF_RISE = 0.03
    #: fraction of the weight the targets' upward pull must exceed before a body
    #: that does not rise is called unresponsive (the margin covers equilibria)
    RESPONSE_MARGIN = 0.05

    def setup(self, ctx: RunContext) -> None:
        missing = [w for w in self.spec.params["targets"] if w not in ctx.attached]
        if missing:
            raise StepFailure(f"wires not attached: {', '.join(missing)}")

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        ctx.set_tension_targets({})
        p = self.spec.params
        start = dict(ctx.tension_targets)
        ctx.set_tension_ramps(
            {
                w: TensionRamp(self.t_start, p["ramp"], start.get(w, f), f)
                for w, f in p["targets"].items()
            }
        )
        self._z0 = float(ctx.state.position_in_world[2])
        self._z_max = self._z0

    def update(self, ctx: RunContext) -> StepStatus:
        p = self.spec.params
        self._z_max = max(self._z_max, float(ctx.state.position_in_world[2]))
        if self.elapsed(ctx) >= p["ramp"] + p["hold"]:
            return self._outcome(ctx)
        return StepStatus.RUNNING

    def _outcome(self, ctx: RunContext) -> StepStatus:
        expect = self.spec.params.get("expect") or {}
        s = ctx.state
        rise = self._z_max - self._z0
        rose = (
            f"the body rose {rise * 1000:.0f} mm (odometry, z {self._z0:.3f} m -> max "
            f"{self._z_max:.3f} m)"
        )
        if "lift_off" in expect:
            lifted = rise >= self.LIFT_OFF_RISE
            if lifted != expect["lift_off"]:
                want = "lift off" if expect["lift_off"] else "stay down"
                return self.fail(
                    f"expected the body to {want} (rise {'>=' if expect['lift_off'] else '<'} "
                    f"{self.LIFT_OFF_RISE * 1000:.0f} mm), but {rose}"
                )
        if "position" in expect:
            error = float(np.linalg.norm(s.position_in_world - expect["position"]))
            if error > expect["tolerance"]:
                at = ", ".join(f"{x:.3f}" for x in s.position_in_world)
                want = ", ".join(f"{x:.3f}" for x in expect["position"])
                return self.fail(
                    f"expected the body at ({want}) m within {expect['tolerance']} m, but it is "
                    f"at ({at}) m, {error * 1000:.0f} mm away (odometry)"
                )
        pull, weight = self._upward_pull(ctx), self._weight(ctx)
        if pull > weight * (1.0 + self.RESPONSE_MARGIN) and rise < self.LIFT_OFF_RISE:
            return self.fail(
                f"the body did not respond: the targets pull {pull:.1f} N up against a "
                f"weight of {weight:.1f} N (model), but {rose}: heavier than modelled, "
                f"caught, or slipping drums"
            )
        return self.succeed(f"{rose}" if rise >= self.LIFT_OFF_RISE else "")

    def _upward_pull(self, ctx: RunContext) -> float:
        """Vertical component of the tension targets along the wires at the measured
        pose [N]."""
        s = ctx.state
        up = 0.0
        for name, f in ctx.tension_targets.items():
            wire = ctx.attached.get(name)
            if wire is None:
                continue
            exit_w = s.rotation @ ctx.robot.exit_points_in_body[wire.winch] + s.position_in_world
            d = np.asarray(wire.anchor_position, float) - exit_w
            n = float(np.linalg.norm(d))
            if n > 1e-9 and np.isfinite(n):
                up += f * d[2] / n
        return up

    def _weight(self, ctx: RunContext) -> float:
        mass = ctx.robot.mass
        if ctx.payload is not None:
            mass += ctx.mission.environment.payload(ctx.payload).mass
        return mass * GRAVITY


class HoldStep(Step):
    """Keep the current control mode (pose reference or tensions) for ``duration``."""

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        if ctx.mode is ControlMode.POSE and ctx.reference is not None:
            ref = ctx.reference
            self._pose = Pose(np.asarray(ref.position), np.asarray(ref.rotation))
            self._traj = Trajectory.between(self._pose, self._pose, 1e-3)
        else:
            self._traj = None

    def update(self, ctx: RunContext) -> StepStatus:
        if self._traj is not None:
            ctx.set_pose_reference(self._traj.sample(1.0), self.spec.name)
        if self.elapsed(ctx) >= self.spec.params["duration"]:
            return self.succeed()
        return StepStatus.RUNNING


class AttachPayloadStep(Step):
    """Hook a payload under the body; the controller's model gains its mass."""

    def update(self, ctx: RunContext) -> StepStatus:
        p = self.spec.params
        if ctx.site is None:
            return self.fail("this backend cannot hook payloads")
        try:
            ctx.site.attach_payload(p["payload"], p["max_distance"])
        except (CubixError, ValueError, RuntimeError) as e:
            return self.fail(f"cannot hook {p['payload']}: {e}")
        ctx.set_payload(p["payload"])
        return self.succeed(f"hooked {p['payload']}")


class ReleasePayloadStep(Step):
    def update(self, ctx: RunContext) -> StepStatus:
        if ctx.payload is None or ctx.site is None:
            return self.fail("no payload is hooked")
        name = ctx.site.release_payload()
        ctx.set_payload(None)
        return self.succeed(f"released {name}")


class ParallelStep(Step):
    """Run child steps together; succeeds when all do (or failed with ``on_failure:
    continue``), fails when one fails for good.

    Each child keeps its own run policy, as a top-level step does: its ``timeout``
    (from its own start), ``on_failure: retry`` (the child starts again, a
    ``retrying`` event is logged, the others go on) and ``continue`` (the group
    goes on without it).

    ``on_child(spec, status, message, parent_spec, depth, attempt)``, when set (by the
    executor), is told each child's start and end (succeeded, failed, retrying, or
    aborted when the group ends first), so the log and the terminal show the nested
    steps.
    """

    def __init__(self, spec: StepSpec) -> None:
        super().__init__(spec)
        self.children = [build_step(c) for c in spec.children]
        self.on_child: Callable[..., None] | None = None
        self.depth = 0

    def _event(self, child: Step, status: str, message: str = "") -> None:
        if self.on_child is not None:
            attempt = self._attempts.get(child.spec.name, 1)
            self.on_child(child.spec, status, message, self.spec, self.depth + 1, attempt)

    def setup(self, ctx: RunContext) -> None:
        for c in self.children:
            c.setup(ctx)

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        self._status = {}
        self._attempts: dict[str, int] = {}
        started = []
        for c in self.children:
            try:
                self._start_child(ctx, c)
            except StepFailure as e:
                self._event(c, "failed", str(e))
                for s in started:
                    self._event(s, "aborted", f"group ended: {c.spec.name} failed")
                raise
            started.append(c)

    def _start_child(self, ctx: RunContext, child: Step) -> None:
        if isinstance(child, ParallelStep):
            child.on_child, child.depth = self.on_child, self.depth + 1
        self._event(child, "started")
        child.start(ctx)

    def _child_failed(self, ctx: RunContext, i: int, child: Step) -> StepStatus | None:
        """Apply the child's policy to its failure; a status ends the group."""
        spec = child.spec
        name = spec.name
        child.stop(ctx)
        self._event(child, "failed", child.message)
        attempt = self._attempts.get(name, 1)
        if spec.on_failure is OnFailure.RETRY and attempt <= spec.retries:
            self._event(child, "retrying", child.message)
            self._attempts[name] = attempt + 1
            fresh = build_step(spec)
            self.children[i] = fresh
            try:
                fresh.setup(ctx)
                self._start_child(ctx, fresh)
            except StepFailure as e:
                fresh.message = str(e)
                return self._child_failed(ctx, i, fresh)
            return None
        self._status[name] = StepStatus.FAILED
        if spec.on_failure is OnFailure.CONTINUE:
            return None
        return self.fail(f"{name}: {child.message}")

    def update(self, ctx: RunContext) -> StepStatus:
        now = ctx.clock.now()
        for i, c in enumerate(self.children):
            if c.spec.name in self._status:
                continue
            st = c.update(ctx)
            if st is StepStatus.RUNNING and now - c.t_start > c.spec.timeout:
                c.message = f"timed out after {c.spec.timeout:.1f} s"
                ctx.fault("step_timeout", c.spec.name, c.message)
                st = StepStatus.FAILED
            if st is StepStatus.FAILED:
                ended = self._child_failed(ctx, i, c)
                if ended is not None:
                    return ended
            elif st is StepStatus.SUCCEEDED:
                self._status[c.spec.name] = st
                c.stop(ctx)
                self._event(c, "succeeded", c.message)
        if len(self._status) == len(self.children):
            failed = [n for n, st in self._status.items() if st is StepStatus.FAILED]
            if failed:
                return self.succeed(f"failed and allowed to continue: {', '.join(failed)}")
            return self.succeed()
        return StepStatus.RUNNING

    def stop(self, ctx: RunContext) -> None:
        for c in self.children:
            if c.spec.name not in self._status:
                c.stop(ctx)
                self._event(c, "aborted", f"group ended: {self.message or 'stopped'}")


STEP_CLASSES: dict[str, type[Step]] = {
    "attach_anchor": AttachAnchorStep,
    "tension_up": TensionUpStep,
    "move": MoveStep,
    "tension": TensionStep,
    "hold": HoldStep,
    "attach_payload": AttachPayloadStep,
    "release_payload": ReleasePayloadStep,
    "parallel": ParallelStep,
}


def build_step(spec: StepSpec) -> Step:
    return STEP_CLASSES[spec.kind](spec)
