"""The drones of a :class:`sim.world.SimWorld`: stepping, seeded streams, links, faults.

The world owns one :class:`DroneFleet`. Drones are stepped every ``config.step``
of simulated time (10 ms: their velocity loop's 0.25 s and yaw's 0.15 s time constants
are 15-25 steps, and the 1 kHz body's physics is far faster), after the
body's physics; the wire models of :mod:`sim.wrap` run just before them, so the
back-tension and tether a drone feels are those of the current geometry. After
their own steps :class:`sim.drone_contact.DroneContact` (the fleet's pymunk space,
made with the first drone) resolves their contacts with the environment's pillars,
platforms, trees, frame posts and ceiling and with each other; a hard hit is a crash.

Random streams: drone ``k`` (in the order added) draws from
``default_rng(SeedSequence(seed, spawn_key=(DRONE_STREAM_BASE + k, s)))`` with
``s`` = :data:`STREAM_DRONE_MOTION` (gusts, odometry drift) or
:data:`STREAM_DRONE_CAMERA` (image noise: a :class:`sim.camera.NoiseBank` drawn once
per camera, then one crop offset per frame): child generators of the run seed that
do not disturb the body's sensor streams (``spawn_key = (0,)``, ``(1,)``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cubix_mission.errors import ConfigError
from drone.camera_model import CameraIntrinsics
from sim.camera import TagRenderer, pillar_surfaces, tag_transforms_for_pillar
from sim.drone_contact import DroneContact, DroneContactConfig
from sim.drone_link import SimDroneLink
from sim.drones import SimDrone, SimDroneConfig

__all__ = ["DroneFleet", "DRONE_STREAM_BASE", "STREAM_DRONE_MOTION", "STREAM_DRONE_CAMERA"]

DRONE_STREAM_BASE = 100  #: first spawn key of the drone streams
STREAM_DRONE_MOTION = 0  #: gusts and odometry drift
STREAM_DRONE_CAMERA = 1  #: image noise


class DroneFleet:
    """Drones, their links and wire models in one world.

    Args:
        world: the owning world (clock, environment, seed, step; its ``events``
            list, if any, gets the contact and crash events).
        contact: the drones' contact parameters (Tello EDU by default).
    """

    def __init__(self, world, contact: DroneContactConfig | None = None) -> None:
        self.world = world
        self.contact_config = contact or DroneContactConfig()
        #: the drones' contact model (sim.drone_contact), made with the first drone
        self.contact: DroneContact | None = None
        self.drones: dict[str, SimDrone] = {}
        self.links: dict[str, SimDroneLink] = {}
        self.wraps: dict[int, Any] = {}  #: winch -> sim.wrap.WireWrap
        #: drone name -> simulated protocol endpoint serving it (``stop()``), if any
        self.endpoints: dict[str, Any] = {}
        self._every = 0
        self._renderers: dict[tuple, tuple[TagRenderer, TagRenderer]] = {}

    def rng(self, index: int, stream: int) -> np.random.Generator:
        """Child generator ``stream`` of drone ``index`` (module docstring)."""
        key = (DRONE_STREAM_BASE + int(index), int(stream))
        return np.random.default_rng(np.random.SeedSequence(self.world.seed, spawn_key=key))

    def add(
        self,
        name: str,
        position_in_world,
        yaw_in_world: float = 0.0,
        config: SimDroneConfig | None = None,
    ) -> SimDrone:
        """Put a drone on the ground (or a platform) at ``position_in_world``.

        ``z`` of the position is where it rests; None or a value below the
        ground puts it on the ground.

        Raises:
            ConfigError: a name used twice, or a drone step that is not a whole
                number of world steps (or differs from the other drones').
        """
        if name in self.drones:
            raise ConfigError(f"drone {name!r} exists already")
        config = config or SimDroneConfig()
        every = config.step / self.world.dt
        if abs(every - round(every)) > 1e-6 or round(every) < 1:
            raise ConfigError(
                f"drone {name}: step {config.step} s must be a whole number of world steps "
                f"({self.world.dt} s)"
            )
        if self._every and round(every) != self._every:
            raise ConfigError(f"drone {name}: all drones share one step; got {config.step} s")
        self._every = round(every)
        ground = self.world.environment.ground.height
        p = np.array(position_in_world, dtype=float).reshape(3)
        p[2] = max(p[2], ground)
        rng = self.rng(len(self.drones), STREAM_DRONE_MOTION)
        drone = SimDrone(p, yaw_in_world, config, rng, ground_height=ground, name=name)
        drone._t = self.world.now()
        drone.history.clear()
        drone._record()
        self.drones[name] = drone
        if self.contact is None:
            events = getattr(self.world, "events", None)
            self.contact = DroneContact(self.world.environment, self.contact_config, events)
        self.contact.add(drone)
        return drone

    def drone(self, name: str) -> SimDrone:
        if name not in self.drones:
            raise ConfigError(f"unknown drone {name!r}; drones: {', '.join(self.drones) or 'none'}")
        return self.drones[name]

    def _scene(self, intrinsics: CameraIntrinsics, blur: float, noise: float):
        key = (intrinsics, blur, noise)
        if key not in self._renderers:
            tags, surfaces = [], []
            for pillar in self.world.environment.pillars:
                tags += tag_transforms_for_pillar(pillar)
                surfaces += pillar_surfaces(pillar)
            kw = {"blur_sigma": blur, "noise_sigma": noise}
            self._renderers[key] = (
                TagRenderer(intrinsics, tags, surfaces, **kw),
                TagRenderer(intrinsics, (), surfaces, **kw),
            )
        return self._renderers[key]

    def create_link(
        self,
        name: str,
        intrinsics: CameraIntrinsics | None = None,
        *,
        camera_scale: float = 1.0,
        rate_hz: float = 30.0,
        latency: float = 0.1,
        blur_sigma: float = 0.6,
        noise_sigma: float = 2.0,
    ) -> SimDroneLink:
        """The in-process link of drone ``name`` (one per drone; a second call returns it).

        Args:
            intrinsics: camera intrinsics; default Tello EDU scaled by ``camera_scale``.
            rate_hz, latency: frame rate [Hz] and video delay [s]. What guidance
                needs is measured in docs/apriltag.md
                (:data:`drone.camera_model.GUIDANCE_CAMERA_SCALE` and ``_RATE_HZ``).
            blur_sigma, noise_sigma: renderer blur [px] and noise [grey levels]; the
                noise comes from a :class:`sim.camera.NoiseBank` drawn from the drone's
                camera stream when the link is made.
        """
        if name in self.links:
            return self.links[name]
        drone = self.drone(name)
        intrinsics = intrinsics or SimDroneLink.default_intrinsics(camera_scale)
        with_tags, without = self._scene(intrinsics, blur_sigma, noise_sigma)
        index = list(self.drones).index(name)
        link = SimDroneLink(
            drone,
            self.world,
            with_tags,
            without,
            with_tags.noise_bank(self.rng(index, STREAM_DRONE_CAMERA)),
            rate_hz=rate_hz,
            latency=latency,
        )
        self.links[name] = link
        return link

    # ------------------------------------------------------------------ stepping
    def due(self, k: int) -> bool:
        """True when the drones step after world step ``k``."""
        return bool(self.drones) and k % self._every == 0

    def step(self) -> None:
        """One drone step: wire models first (forces, tethers, drums), then the drones,
        then their contacts."""
        h = self._every * self.world.dt
        for wrap in self.wraps.values():
            wrap.update(h)
        self.contact.before_step()
        for drone in self.drones.values():
            drone.step(h)
        self.contact.after_step(h, self.world.now())

    # ------------------------------------------------------------------ faults
    def inject_fault(self, fault, t: float) -> None:
        """``drone_link_loss`` (link stale; a protocol endpoint serving the drone is
        stopped for good) or ``tag_occlusion`` (tags not seen)."""
        link = self._link_for_fault(fault)
        if fault.kind == "drone_link_loss":
            link.lost = True
            endpoint = self.endpoints.get(fault.params["drone"])
            if endpoint is not None:  # a MAVLink / Tello endpoint: the drone goes silent
                endpoint.stop()
        elif fault.kind == "tag_occlusion":
            link.tags_hidden = True
        else:
            raise ConfigError(f"not a drone fault: {fault.kind!r}")

    def clear_fault(self, fault) -> None:
        link = self._link_for_fault(fault)
        if fault.kind == "drone_link_loss":
            link.lost = False
        elif fault.kind == "tag_occlusion":
            link.tags_hidden = False

    def _link_for_fault(self, fault) -> SimDroneLink:
        name = fault.params["drone"]
        self.drone(name)
        return self.create_link(name) if name not in self.links else self.links[name]

    # ------------------------------------------------------------------ truth
    def truth(self) -> dict[str, Any]:
        """Drone and wire-wrap ground truth as plain data (the ``/sim/drones`` topic)."""
        drones = [d.truth_record() for d in self.drones.values()]
        wraps = [{k: v for k, v in w.truth().items() if v is not None} for w in self.wraps.values()]
        return {"t": self.world.now(), "drones": drones, "wraps": wraps}
