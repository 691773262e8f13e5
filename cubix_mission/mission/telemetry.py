"""What the executor writes to the run log each tick (topics of docs/log-topics.md).

Control topics are decimated to ``log.state_rate_hz`` (default 100 Hz), the
scene to ``log.scene_rate_hz``; step and fault events are written as they
happen. Building messages is skipped entirely when a topic is not due.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from cubix_mission.feasibility import tension_headroom
from cubix_mission.interfaces import TruthSource, WinchCommand, WinchMode
from cubix_mission.log import Decimator, RunLogger
from cubix_mission.mission.context import ControlMode, RunContext
from cubix_mission.mission.model import Mission, StepSpec
from cubix_mission.scene import (
    DroneView,
    WireView,
    frame_transforms,
    log_message,
    scene_update,
    static_scene,
)
from cubix_mission.schemas import topics
from cubix_mission.spatial import (
    matrix_from_quat_xyzw,
    matrix_from_rpy,
    quat_xyzw_from_matrix,
    rpy_from_matrix,
)

__all__ = ["Telemetry", "truth_message"]

_MODE_NAMES = {int(m): m.name.lower() for m in WinchMode}
#: winch mode code -> its name in the log, as an array (one lookup per command)
_MODE_ARRAY = np.array([_MODE_NAMES.get(i, "unknown") for i in range(max(_MODE_NAMES) + 1)])


def _l(x: Any) -> list:
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x.tolist()
    return np.asarray(x, dtype=float).tolist()


def _xyz(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def truth_message(raw: dict) -> dict:
    """The simulator's truth dict in the ``/sim/truth`` schema (an unattached wire's
    anchor is reported at its exit point)."""
    exits = raw["exit_points_in_world"]  # lists of Python floats (``truth()``)
    exit_points = [{"x": e[0], "y": e[1], "z": e[2]} for e in exits]
    return {
        "t": raw["t"],
        "position": raw["position_in_world"],
        "quat_xyzw": raw["quat_xyzw"],
        "linear_velocity": raw["linear_velocity_in_world"],
        "angular_velocity": raw["angular_velocity_in_world"],
        "tensions": raw["tensions"],
        "unstretched_lengths": raw["unstretched_lengths"],
        "anchors": [
            _xyz(a) if a is not None else e
            for a, e in zip(raw["anchors_in_world"], exit_points, strict=True)
        ],
        "exit_points": exit_points,
        "attached": raw["attached"],
        "broken": raw["broken"],
        "payloads": [
            {
                "name": n,
                "position": p["position_in_world"],
                "quat_xyzw": p["quat_xyzw"],
                "attached": bool(p["hooked"]),
            }
            for n, p in raw["payloads"].items()
        ],
        **{k: raw[k] for k in ("drones", "wraps") if k in raw},
    }


class Telemetry:
    """Writes a run's topics to a :class:`RunLogger`.

    Args:
        logger: an open run logger.
        mission: the mission (rates, environment, names).
        truth: callable returning the simulator's truth dict, or None on hardware.
        events: the simulator's event list (:class:`~cubix_mission.interfaces.TruthSource`),
            logged on ``/sim/event`` as it grows, or None on hardware.
    """

    def __init__(
        self,
        logger: RunLogger,
        mission: Mission,
        truth: Callable[[], dict] | None = None,
        events: list[dict] | None = None,
    ) -> None:
        self.logger = logger
        self.mission = mission
        self.truth = truth
        self.events = events
        self._events_logged = 0
        self._state = Decimator(mission.log.state_rate_hz)
        self._scene = Decimator(mission.log.scene_rate_hz)
        self._static_written = False
        self.last_truth: dict | None = None
        self._layout_key: tuple | None = None
        self._lists: tuple[list, list, list] = ([], [], [])
        self._winches: list[int] = []

    @classmethod
    def of_world(cls, logger: RunLogger, mission: Mission, world: Any) -> Telemetry:
        """Telemetry with the world's truth and events when it is a
        :class:`~cubix_mission.interfaces.TruthSource` (a simulator), else without."""
        if isinstance(world, TruthSource):
            return cls(logger, mission, world.truth, world.events)
        return cls(logger, mission)

    def step_event(
        self,
        t: float,
        spec: StepSpec,
        status: str,
        message: str,
        attempt: int,
        parent: int | None = None,
    ):
        record = {
            "t": t,
            "index": spec.index,
            "name": spec.name,
            "kind": spec.kind,
            "status": status,
            "message": message,
            "attempt": attempt,
        }
        if parent is not None:  # a step of the parallel group at index ``parent``
            record["parent"] = parent
        self.logger.write(topics.STEP, t, record)
        level = "info" if status in ("started", "succeeded") else "warning"
        text = f"step {spec.index} {spec.name} ({spec.kind}) {status}"
        self.logger.write(
            topics.LOG, t, log_message(t, level, text + (f": {message}" if message else ""))
        )

    def tick(self, ctx: RunContext, cmd: WinchCommand, force: bool = False) -> None:
        """Write what is due at the context's time (``force``: the control topics now,
        whatever their rate: the last record of a run that had to stop)."""
        t = ctx.clock.now()
        w = self.logger.write
        for f in ctx.pending_faults:
            w(
                topics.FAULT,
                f.t,
                {
                    "t": f.t,
                    "kind": f.kind,
                    "source": f.source,
                    "severity": f.severity,
                    "message": f.message,
                    "data": f.data,
                },
            )
            w(
                topics.LOG,
                f.t,
                log_message(f.t, f.severity, f"fault {f.kind} ({f.source}): {f.message}"),
            )
        ctx.pending_faults.clear()
        for topic, t_msg, message in ctx.pending_messages:  # what steps log (calibration)
            w(topic, t_msg, message)
        ctx.pending_messages.clear()
        if self.events is not None and len(self.events) > self._events_logged:
            for e in self.events[self._events_logged :]:
                data = {k: v for k, v in e.items() if k not in ("t", "kind")}
                w(topics.EVENT, e["t"], {"t": e["t"], "kind": e["kind"], "data": data})
            self._events_logged = len(self.events)
        for rt in ctx.drones.values():  # /drone/<name>/* from each drone's pilot ticks
            for topic, t_msg, message in rt.messages:
                w(topic, t_msg, message)
            rt.messages.clear()
        if not self._static_written:
            w(topics.SCENE_STATIC, t, static_scene(t, self.mission.environment))
            self._static_written = True
        if self._state.due(t) or force:
            self._control(ctx, cmd, t)
            if self.truth is not None:
                self.last_truth = truth_message(self.truth())
                w(topics.TRUTH, t, self.last_truth)
        if self._scene.due(t):
            self._draw(ctx, t)

    def _layout_lists(self, ctx: RunContext) -> tuple[list, list, list]:
        """The wire names and the bound lists of ``/cubix/tension``, built once per layout
        and bounds (they change only when a wire is attached or released)."""
        key = self._layout_key
        if key is None or key[0] is not ctx.layout or key[1:] != (ctx.f_min, ctx.f_max):
            n = ctx.layout.num_wires
            self._layout_key = (ctx.layout, ctx.f_min, ctx.f_max)
            self._lists = (list(ctx.layout.names), [ctx.f_min] * n, [ctx.f_max] * n)
        return self._lists

    def _control(self, ctx: RunContext, cmd: WinchCommand, t: float) -> None:
        # numpy arrays go to the encoder as they are (orjson writes float64 arrays
        # directly, NaN as null like Python floats): no per-field list conversion
        w = self.logger.write
        s = ctx.state
        w(
            topics.STATE,
            t,
            {
                "t": t,
                "position": s.position_in_world,
                "quat_xyzw": s.quat_xyzw,
                "rpy": rpy_from_matrix(s.rotation),
                "linear_velocity": s.linear_velocity_in_world,
                "angular_velocity": s.angular_velocity_in_world,
                "wire_lengths": s.wire_lengths,
                "wire_speeds": s.wire_speeds,
                "odometry_ok": bool(s.odometry_ok),
                "winch_currents": s.winch_currents,
                "odometry_age": float(s.odometry_age),
            },
        )
        n_winches = len(cmd.currents)
        if len(self._winches) != n_winches:
            self._winches = list(range(n_winches))
        w(
            topics.CURRENT,
            t,
            {
                "t": t,
                "winches": self._winches,
                "current": cmd.currents,
                "clamped": self._clamped(ctx, cmd),
                "modes": _MODE_ARRAY[np.asarray(cmd.modes, dtype=np.int64)].tolist(),
                "control_step_us": float(ctx.last_control_us),
            },
        )
        out = cmd.control
        if out is None:
            return
        names, f_min, f_max = self._layout_lists(ctx)
        if ctx.mode is ControlMode.POSE and ctx.reference is not None:
            ref = ctx.reference
            w(
                topics.REFERENCE,
                t,
                {
                    "t": t,
                    "position": ref.position,
                    "rpy": rpy_from_matrix(ref.rotation),
                    "quat_xyzw": quat_xyzw_from_matrix(ref.rotation),
                    "linear_velocity": ref.linear_velocity,
                    "angular_velocity": ref.angular_velocity,
                    "linear_acceleration": ref.linear_acceleration,
                    "angular_acceleration": ref.angular_acceleration,
                    "step": ctx.reference_step,
                },
            )
            sol = out.tension
            if sol is not None:
                w(
                    topics.WRENCH,
                    t,
                    {
                        "t": t,
                        "feedback": out.feedback,
                        "gravity": out.gravity,
                        "reference": out.reference,
                        "achieved": sol.achieved,
                        "residual": sol.residual,
                    },
                )
                f = sol.tensions
                w(
                    topics.TENSION,
                    t,
                    {
                        "t": t,
                        "wires": names,
                        "reference": f,
                        "final": out.tension_final,
                        "min": f_min,
                        "max": f_max,
                        "saturated_low": sol.saturated_low,
                        "saturated_high": sol.saturated_high,
                        "status": sol.status.value,
                        "solve_time_us": sol.solve_time * 1e6,
                        "capacity_indicator": tension_headroom(f, ctx.f_min, ctx.f_max),
                    },
                )
        elif out.tension_reference is not None:
            f = np.asarray(out.tension_reference, dtype=float)
            w(
                topics.TENSION,
                t,
                {
                    "t": t,
                    "wires": names,
                    "reference": f,
                    "final": out.tension_final,
                    "min": f_min,
                    "max": f_max,
                    "saturated_low": f <= ctx.f_min + 1e-9,
                    "saturated_high": f >= ctx.f_max - 1e-9,
                    "status": "direct",
                    "solve_time_us": 0.0,
                },
            )

    @staticmethod
    def _clamped(ctx: RunContext, cmd: WinchCommand) -> list[bool]:
        flags = [False] * len(cmd.currents)
        out = cmd.control
        if out is not None and out.clamped is not None:
            for k, winch in enumerate(ctx.layout.winches):
                flags[winch] = bool(out.clamped[k])
        return flags

    @staticmethod
    def _drones(ctx: RunContext, truth: dict | None) -> list[DroneView]:
        """Drones where the simulator has them, else where they estimate they are."""
        if truth is not None and truth.get("drones"):
            return [DroneView(d["name"], d["position"], d["yaw"]) for d in truth["drones"]]
        out = []
        for rt in ctx.drones.values():
            if rt.last is not None:
                position, yaw = rt.pilot.world_estimate(rt.last)
                out.append(DroneView(rt.name, _l(position), float(yaw)))
        return out

    @staticmethod
    def _carried_wire(name, exit_point, wrap: dict, truth: dict, ctx) -> list[WireView]:
        """A wire a drone carries: exit point, its contacts round a pillar, the drone."""
        drone = next((d for d in truth.get("drones", []) if d["name"] == wrap["drone"]), None)
        contacts = [[c["x"], c["y"], c["z"]] for c in wrap.get("contacts", [])]
        points = [list(exit_point), *contacts]
        if drone is not None:
            points.append(drone["position"])
        tension = ctx.payout_tension
        return [
            WireView(f"{name}/{k}", points[k], points[k + 1], tension, ctx.f_max, False)
            for k in range(len(points) - 1)
        ]

    @staticmethod
    def _camera_frames(ctx: RunContext, drones: list[DroneView]) -> dict[str, np.ndarray]:
        """``<drone>/camera``, the frame of its images (the optical frame: x right, y down,
        z forward), in world: the drone level at its position and heading."""
        frames = {}
        for d in drones:
            rt = ctx.drones.get(d.name)
            if rt is None:
                continue
            body = np.eye(4)
            body[:3, :3] = matrix_from_rpy([0.0, 0.0, d.yaw])
            body[:3, 3] = d.position_in_world
            frames[f"{d.name}/camera"] = body @ rt.pilot.transform_camera_to_body
        return frames

    def _draw(self, ctx: RunContext, t: float) -> None:
        truth = self.last_truth
        drones = self._drones(ctx, truth)
        robot = ctx.robot
        if truth is not None:
            T = np.eye(4)
            T[:3, :3] = matrix_from_quat_xyzw(truth["quat_xyzw"])
            T[:3, 3] = truth["position"]
            tensions = truth["tensions"]
        else:
            T = ctx.state.transform_body_to_world
            tensions = [0.0] * robot.num_winches
        exits = robot.exit_points_in_body @ T[:3, :3].T + T[:3, 3]
        wires = []
        carried = {c["winch"]: c for c in (truth or {}).get("wraps", [])}
        for spec in ctx.mission.wires:
            attached = spec.name in ctx.attached
            anchor = ctx.attached[spec.name].anchor_position if attached else exits[spec.winch]
            wrap = carried.get(spec.winch)
            if wrap is not None and wrap["state"] == "carried":
                wires += self._carried_wire(spec.name, exits[spec.winch], wrap, truth, ctx)
                continue
            wires.append(
                WireView(
                    spec.name,
                    exits[spec.winch].tolist(),
                    _l(anchor),
                    float(tensions[spec.winch]),
                    ctx.f_max,
                    attached,
                )
            )
        payloads = {}
        if truth is not None:
            for p in truth.get("payloads", []):
                P = np.eye(4)
                P[:3, :3] = matrix_from_quat_xyzw(p["quat_xyzw"])
                P[:3, 3] = p["position"]
                payloads[p["name"]] = P
        self.logger.write(
            topics.SCENE,
            t,
            scene_update(
                t,
                robot=robot,
                transform_body_to_world=T,
                wires=wires,
                environment=ctx.mission.environment,
                payload_poses=payloads,
                drones=drones,
                include_static=False,
            ),
        )
        self.logger.write(topics.TF, t, frame_transforms(t, T, self._camera_frames(ctx, drones)))
