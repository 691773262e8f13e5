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


def _headroom(tensions: Any, f_min: Any, f_max: Any) -> float:
    """:func:`~cubix_mission.feasibility.tension_headroom` to the bit, on Python floats
    (two numpy reductions cost more than the rest of the message); the bounds' signed
    zeros, a NaN and array bounds go the numpy way."""
    if (
        type(tensions) is np.ndarray
        and tensions.dtype == np.float64
        and type(f_min) is float
        and type(f_max) is float
    ):
        values = tensions.tolist()
        total = sum(values)
        if values and total == total and f_min != 0.0 and f_max != 0.0:  # no NaN
            return min(min(values) - f_min, f_max - max(values)) / (f_max - f_min)
    return tension_headroom(tensions, f_min, f_max)


def truth_message(raw: dict) -> dict:
    """The simulator's truth dict in the ``/sim/truth`` schema (an unattached wire's
    anchor is reported at its exit point)."""
    exits = raw["exit_points_in_world"]  # lists of Python floats (``truth()``)
    exit_points = [{"x": x, "y": y, "z": z} for x, y, z in exits]
    return {
        "t": raw["t"],
        "position": raw["position_in_world"],
        "quat_xyzw": raw["quat_xyzw"],
        "linear_velocity": raw["linear_velocity_in_world"],
        "angular_velocity": raw["angular_velocity_in_world"],
        "tensions": raw["tensions"],
        "unstretched_lengths": raw["unstretched_lengths"],
        "anchors": [
            e if a is None else {"x": float(a[0]), "y": float(a[1]), "z": float(a[2])}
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
        self._all_winches: tuple[int, ...] = ()
        self._attitude: tuple = (None, None, None)  # reference rotation's bytes, rpy, quat
        self._modes: dict[tuple, list[str]] = {}  # winch modes -> their names in the log
        # one RunLogger.write_many per tick for the control topics (the same file content
        # as a write each); another logger (the live view's, a test's) gets a write each
        many = getattr(type(logger), "write_many", None) is not None
        self._write_many = logger.write_many if many else self._write_each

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
            batch = self._control(ctx, cmd, t)
            if self.truth is not None:
                self.last_truth = truth_message(self.truth())
                batch.append((topics.TRUTH, self.last_truth))
            self._write_many(t, batch)
        if self._scene.due(t):
            self._draw(ctx, t)

    def _write_each(self, t: float, items: list[tuple[str, dict]]) -> None:
        w = self.logger.write
        for topic, message in items:
            w(topic, t, message)

    def _layout_lists(self, ctx: RunContext) -> tuple[list, list, list]:
        """The wire names and the bound lists of ``/cubix/tension``, built once per layout
        and bounds (they change only when a wire is attached or released)."""
        key = self._layout_key
        if key is None or key[0] is not ctx.layout or key[1:] != (ctx.f_min, ctx.f_max):
            n = ctx.layout.num_wires
            self._layout_key = (ctx.layout, ctx.f_min, ctx.f_max)
            self._lists = (list(ctx.layout.names), [ctx.f_min] * n, [ctx.f_max] * n)
        return self._lists

    def _mode_names(self, modes: Any) -> list[str]:
        """The log's names of the winch modes (a handful of distinct commands per run)."""
        key = (modes.dtype.char, modes.tobytes()) if type(modes) is np.ndarray else None
        names = self._modes.get(key) if key is not None else None
        if names is None:
            names = _MODE_ARRAY[np.asarray(modes, dtype=np.int64)].tolist()
            if key is not None and len(self._modes) < 64:
                self._modes[key] = names
        return names

    def _reference_attitude(self, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """rpy and quaternion of the reference rotation, reused while it stays the same
        matrix (a move that only translates: most of a mission's moves)."""
        key = rotation.tobytes() if type(rotation) is np.ndarray else None
        if key is None or key != self._attitude[0]:
            self._attitude = (key, rpy_from_matrix(rotation), quat_xyzw_from_matrix(rotation))
        return self._attitude[1], self._attitude[2]

    def _control(self, ctx: RunContext, cmd: WinchCommand, t: float) -> list[tuple[str, dict]]:
        """The control topics' messages at ``t``, in the order they are logged."""
        # numpy arrays go to the encoder as they are (orjson writes float64 arrays
        # directly, NaN as null like Python floats): no per-field list conversion
        s = ctx.state
        n_winches = len(cmd.currents)
        if len(self._winches) != n_winches:
            self._winches = list(range(n_winches))
            self._all_winches = tuple(self._winches)
        batch = [
            (
                topics.STATE,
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
            ),
            (
                topics.CURRENT,
                {
                    "t": t,
                    "winches": self._winches,
                    "current": cmd.currents,
                    "clamped": self._clamped(ctx, cmd),
                    "modes": self._mode_names(cmd.modes),
                    "control_step_us": float(ctx.last_control_us),
                },
            ),
        ]
        out = cmd.control
        if out is None:
            return batch
        names, f_min, f_max = self._layout_lists(ctx)
        if ctx.mode is ControlMode.POSE and ctx.reference is not None:
            ref = ctx.reference
            rpy, quat = self._reference_attitude(ref.rotation)
            reference = {
                "t": t,
                "position": ref.position,
                "rpy": rpy,
                "quat_xyzw": quat,
                "linear_velocity": ref.linear_velocity,
                "angular_velocity": ref.angular_velocity,
                "linear_acceleration": ref.linear_acceleration,
                "angular_acceleration": ref.angular_acceleration,
                "step": ctx.reference_step,
            }
            batch.append((topics.REFERENCE, reference))
            sol = out.tension
            if sol is None:
                return batch
            wrench = {
                "t": t,
                "feedback": out.feedback,
                "gravity": out.gravity,
                "reference": out.reference,
                "achieved": sol.achieved,
                "residual": sol.residual,
            }
            f = sol.tensions
            tension = {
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
                "capacity_indicator": _headroom(f, ctx.f_min, ctx.f_max),
            }
            batch += ((topics.WRENCH, wrench), (topics.TENSION, tension))
        elif out.tension_reference is not None:
            f = np.asarray(out.tension_reference, dtype=float)
            tension = {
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
            }
            batch.append((topics.TENSION, tension))
        return batch

    def _clamped(self, ctx: RunContext, cmd: WinchCommand) -> list[bool]:
        """Per winch, whether the controller clamped its current (False off the layout)."""
        n = len(cmd.currents)
        out = cmd.control
        if out is None or out.clamped is None:
            return [False] * n
        clamped = out.clamped
        winches = ctx.layout.winches
        if type(clamped) is np.ndarray and clamped.dtype == np.bool_:
            values = clamped.tolist()  # Python bools
            if len(values) == n and winches == self._all_winches:
                return values  # the layout holds every winch, in order
        else:
            values = clamped
        flags = [False] * n
        for winch, v in zip(winches, values, strict=False):
            flags[winch] = bool(v)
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
        exits = (robot.exit_points_in_body @ T[:3, :3].T + T[:3, 3]).tolist()
        wires = []
        carried = {c["winch"]: c for c in truth.get("wraps", ())} if truth is not None else {}
        f_max, attached_wires = ctx.f_max, ctx.attached
        for spec in ctx.mission.wires:
            winch = spec.winch
            attached = spec.name in attached_wires
            if carried:
                wrap = carried.get(winch)
                if wrap is not None and wrap["state"] == "carried":
                    wires += self._carried_wire(spec.name, exits[winch], wrap, truth, ctx)
                    continue
            anchor = _l(attached_wires[spec.name].anchor_position) if attached else exits[winch]
            wire = WireView(
                spec.name, exits[winch], anchor, float(tensions[winch]), f_max, attached
            )
            wires.append(wire)
        payloads = {}
        if truth is not None:
            for p in truth.get("payloads", ()):
                P = np.eye(4)
                P[:3, :3] = matrix_from_quat_xyzw(p["quat_xyzw"])
                P[:3, 3] = p["position"]
                payloads[p["name"]] = P
        quat = quat_xyzw_from_matrix(T[:3, :3])  # the body's, for /scene and /tf
        scene = scene_update(
            t,
            robot=robot,
            transform_body_to_world=T,
            wires=wires,
            environment=ctx.mission.environment,
            payload_poses=payloads,
            drones=drones,
            include_static=False,
            body_quat_xyzw=quat,
            encoded_wires=True,  # pre-encoded JSON fragments: the same bytes, built faster
        )
        frames = frame_transforms(t, T, self._camera_frames(ctx, drones), body_quat_xyzw=quat)
        self._write_many(t, [(topics.SCENE, scene), (topics.TF, frames)])
