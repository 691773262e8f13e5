"""The base of every step kind: its status, its failure, its parameters and its lifecycle.

A step kind is one class (``cubix_mission/mission/steps/<kind>.py``, the recipe is
in ``docs/architecture.md``) that says everything about the kind:

- ``kind``: the key a mission file writes (``move``);
- ``Params``: a frozen :class:`StepParams` dataclass of typed SI fields, with a
  ``parse(reader, ctx)`` class method that reads the step's body and reports every
  problem at its file, line and field (:class:`~cubix_mission.yamlio.Reader`);
- ``timeout_for(params)``: the default ``timeout`` [s] when the file gives none;
- ``least_duration()`` and ``preflight(plan, verdict)``: what the preflight check
  (:mod:`cubix_mission.preflight`) knows and checks before anything moves;
- ``setup / start / update / stop(ctx, status)``: the py_trees lifecycle the
  executor drives. ``setup`` runs once per attempt (checks that need the run's
  state; raise :class:`StepFailure`), ``start`` when the attempt begins,
  ``update`` every mission tick until it returns something other than
  ``RUNNING``, and ``stop`` once when the attempt ends for any reason, with its
  final status. ``update`` never blocks: it reads ``ctx.state`` and changes the
  context's control mode; the executor computes and sends the command.

Run policies (``timeout``, ``on_failure``, ``retries``) are the executor's and the
``parallel`` group's, never the kind's.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar

from cubix_mission.errors import CubixError

if TYPE_CHECKING:
    from cubix_mission.mission.context import RunContext
    from cubix_mission.mission.model import StepSpec
    from cubix_mission.mission.steps.parsing import ParseContext
    from cubix_mission.preflight import PreflightPlan, StepVerdict
    from cubix_mission.yamlio import Reader

__all__ = ["StepStatus", "StepFailure", "StepParams", "Step"]


class StepStatus(enum.Enum):
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class StepFailure(CubixError):
    """A step cannot run (raised from ``setup`` / ``start``)."""


@dataclass(frozen=True)
class StepParams:
    """Base of every kind's ``Params``: typed, frozen fields read by attribute.

    ``params["name"]`` reads ``params.name`` too, for scripts written when the
    parameters were a dict (it raises ``KeyError`` for an unknown field).
    """

    @classmethod
    def parse(cls, p: Reader, ctx: ParseContext) -> StepParams | None:
        """The parameters of the step body ``p``, or None after reporting its problems
        (the schema reads the common fields and reports unknown keys afterwards)."""
        return cls()

    def __getitem__(self, key: str) -> Any:
        if key not in {f.name for f in fields(self)}:
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default: Any = None) -> Any:
        try:
            return self[key]
        except KeyError:
            return default


class Step(ABC):
    """Base of all ``*Step`` classes: a spec, a message, and the lifecycle.

    ``__init__`` stores the spec only, so a step can be built offline (preflight,
    dry runs); everything that needs the run happens in ``setup`` / ``start``.
    """

    #: the key of the kind in a mission file
    kind: ClassVar[str] = ""
    #: the kind's parameters (a frozen dataclass)
    Params: ClassVar[type[StepParams]] = StepParams
    #: ``timeout`` [s] when the file gives none (see :meth:`timeout_for`)
    default_timeout: ClassVar[float] = 10.0
    #: True when the kind drives the body (a pose reference or tension targets): two
    #: of them at once in one ``parallel`` group would fight over the winches
    drives_body: ClassVar[bool] = False

    def __init__(self, spec: StepSpec) -> None:
        self.spec = spec
        self.params = spec.params
        self.message = ""
        self.t_start = 0.0

    # -- the file ----------------------------------------------------------------------
    @classmethod
    def timeout_for(cls, params: StepParams) -> float:
        """The default ``timeout`` [s] of a step with these parameters."""
        return cls.default_timeout

    @classmethod
    def children_of(cls, params: StepParams) -> tuple[StepSpec, ...]:
        """Sub-steps (a group's); none for most kinds."""
        return ()

    # -- preflight ---------------------------------------------------------------------
    def least_duration(self) -> float:
        """The least run time the step takes by its own parameters [s]."""
        return 0.0

    def preflight(self, plan: PreflightPlan, verdict: StepVerdict) -> None:  # noqa: B027
        """Check the step against the plan (attached wires, pose, payload) and update
        the plan with what the step does; report problems with ``verdict.fail``."""

    def preflight_alongside(  # noqa: B027 - optional hook
        self, plan: PreflightPlan, others: list[Step], verdict: StepVerdict
    ) -> None:
        """Check the step against ``others`` running at the same time (``parallel``)."""

    # -- the run -----------------------------------------------------------------------
    def setup(self, ctx: RunContext) -> None:  # noqa: B027 - optional hook
        """Checks before the attempt starts; raise :class:`StepFailure` to fail."""

    def start(self, ctx: RunContext) -> None:
        self.t_start = ctx.clock.now()
        self.message = ""

    @abstractmethod
    def update(self, ctx: RunContext) -> StepStatus:
        """One tick; return RUNNING until done."""

    def stop(self, ctx: RunContext, status: StepStatus) -> None:  # noqa: B027
        """Called once when the attempt ends (success, failure, timeout, abort) with
        its final status."""

    def shift_time(self, dt: float) -> None:
        """Move the attempt's time anchors ``dt`` [s] later: it was paused that long
        (:mod:`cubix_mission.mission.pause`). A kind with anchors of its own (a
        trajectory's start, a timer) extends this."""
        self.t_start += dt

    def pause_refusal(self) -> str | None:
        """Why this attempt cannot be paused now, or None (it can)."""
        return None

    def pause(self, ctx: RunContext) -> None:  # noqa: B027 - optional hook
        """The run pauses in this step. The executor holds the robot's references; a
        kind that drives something else (a drone) holds it here."""

    def resume(self, ctx: RunContext, dt: float) -> None:
        """The run resumes after a pause of ``dt`` [s]: :meth:`shift_time`, and undo
        what :meth:`pause` held."""
        self.shift_time(dt)

    def elapsed(self, ctx: RunContext) -> float:
        return ctx.clock.now() - self.t_start

    def fail(self, message: str) -> StepStatus:
        self.message = message
        return StepStatus.FAILED

    def succeed(self, message: str = "") -> StepStatus:
        self.message = message
        return StepStatus.SUCCEEDED
