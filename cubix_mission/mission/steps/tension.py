"""``tension``: direct tension targets, ramped and held, then what the body did."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cubix_mission.dynamics import GRAVITY
from cubix_mission.mission.context import RunContext, TensionRamp
from cubix_mission.mission.limits import WORLD_EXTENT
from cubix_mission.mission.steps.base import Step, StepFailure, StepParams, StepStatus
from cubix_mission.mission.steps.checks import tension_problems, unattached_wires
from cubix_mission.mission.steps.parsing import ParseContext, all_set
from cubix_mission.yamlio import Reader

__all__ = ["TensionStep", "Expect"]


@dataclass(frozen=True)
class Expect:
    """What the body must have done by the end of ramp + hold: lifted off (or stayed
    down), and/or be within ``tolerance`` [m] of ``position`` [m, world]."""

    lift_off: bool | None = None
    position: np.ndarray | None = None
    tolerance: float | None = None

    @classmethod
    def parse(cls, p: Reader) -> Expect | None:
        e = p.section("expect", required=False)
        if e is None:
            return cls()
        lift_off = e.boolean("lift_off", None)
        position = e.vector("position", 3, None, unit="m", limit=WORLD_EXTENT)
        tolerance = e.number("tolerance", 0.05, lo=0.0, lo_open=True, hi=10.0, unit="m")
        e.finish()
        if e.has("tolerance") and position is None and e.data.get("position") is None:
            e.error("tolerance [m] needs a position [m] to compare with", "tolerance")
            return None
        if not e.data:
            e.error("expected lift_off and/or position (with tolerance)")
            return None
        if tolerance is None or (e.has("position") and position is None):
            return None
        if position is None:
            return cls(lift_off)
        return cls(lift_off, np.array(position), tolerance)


@dataclass(frozen=True)
class TensionParams(StepParams):
    """``targets``: wire -> tension [N]; ``ramp``: from the current tensions [s];
    ``hold``: after the ramp [s]; ``expect``: :class:`Expect`; or instead of
    ``targets``, ``to: {position}`` [m]: the tensions of the attached wires that hold
    the body there (static equilibrium, :mod:`cubix_mission.planning.equilibrium`)."""

    targets: dict[str, float]
    ramp: float
    hold: float
    expect: Expect
    to: np.ndarray | None = None

    @classmethod
    def parse(cls, p: Reader, ctx: ParseContext) -> TensionParams | None:
        if p.has("targets") == p.has("to"):
            p.error("give either 'targets' (wire -> tension [N]) or 'to: {position: [x, y, z]}'")
        to = _position(p)
        targets = p.raw("targets", None)
        out: dict[str, float] = {}
        if targets is not None:
            if not isinstance(targets, dict) or not targets:
                p.error(
                    f"expected a mapping of wire name -> tension [N], got {targets!r}", "targets"
                )
                targets = None
            else:
                t = p.sub((*p.path, "targets"), targets)
                for wname in targets:
                    if wname not in ctx.wires:
                        t.error(f"unknown wire {wname!r}; wires: {', '.join(ctx.wires)}", wname)
                        continue
                    v = t.number(wname, lo=ctx.f_min, hi=ctx.f_max, unit="N")
                    if v is not None:
                        out[wname] = v
        ramp = p.number("ramp", 2.0, lo=0.0, hi=3600.0, unit="s")
        hold = p.number("hold", 0.0, lo=0.0, hi=3600.0, unit="s")
        expect = Expect.parse(p)
        if to is not None and targets is None and all_set(ramp, hold, expect):
            return cls({}, ramp, hold, expect, np.array(to))
        if targets is None or len(out) != len(targets) or not all_set(ramp, hold, expect):
            return None
        return cls(out, ramp, hold, expect)


def _position(p: Reader):
    """``to: {position: [x, y, z]}`` [m], or None."""
    t = p.section("to", required=False)
    if t is None:
        return None
    position = t.vector("position", 3, unit="m", limit=WORLD_EXTENT)
    t.finish()
    return position


def _equilibrium(params, robot, attached, payload, f_min, f_max):
    """Targets for ``to`` (the attached wires), and the equilibrium they make."""
    from cubix_mission.planning.equilibrium import targets_for_position

    return targets_for_position(robot, attached.values(), payload, params.to, f_min, f_max)


def _weighed(ctx: RunContext):
    """The robot description with the body's mass as weighed hanging (if it was)."""
    if ctx.body_weight_hanging is None:
        return ctx.robot
    return ctx.robot.with_overrides(mass=ctx.body_weight_hanging / GRAVITY)


def _hanging_problems(robot, environment, eq):
    from cubix_mission.planning.equilibrium import hanging_problems

    return hanging_problems(robot, environment, eq)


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

    **Weighing.** A step that lifts the body (it rose at least ``LIFT_OFF_RISE``) on
    targets that all rose weighs it over the second half of its hold: the upward pull
    of the tensions the winches hold (target plus the damping term, at the measured
    pose) averaged over that window, less the body's mean vertical acceleration times
    its mass and the hooked payload's weight, is the body's weight as the winches
    hold it (``RunContext.body_weight_hanging``); the average takes out the swing of
    the hanging body (wind, the lift's overshoot), which one sample does not. It is
    not weighed when the body moved faster than ``REST_SPEED`` on average. Later
    tension steps use it instead of the description's ``mass g``: ``to:`` targets for
    the weighed body, and the response check against it. Why: direct tension is open
    loop, and a body a few % heavier than described, or winches a few % off eq. 3,
    hang the body lower by centimetres to decimetres where the wires are shallow
    (measured on the ``nominal`` plant, docs/simulator.md). Every wire has wound in,
    so each holds at its driving pull, the gain eq. 3 states (a held back-drivable
    gear would hold anywhere up to ``1/(mu mu_b)`` times it); the weighing takes up
    the body's mass error and the winches' mean efficiency error.
    """

    kind = "tension"
    Params = TensionParams
    params: TensionParams
    drives_body = True

    #: rise that counts as lifting off [m]
    LIFT_OFF_RISE = 0.03
    #: fraction of the weight the targets' upward pull must exceed before a body
    #: that does not rise is called unresponsive (the margin covers equilibria)
    RESPONSE_MARGIN = 0.05
    #: mean speed [m/s] (odometry) over the weighing window under which the body counts
    #: as hanging (quasi-static)
    REST_SPEED = 0.1

    @classmethod
    def timeout_for(cls, params: TensionParams) -> float:
        return params.ramp + params.hold + 10.0

    def least_duration(self) -> float:
        return self.params.ramp + self.params.hold

    def preflight(self, plan, verdict) -> None:
        if self.params.to is not None:
            targets, eq = _equilibrium(
                self.params, plan.robot, plan.attached, plan.payload, plan.f_min, plan.f_max
            )
            if not eq.ok:
                verdict.fail(eq.message)
            else:
                for problem in _hanging_problems(plan.robot, plan.mission.environment, eq):
                    verdict.fail(problem)
                verdict.notes.append(
                    f"to {np.round(eq.position, 3).tolist()} m: hangs at rpy "
                    f"{(np.degrees(eq.rpy).round(1) + 0.0).tolist()} deg with "
                    + ", ".join(f"{w} {f:.2f} N" for w, f in targets.items())
                )
        problem = unattached_wires(self.params.targets, plan.attached, self.kind)
        if problem:
            verdict.fail(problem)
        for problem in tension_problems(self.params.targets, plan.f_min, plan.f_max):
            verdict.fail(problem)
        plan.pose = None  # physics decides where the robot goes

    def setup(self, ctx: RunContext) -> None:
        self._targets = self.params.targets
        if self.params.to is not None:
            payload = ctx.mission.environment.payload(ctx.payload) if ctx.payload else None
            self._targets, eq = _equilibrium(
                self.params, _weighed(ctx), ctx.attached, payload, ctx.f_min, ctx.f_max
            )
            problems = [eq.message] if not eq.ok else []
            problems += _hanging_problems(ctx.robot, ctx.mission.environment, eq) if eq.ok else []
            if problems:
                raise StepFailure("; ".join(problems))
        problems = [unattached_wires(self._targets, ctx.attached, self.kind)]
        problems += tension_problems(self._targets, ctx.f_min, ctx.f_max)
        problems = [p for p in problems if p]
        if problems:
            raise StepFailure("; ".join(problems))

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        ctx.set_tension_targets({})
        p = self.params
        start = dict(ctx.tension_targets)
        self._rising = bool(self._targets) and all(
            w in start and f > start[w] for w, f in self._targets.items()
        )
        self._window: list[tuple[float, float, float]] = []  # (t, pull [N], v_z [m/s])
        self._window_speed = 0.0
        ctx.set_tension_ramps(
            {
                w: TensionRamp(self.t_start, p.ramp, start.get(w, f), f)
                for w, f in self._targets.items()
            }
        )
        self._z0 = float(ctx.state.position_in_world[2])
        self._z_max = self._z0

    def update(self, ctx: RunContext) -> StepStatus:
        p = self.params
        s = ctx.state
        self._z_max = max(self._z_max, float(s.position_in_world[2]))
        if self.elapsed(ctx) >= p.ramp + p.hold:
            return self._outcome(ctx)
        if self._rising and self.elapsed(ctx) >= p.ramp + 0.5 * p.hold:
            pull = self._upward_pull(ctx, self._held(ctx))
            self._window.append((s.t, pull, float(s.linear_velocity_in_world[2])))
            self._window_speed += float(np.linalg.norm(s.linear_velocity_in_world))
        return StepStatus.RUNNING

    def _outcome(self, ctx: RunContext) -> StepStatus:
        expect = self.params.expect
        s = ctx.state
        rise = self._z_max - self._z0
        rose = (
            f"the body rose {rise * 1000:.0f} mm (odometry, z {self._z0:.3f} m -> max "
            f"{self._z_max:.3f} m)"
        )
        if expect.lift_off is not None:
            lifted = rise >= self.LIFT_OFF_RISE
            if lifted != expect.lift_off:
                want = "lift off" if expect.lift_off else "stay down"
                return self.fail(
                    f"expected the body to {want} (rise {'>=' if expect.lift_off else '<'} "
                    f"{self.LIFT_OFF_RISE * 1000:.0f} mm), but {rose}"
                )
        if expect.position is not None:
            error = float(np.linalg.norm(s.position_in_world - expect.position))
            if error > expect.tolerance:
                at = ", ".join(f"{x:.3f}" for x in s.position_in_world)
                want = ", ".join(f"{x:.3f}" for x in expect.position)
                return self.fail(
                    f"expected the body at ({want}) m within {expect.tolerance} m, but it is "
                    f"at ({at}) m, {error * 1000:.0f} mm away (odometry)"
                )
        pull, weight = self._upward_pull(ctx), self._weight(ctx)
        if pull > weight * (1.0 + self.RESPONSE_MARGIN) and rise < self.LIFT_OFF_RISE:
            return self.fail(
                f"the body did not respond: the targets pull {pull:.1f} N up against a "
                f"weight of {weight:.1f} N (model), but {rose}: heavier than modelled, "
                f"caught, or slipping drums"
            )
        note = f"{rose}" if rise >= self.LIFT_OFF_RISE else ""
        if rise >= self.LIFT_OFF_RISE:
            body = self._weigh(ctx, weight)
            if body is not None:
                ctx.body_weight_hanging = body
                described = ctx.robot.mass * GRAVITY
                note += f"; weighed the body hanging: {body:.1f} N (described {described:.1f} N)"
        return self.succeed(note)

    def _held(self, ctx: RunContext) -> dict:
        """The tensions the winches hold [N] by the controller's model: the target plus
        the direct-tension damping times the wire speed (the friction terms are
        compensated)."""
        s, damping = ctx.state, ctx.tension_damping
        return {
            name: f + damping * float(s.wire_speeds[ctx.attached[name].winch])
            for name, f in ctx.tension_targets.items()
            if name in ctx.attached
        }

    def _weigh(self, ctx: RunContext, weight: float) -> float | None:
        """The body's weight [N] from the weighing window, or None (see the class)."""
        w = self._window
        if len(w) < 2 or self._window_speed / len(w) >= self.REST_SPEED:
            return None
        duration = w[-1][0] - w[0][0]
        if duration <= 0.0:
            return None
        pull = float(np.mean([x[1] for x in w]))
        lift = self._body_weight(ctx) / GRAVITY * (w[-1][2] - w[0][2]) / duration
        return pull - lift - (weight - self._body_weight(ctx))

    def _upward_pull(self, ctx: RunContext, tensions: dict | None = None) -> float:
        """Vertical component of the tension targets (or ``tensions``, wire -> N) along
        the wires at the measured pose [N]."""
        s = ctx.state
        up = 0.0
        for name, f in (ctx.tension_targets if tensions is None else tensions).items():
            wire = ctx.attached.get(name)
            if wire is None:
                continue
            exit_w = s.rotation @ ctx.robot.exit_points_in_body[wire.winch] + s.position_in_world
            d = np.asarray(wire.anchor_position, float) - exit_w
            n = float(np.linalg.norm(d))
            if n > 1e-9 and np.isfinite(n):
                up += f * d[2] / n
        return up

    def _body_weight(self, ctx: RunContext) -> float:
        """The body's weight [N]: as weighed hanging, else the description's."""
        if ctx.body_weight_hanging is not None:
            return ctx.body_weight_hanging
        return ctx.robot.mass * GRAVITY

    def _weight(self, ctx: RunContext) -> float:
        """Body (as weighed) and hooked payload [N]."""
        payload = 0.0
        if ctx.payload is not None:
            payload = ctx.mission.environment.payload(ctx.payload).mass * GRAVITY
        return self._body_weight(ctx) + payload
