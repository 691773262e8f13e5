"""Run context: what steps share while a mission runs (state, wires, control mode).

The executor owns one :class:`RunContext`. Steps change it (attach a wire,
switch to a pose reference or tension targets); :meth:`RunContext.command`
turns the current mode into a :class:`~cubix_mission.interfaces.WinchCommand`
with the matching controller.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cubix_mission.control import DirectTensionController, PoseController
from cubix_mission.interfaces import (
    Clock,
    RobotBackend,
    RobotState,
    Site,
    WinchCommand,
    WinchMode,
)
from cubix_mission.kinematics import WireLayout
from cubix_mission.mission.model import Mission, WireSpec

__all__ = ["ControlMode", "Site", "Fault", "RunContext", "TensionRamp"]


class ControlMode(enum.Enum):
    """What the winches are doing."""

    BRAKE = "brake"  #: all drums held (on the ground, or safe hold)
    TENSION = "tension"  #: direct tension targets on the attached wires
    POSE = "pose"  #: pose control along a reference


@dataclass(frozen=True)
class TensionRamp:
    """A tension target moving linearly from ``start`` to ``end`` [N] over
    ``duration`` [s] from ``t0`` [s], then held; evaluated at every control tick so
    the command does not depend on how often the mission layer runs."""

    t0: float
    duration: float
    start: float
    end: float

    def at(self, t: float) -> float:
        a = 1.0 if self.duration <= 0.0 else min(1.0, max(0.0, (t - self.t0) / self.duration))
        return (1.0 - a) * self.start + a * self.end


@dataclass
class Fault:
    """One recorded fault (``/mission/fault``)."""

    t: float
    kind: str
    source: str
    severity: str
    message: str
    data: dict[str, Any] = field(default_factory=dict)


class RunContext:
    """Mutable state of one run."""

    def __init__(
        self,
        mission: Mission,
        backend: RobotBackend,
        clock: Clock,
        site: Site | None,
    ) -> None:
        self.mission = mission
        self.robot = mission.robot
        self.backend = backend
        self.clock = clock
        self.site = site
        self.state: RobotState | None = None
        self.attached: dict[str, WireSpec] = {}
        #: wires confirmed taut by tension_up (monitored for slack / lost anchor)
        self.taut: set[str] = set()
        self.mode = ControlMode.BRAKE
        self.reference: Any = None
        #: what the reference is sampled from at every control tick (a
        #: :class:`~cubix_mission.trajectory.Trajectory`), or None for a fixed reference
        self.reference_source: Any = None
        self.reference_step = ""
        self.tension_targets: dict[str, float] = {}
        #: wire -> TensionRamp evaluated at every control tick (direct-tension steps)
        self.tension_ramps: dict[str, TensionRamp] = {}
        self.payload: str | None = None
        #: the hooked payload's identified ``(mass [kg], com_in_body [m])`` (identify_payload),
        #: which the pose controller uses instead of the environment's numbers
        self.payload_identified: tuple[float, np.ndarray] | None = None
        #: the body's weight [N] as the winches hold it (eq. 3's tensions at the measured
        #: pose, less the hooked payload's weight), weighed by a ``tension`` step that
        #: lifted the body on rising targets; direct tension steps use it (their ``to:``
        #: targets, their response check) instead of the description's ``mass g``
        self.body_weight_hanging: float | None = None
        self.faults: list[Fault] = []
        self.pending_faults: list[Fault] = []
        #: ``(topic, t, message)`` a step logs; the telemetry writes and clears them
        self.pending_messages: list[tuple[str, float, dict]] = []
        self.pose_controller: PoseController | None = None
        self.tension_controller: DirectTensionController | None = None
        self.last_command: WinchCommand | None = None
        self.stop_requested: str | None = None
        #: set by the executor's safe stop: every winch braked, carried ones included
        self.safe_stopped = False
        self._layout: WireLayout | None = None
        #: drone name -> cubix_mission.mission.drones.DroneRuntime (set by the executor)
        self.drones: dict[str, Any] = {}
        #: wire -> drone carrying its end; while not attached its winch pays out
        self.carried: dict[str, str] = {
            d.carries: d.name for d in getattr(mission, "drones", ()) if d.carries is not None
        }
        #: wire -> drone.wrap_path.WrapPlan flown by deploy_anchor (until released)
        self.deployed: dict[str, Any] = {}
        #: wire -> encoder length minus free length, calibrated when a deployed wire
        #: comes taut (the wire wound round the pillar behind its anchor) [m]
        self.length_offsets: dict[str, float] = {}
        self.payout_tension = mission.control.payout_tension
        self.tension_damping = mission.control.tension_damping
        #: duration of the last controller step [us] (logged)
        self.last_control_us = 0.0
        c = mission.control
        self.f_min = c.f_min if c.f_min is not None else self.robot.f_min
        self.f_max = c.f_max if c.f_max is not None else self.robot.f_max

    # -- wires -----------------------------------------------------------------------------
    @property
    def layout(self) -> WireLayout:
        """The attached wires, ordered by winch (cached until a wire changes)."""
        if self._layout is None:
            self._layout = self._make_layout()
        return self._layout

    def _make_layout(self) -> WireLayout:
        wires = sorted(self.attached.values(), key=lambda w: w.winch)
        return WireLayout(
            tuple(w.winch for w in wires),
            np.array([w.anchor_position for w in wires]).reshape(-1, 3),
            tuple(w.name for w in wires),
        )

    def attach(self, wire: WireSpec) -> None:
        self.attached[wire.name] = wire
        self._rebuild_controllers()

    def set_anchors(self, anchors: dict[str, Any], offsets: dict[str, float]) -> None:
        """Move attached wires' anchors [m, world] and set their length offsets [m]
        (a calibration): the controllers, monitors and step checks use them from now on."""
        for name, position in anchors.items():
            wire = self.attached[name]
            self.attached[name] = replace(wire, anchor_position=np.asarray(position, float).copy())
        self.length_offsets.update(offsets)
        self._rebuild_controllers()

    def detach(self, name: str) -> None:
        self.attached.pop(name, None)
        self.length_offsets.pop(name, None)
        self.taut.discard(name)
        self.tension_targets.pop(name, None)
        self._rebuild_controllers()

    def set_f_max(self, f_max: float) -> None:
        """Bound the commanded tensions by ``f_max`` [N] from now on (a step's temporary
        limit, restored by the step); the controllers are rebuilt with it."""
        self.f_max = float(f_max)
        self._rebuild_controllers()

    def _rebuild_controllers(self) -> None:
        self._layout = None
        c = self.mission.control
        layout = self.layout
        self.tension_controller = (
            DirectTensionController(
                self.robot, layout, f_min=self.f_min, f_max=self.f_max, damping=self.tension_damping
            )
            if layout.num_wires
            else None
        )
        self.pose_controller = None
        if layout.num_wires:
            self.pose_controller = PoseController(
                self.robot,
                layout,
                gains=c.gains,
                rate_hz=c.rate_hz,
                feedforward=c.feedforward,
                tension_solver=c.tension_solver,
                f_min=self.f_min,
                f_max=self.f_max,
            )
            if self.payload is not None:
                self._apply_payload(self.payload)

    # -- payload -----------------------------------------------------------------------------
    def _apply_payload(self, name: str) -> None:
        p = self.mission.environment.payload(name)
        mass, com = p.mass, p.hook_offset_in_body
        if self.payload_identified is not None:
            mass, com = self.payload_identified
        if self.pose_controller is not None:
            self.pose_controller.set_payload(mass, com, p.inertia_about_com * (mass / p.mass))

    def set_payload_identified(self, mass: float, com_in_body: np.ndarray) -> None:
        """Use an identified mass [kg] and CoM [m, body] for the hooked payload from now on."""
        if self.payload is None:
            raise ValueError("no payload is hooked")
        self.payload_identified = (float(mass), np.asarray(com_in_body, float).copy())
        self._apply_payload(self.payload)

    def set_payload(self, name: str | None) -> None:
        self.payload = name
        self.payload_identified = None
        if self.pose_controller is None:
            return
        if name is None:
            self.pose_controller.clear_payload()
        else:
            self._apply_payload(name)

    # -- modes ---------------------------------------------------------------------------------
    def set_tension_targets(self, targets: dict[str, float]) -> None:
        """Switch to direct tension; wires without a target keep their last tension."""
        if self.mode is not ControlMode.TENSION:
            last = self._last_tensions()
            self.tension_targets = {n: last.get(n, self.f_min) for n in self.attached}
        for name in targets:
            self.tension_ramps.pop(name, None)
        self.tension_targets.update(targets)
        self.mode = ControlMode.TENSION

    def set_tension_ramps(self, ramps: dict[str, TensionRamp]) -> None:
        """Switch to direct tension with targets that move with time (evaluated at
        every control tick by :meth:`advance_references`)."""
        self.set_tension_targets({})
        self.tension_ramps.update(ramps)
        self.advance_references(self.clock.now())

    def set_pose_reference(self, reference: Any, step: str, source: Any = None) -> None:
        """Pose control on ``reference``; with ``source`` (a trajectory) the reference is
        re-sampled from it at every control tick."""
        if self.mode is not ControlMode.POSE and self.pose_controller is not None:
            self.pose_controller.reset()
        self.reference = reference
        self.reference_source = source
        self.reference_step = step
        self.mode = ControlMode.POSE

    def advance_references(self, t: float) -> None:
        """The references of the control tick at ``t`` [s]: a trajectory sampled at ``t``,
        tension ramps evaluated at ``t``."""
        if self.mode is ControlMode.POSE:
            if self.reference_source is not None:
                self.reference = self.reference_source.sample(t)
        elif self.mode is ControlMode.TENSION and self.tension_ramps:
            for name, ramp in self.tension_ramps.items():
                self.tension_targets[name] = ramp.at(t)

    def set_tension_damping(self, damping: float) -> float:
        """Set the direct-tension wire-speed damping [N s/m]; returns the previous value."""
        previous = self.tension_damping
        self.tension_damping = damping
        if self.tension_controller is not None:
            self.tension_controller.compensator.damping = damping
        return previous

    def brake(self) -> None:
        self.mode = ControlMode.BRAKE
        self.tension_ramps.clear()

    def _last_tensions(self) -> dict[str, float]:
        cmd = self.last_command
        out = None if cmd is None else cmd.control
        if out is None or out.tension_reference is None:
            return {}
        names = self.layout.names
        if len(names) != len(out.tension_reference):
            return {}
        return {n: float(f) for n, f in zip(names, out.tension_reference, strict=True)}

    def fault(
        self, kind: str, source: str, message: str, severity: str = "error", **data: Any
    ) -> Fault:
        t = self.clock.now()
        f = Fault(t, kind, source, severity, message, data)
        self.faults.append(f)
        self.pending_faults.append(f)
        return f

    # -- command -------------------------------------------------------------------------------
    def command(self, state: RobotState) -> WinchCommand:
        n = self.robot.num_winches
        if self.mode is ControlMode.POSE and self.pose_controller is not None:
            cmd = self.pose_controller.step(state, self.reference)
        elif self.mode is ControlMode.TENSION and self.tension_controller is not None:
            targets = [self.tension_targets.get(name, self.f_min) for name in self.layout.names]
            cmd = self.tension_controller.step(state, targets)
        else:
            cmd = WinchCommand.hold(n)
        if self.carried and not self.safe_stopped:
            self.pay_out_carried(cmd)
        self.last_command = cmd
        return cmd

    def pay_out_carried(self, cmd: WinchCommand) -> None:
        """Winches of wires a drone carries (not anchored) feed wire at ``payout_tension``."""
        for wire in self.carried:
            if wire not in self.attached:
                winch = self.mission.wire(wire).winch
                cmd.modes[winch] = int(WinchMode.PAYOUT)
                cmd.currents[winch] = 0.0
                cmd.payout_tension = self.payout_tension
