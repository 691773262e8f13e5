"""Drones in a run: links built by type, and each drone's guidance loop and telemetry.

Link factories. A mission names each drone's link type (``link: {type: sim}``).
:func:`create_drone_link` looks the type up in a registry of factories

    ``factory(spec: DroneSpec, mission: Mission, world) -> DroneLink``

(``world``: the backend's world object, the simulator for ``sim``; None on
hardware). ``sim`` is built in: it needs a world that is a
:class:`cubix_mission.interfaces.DroneHost` and asks it to put the drone at its
start pose (``world.add_drone``), to clip the wire it carries to it
(``world.carry_wire``) and for its in-process link (``world.create_drone_link``),
so :mod:`cubix_mission` never imports :mod:`sim`. Other types register with
:func:`register_link_type` or through the entry-point group
``cubix_mission.drone_links`` (``mavlink = "drone.mavlink:create_link"``), so the
MAVLink and Tello links plug in without changes here.

:class:`DroneRuntime` runs one drone's :class:`drone.pilot.Pilot` at its command
rate from the executor's tick, whichever step (if any) gave it a flight, and
queues its log messages (``/drone/<name>/state``, ``command``, ``tag`` and a
low-rate ``image``) for :class:`cubix_mission.mission.telemetry.Telemetry`.
A drone whose link reports a crash (``DroneState.crashed``) is down for the run:
:meth:`DroneRuntime.crash_fault` records it once as a ``drone_crash`` fault, and
the drone step flying it fails at once (the mission then stops safely, as for a
lost link).
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

import cv2
import numpy as np

from cubix_mission.errors import ConfigError
from cubix_mission.interfaces import DroneHost, PacedClock
from cubix_mission.mission.link_types import PROTOCOL_LINK_TYPES, create_protocol_link
from cubix_mission.mission.model import CameraSpec, DroneSpec, Mission
from cubix_mission.scene import compressed_image
from cubix_mission.schemas.topics import drone_topic
from cubix_mission.spatial import quat_xyzw_from_matrix
from drone.camera_model import TRANSFORM_CAMERA_TO_CAMERA_FLU
from drone.link import DroneLink
from drone.pilot import Pilot, PilotRecord
from drone.rotation import rotate_by_yaw

__all__ = [
    "LinkFactory",
    "register_link_type",
    "link_types",
    "create_drone_link",
    "create_drone_links",
    "transform_camera_to_body",
    "DroneRuntime",
]

log = logging.getLogger(__name__)

LinkFactory = Callable[[DroneSpec, Mission, Any], DroneLink]
GROUP = "cubix_mission.drone_links"
_FACTORIES: dict[str, LinkFactory] = {}


def register_link_type(name: str, factory: LinkFactory) -> None:
    """Make link type ``name`` available to missions (replaces an earlier one)."""
    _FACTORIES[name] = factory


@functools.cache
def _link_entry_points() -> tuple:
    """The installed link types' entry points, read once per process (a scan of the
    installed distributions costs milliseconds; every drone mission's load asks)."""
    return tuple(entry_points(group=GROUP))


def link_types() -> list[str]:
    """Registered and installed link types."""
    return sorted({*_FACTORIES, *(ep.name for ep in _link_entry_points())})


def transform_camera_to_body(camera: CameraSpec) -> np.ndarray:
    """Optical camera frame -> FLU body (4x4) of a camera mount: ``Ry(pitch)``, then
    the fixed optical -> FLU rotation (:mod:`drone.camera_model`)."""
    c, s = math.cos(camera.pitch), math.sin(camera.pitch)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    T[:3, 3] = camera.position_in_body
    return T @ TRANSFORM_CAMERA_TO_CAMERA_FLU


def _sim_link(spec: DroneSpec, mission: Mission, world: Any) -> DroneLink:
    if not isinstance(world, DroneHost):
        raise ConfigError(
            f"drone {spec.name}: link type 'sim' needs the simulator backend (its world "
            f"simulates the drone); this backend has none"
        )
    world.add_drone(
        spec.name,
        spec.start_position,
        spec.start_yaw,
        camera_position_in_body=tuple(spec.camera.position_in_body),
        camera_pitch=spec.camera.pitch,
    )
    if spec.carries is not None:
        world.carry_wire(mission.wire(spec.carries).winch, spec.name)
    return world.create_drone_link(
        spec.name,
        camera_scale=spec.camera.scale,
        rate_hz=spec.camera.rate_hz,
        latency=spec.camera.latency,
    )


register_link_type("sim", _sim_link)
for _kind in PROTOCOL_LINK_TYPES:  # MAVLink and Tello drones, real or served on loopback
    register_link_type(_kind, create_protocol_link)


def create_drone_link(spec: DroneSpec, mission: Mission, world: Any = None) -> DroneLink:
    """Build the link of one drone by its type (module docstring).

    Raises:
        ConfigError: an unknown link type (naming the known ones).
    """
    factory = _FACTORIES.get(spec.link)
    if factory is None:
        for ep in _link_entry_points():
            if ep.name == spec.link:
                factory = ep.load()
                break
    if factory is None:
        raise ConfigError(
            f"drone {spec.name}: no link factory for type {spec.link!r}; available: "
            f"{', '.join(link_types())} (register one with register_link_type or the "
            f"'{GROUP}' entry points)"
        )
    return factory(spec, mission, world)


#: fastest simulated time per wall second with protocol links (the speed the links'
#: wall-clock timeouts were tuned at before the loop was compiled: 1.4-1.6x)
PROTOCOL_LINK_SPEEDUP = 2.0


def create_drone_links(mission: Mission, world: Any = None) -> dict[str, DroneLink]:
    """The links of all the mission's drones, by name.

    A protocol link (MAVLink, Tello) runs on wall time: its timeouts and rates
    are seconds of the wall clock. A simulated world that would run much faster
    is paced to at most :data:`PROTOCOL_LINK_SPEEDUP` times real time (a
    :class:`cubix_mission.interfaces.PacedClock`), so a wall-clock link timeout stays
    shorter than the simulated-time guidance timeouts it races with.
    """
    links = {d.name: create_drone_link(d, mission, world) for d in mission.drones}
    protocol = any(d.link in PROTOCOL_LINK_TYPES for d in mission.drones)
    if protocol and isinstance(world, PacedClock):
        world.real_time_pacing = PROTOCOL_LINK_SPEEDUP
    return links


def _xyz(v) -> list[float]:
    return [float(x) for x in v]


@dataclass
class DroneMetrics:
    """What one drone did in a run, from its own estimates and detections (so the same
    on hardware): the run summary's per-drone line and ``run --json``'s ``drones``.

    Attributes:
        frames: camera frames the pilot processed.
        frames_with_tags: those with at least one tag detected (with a pose).
        detections: tag detections with a pose in all of them (those logged on
            ``/drone/<name>/tag``).
        closest_approach: smallest estimated distance to the surface of the pillar
            the drone was guided by [m] (None: never estimated).
        pillar: that pillar.
        wraps: one entry per wire wrapped: wire, pillar, predicted winding and target
            [deg].
    """

    frames: int = 0
    frames_with_tags: int = 0
    detections: int = 0
    closest_approach: float | None = None
    pillar: str | None = None
    wraps: list[dict[str, Any]] = field(default_factory=list)

    def record(self, rec: PilotRecord, pillar_size: Any | None) -> None:
        """Count one pilot tick (``pillar_size``: (x, y) section of the active pillar)."""
        if rec.frame is not None:
            found = sum(d.transform_tag_to_camera is not None for d in rec.detections)
            self.frames += 1
            self.frames_with_tags += found > 0
            self.detections += found
        if rec.estimate is not None and pillar_size is not None:
            (x, y, _), _ = rec.estimate
            dx = max(abs(float(x)) - 0.5 * float(pillar_size[0]), 0.0)
            dy = max(abs(float(y)) - 0.5 * float(pillar_size[1]), 0.0)
            distance = math.hypot(dx, dy)
            if self.closest_approach is None or distance < self.closest_approach:
                self.closest_approach, self.pillar = distance, rec.pillar

    def to_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "frames_with_tags": self.frames_with_tags,
            "tag_detections": self.detections,
            "closest_approach_m": self.closest_approach,
            "pillar": self.pillar,
            "wraps": list(self.wraps),
        }


class DroneRuntime:
    """One drone during a run: its link, pilot, command clock and pending log messages.

    Args:
        spec: the drone's mission spec.
        link: its link (connected by :meth:`connect`).
        image_rate_hz: rate of ``/drone/<name>/image`` [Hz].
    """

    def __init__(self, spec: DroneSpec, link: DroneLink, image_rate_hz: float = 1.0) -> None:
        self.spec = spec
        self.link = link
        self.pilot = Pilot(
            link,
            transform_camera_to_body(spec.camera),
            spec.start_position,
            spec.start_yaw,
            spec.guidance,
            refinement=spec.camera.refinement,
        )
        self.owner: str | None = None
        self.last: PilotRecord | None = None
        self.messages: list[tuple[str, float, dict]] = []
        self.image_period = 1.0 / image_rate_hz
        self._next_tick = -math.inf
        self._next_image = -math.inf
        self.connected = False
        self.metrics = DroneMetrics()
        #: why the drone crashed (its link's report), None while it flies on
        self.crash: str | None = None
        self._crash_fault = None

    @property
    def name(self) -> str:
        return self.spec.name

    def connect(self) -> None:
        self.link.connect()
        self.connected = True

    def close(self) -> None:
        if self.connected:
            self.link.close()
            self.connected = False

    def service(self, t: float) -> PilotRecord | None:
        """Run the pilot when its command period is due (at most once per call)."""
        if not self.connected or t < self._next_tick - 1e-9:
            return None
        period = self.pilot.period
        self._next_tick = t + period if self._next_tick == -math.inf else self._next_tick + period
        if self._next_tick < t:  # fell behind (a long step): resynchronise
            self._next_tick = t + period
        record = self.pilot.tick()
        self.last = record
        active = self.pilot.active
        self.metrics.record(record, None if active is None else active.tag_map.size)
        if record.state.crashed and self.crash is None:
            self.crash = f"drone {self.name}: {record.state.message or 'crashed'}"
            log.error("%s", self.crash)
        self._log(t, record)
        return record

    def crash_fault(self, ctx) -> str | None:
        """The crash message, recorded as a ``drone_crash`` fault of ``ctx`` (a
        :class:`cubix_mission.mission.context.RunContext`) the first time; None
        while the drone has not crashed."""
        if self.crash is None:
            return None
        if self._crash_fault is None:
            self._crash_fault = ctx.fault("drone_crash", f"drone/{self.name}", self.crash)
        return self.crash

    # ------------------------------------------------------------------ telemetry
    def _log(self, t: float, rec: PilotRecord) -> None:
        name = self.name
        position, yaw = self.pilot.world_estimate(rec)
        velocity = _xyz(rotate_by_yaw(rec.state.velocity_in_odom, self.spec.start_yaw))
        if self.pilot.active is not None:
            velocity = _xyz(self.pilot.active.velocity(rec.state))
        self.messages.append(
            (
                drone_topic(name, "state"),
                t,
                {
                    "t": t,
                    "frame": "world",
                    "position": _xyz(position),
                    "yaw": float(yaw),
                    "velocity": velocity,
                    "battery": float(rec.state.battery),
                    "flying": bool(rec.state.flying),
                    "link_ok": bool(rec.state.ok),
                },
            )
        )
        if rec.command is not None:
            self.messages.append(
                (
                    drone_topic(name, "command"),
                    t,
                    {
                        "t": t,
                        "velocity": _xyz(rec.command.v_body),
                        "yaw_rate": float(rec.command.yaw_rate),
                        "mode": rec.command.mode,
                    },
                )
            )
        if rec.frame is not None:
            self.messages.append((drone_topic(name, "tag"), t, self._tag_message(t, rec)))
            if t >= self._next_image:
                self._next_image = t + self.image_period
                ok, data = cv2.imencode(".jpg", rec.frame.image, [cv2.IMWRITE_JPEG_QUALITY, 70])
                if ok:
                    self.messages.append(
                        (
                            drone_topic(name, "image"),
                            t,
                            compressed_image(rec.frame.t, data.tobytes(), "jpeg", f"{name}/camera"),
                        )
                    )

    def _tag_message(self, t: float, rec: PilotRecord) -> dict:
        detections = []
        for d in rec.detections:
            if d.transform_tag_to_camera is None:
                continue
            T = d.transform_tag_to_camera
            detections.append(
                {
                    "id": int(d.tag_id),
                    "corners": [{"x": float(u), "y": float(v)} for u, v in d.corners],
                    "pose": {
                        "position": _xyz(T[:3, 3]),
                        "quat_xyzw": _xyz(quat_xyzw_from_matrix(T[:3, :3])),
                    },
                    "reprojection_error": float(d.reprojection_error),
                }
            )
        if rec.estimate is not None:
            position, yaw = rec.estimate
            est = self.pilot.active
            estimate = {
                "ok": bool(est is not None and est.fixes > 0),
                "frame": f"pillar/{rec.pillar}",
                "position": _xyz(position),
                "yaw": float(yaw),
            }
        else:
            estimate = {"ok": False, "frame": "pillar/", "position": [0.0] * 3, "yaw": 0.0}
        return {"t": t, "detections": detections, "estimate": estimate}
