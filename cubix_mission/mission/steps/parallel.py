"""``parallel``: run child steps together, each under its own run policy."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from cubix_mission.mission.context import RunContext
from cubix_mission.mission.model import OnFailure, StepSpec
from cubix_mission.mission.steps.base import Step, StepFailure, StepParams, StepStatus
from cubix_mission.mission.steps.parsing import ParseContext
from cubix_mission.mission.steps.policy import attempts_of, timeout_message
from cubix_mission.mission.steps.registry import build_step, default_registry
from cubix_mission.yamlio import Reader

__all__ = ["ParallelStep"]


@dataclass(frozen=True)
class ParallelParams(StepParams):
    """``steps``: the child steps (at least one)."""

    steps: tuple[StepSpec, ...]

    @classmethod
    def parse(cls, p: Reader, ctx: ParseContext) -> ParallelParams | None:
        children = ctx.parse_steps(p, "steps")
        return cls(tuple(children)) if children else None


class ParallelStep(Step):
    """Run child steps together; succeeds when all do (or failed with ``on_failure:
    continue``), fails when one fails for good.

    Each child keeps its own run policy, as a top-level step does: its ``timeout``
    (from its own start), ``on_failure: retry`` (the child is set up and started
    again, a ``retrying`` event is logged, the others go on) and ``continue`` (the
    group goes on without it). The policy applies to a failure in the child's
    ``setup`` or ``start`` as well as to one while it runs.

    ``on_child(spec, status, message, parent_spec, depth, attempt)``, when set (by the
    executor), is told each child's start and end (succeeded, failed, retrying, or
    aborted when the group ends first), so the log and the terminal show the nested
    steps.
    """

    kind = "parallel"
    Params = ParallelParams
    params: ParallelParams

    def __init__(self, spec: StepSpec) -> None:
        super().__init__(spec)
        self.children = [build_step(c) for c in spec.children]
        self.on_child: Callable[..., None] | None = None
        self.depth = 0
        self._status: dict[str, StepStatus] = {}
        self._attempts: dict[str, int] = {}
        self._running: set[int] = set()

    @classmethod
    def timeout_for(cls, params: ParallelParams) -> float:
        return max(c.timeout for c in params.steps) + 1.0

    @classmethod
    def children_of(cls, params: ParallelParams) -> tuple[StepSpec, ...]:
        return params.steps

    # -- preflight ---------------------------------------------------------------------
    def least_duration(self) -> float:
        return max((c.least_duration() for c in self.children), default=0.0)

    def preflight(self, plan, verdict) -> None:
        """At most one child drives the body; each child checked in order; each
        child against the ones before it (:meth:`Step.preflight_alongside`)."""
        driving = [c.spec.name for c in self.children if c.drives_body]
        if len(driving) > 1:
            kinds = default_registry().driving_kinds()
            verdict.fail(
                f"{', '.join(driving)} would drive the body at the same time (a parallel "
                f"group may hold at most one of {', '.join(kinds)})"
            )
        for child in self.spec.children:
            plan.check(child)
        for i, child in enumerate(self.children):
            child.preflight_alongside(plan, self.children[:i], verdict)

    # -- the run -----------------------------------------------------------------------
    def _event(self, child: Step, status: str, message: str = "") -> None:
        if self.on_child is not None:
            attempt = self._attempts.get(child.spec.name, 1)
            self.on_child(child.spec, status, message, self.spec, self.depth + 1, attempt)

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        self._status, self._attempts, self._running = {}, {}, set()
        for i in range(len(self.children)):
            if self._begin_child(ctx, i) is not None:
                self._abort_running(ctx, f"group ended: {self.message}")
                raise StepFailure(self.message)

    def _begin_child(self, ctx: RunContext, i: int) -> StepStatus | None:
        """Set up and start child ``i``; a failure goes to its policy (a status ends
        the group)."""
        child = self.children[i]
        if isinstance(child, ParallelStep):
            child.on_child, child.depth = self.on_child, self.depth + 1
        self._event(child, "started")
        try:
            child.setup(ctx)
            child.start(ctx)
        except StepFailure as e:
            child.message = str(e)
            return self._child_failed(ctx, i)
        self._running.add(i)
        return None

    def _child_failed(self, ctx: RunContext, i: int) -> StepStatus | None:
        """Apply child ``i``'s policy to its failure; a status ends the group."""
        child = self.children[i]
        spec = child.spec
        if i in self._running:
            self._running.discard(i)
            child.stop(ctx, StepStatus.FAILED)
        self._event(child, "failed", child.message)
        attempt = self._attempts.get(spec.name, 1)
        if attempt < attempts_of(spec):
            self._event(child, "retrying", child.message)
            self._attempts[spec.name] = attempt + 1
            self.children[i] = build_step(spec)
            return self._begin_child(ctx, i)
        self._status[spec.name] = StepStatus.FAILED
        if spec.on_failure is OnFailure.CONTINUE:
            return None
        return self.fail(f"{spec.name}: {child.message}")

    def shift_time(self, dt: float) -> None:
        super().shift_time(dt)
        for i in self._running:
            self.children[i].shift_time(dt)

    def pause_refusal(self) -> str | None:
        for i in sorted(self._running):
            why = self.children[i].pause_refusal()
            if why is not None:
                return why
        return None

    def pause(self, ctx: RunContext) -> None:
        for i in sorted(self._running):
            self.children[i].pause(ctx)

    def resume(self, ctx: RunContext, dt: float) -> None:
        Step.shift_time(self, dt)  # the group's own anchors; each child shifts its own
        for i in sorted(self._running):
            self.children[i].resume(ctx, dt)

    def update(self, ctx: RunContext) -> StepStatus:
        now = ctx.clock.now()
        for i, c in enumerate(self.children):
            if c.spec.name in self._status or i not in self._running:
                continue
            st = c.update(ctx)
            if st is StepStatus.RUNNING and now - c.t_start > c.spec.timeout:
                c.message = timeout_message(c.spec)
                ctx.fault("step_timeout", c.spec.name, c.message)
                st = StepStatus.FAILED
            if st is StepStatus.FAILED:
                ended = self._child_failed(ctx, i)
                if ended is not None:
                    return ended
            elif st is StepStatus.SUCCEEDED:
                self._status[c.spec.name] = st
                self._running.discard(i)
                c.stop(ctx, st)
                self._event(c, "succeeded", c.message)
        if len(self._status) == len(self.children):
            failed = [n for n, st in self._status.items() if st is StepStatus.FAILED]
            if failed:
                return self.succeed(f"failed and allowed to continue: {', '.join(failed)}")
            return self.succeed()
        return StepStatus.RUNNING

    def stop(self, ctx: RunContext, status: StepStatus) -> None:
        self._abort_running(ctx, f"group ended: {self.message or 'stopped'}")

    def _abort_running(self, ctx: RunContext, message: str) -> None:
        for i, c in enumerate(self.children):
            if i in self._running:
                self._running.discard(i)
                c.stop(ctx, StepStatus.FAILED)
                self._event(c, "aborted", message)
