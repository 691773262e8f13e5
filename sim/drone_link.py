"""``SimDroneLink``: the in-process :class:`drone.link.DroneLink` of a simulated drone.

The link reads the drone's own odometry (never its truth) and renders camera
frames with :class:`sim.camera.TagRenderer` from the drone's TRUE camera pose,
as a Tello streams video to the robot's PC (paper Sec. III-B). Frames exist at
``rate_hz`` of simulated time (30 Hz) and arrive ``latency`` later (the
capture time is the frame's ``t``); :meth:`SimDroneLink.frame` renders lazily,
only when guidance asks, so an unused camera costs nothing.

Fault hooks (:meth:`sim.world.SimWorld.inject_drone_fault`): ``tags_hidden``
renders the pillars without their tags (a tag occluded or a lens covered), and
``lost`` makes the link stale: no frames, the last state reported with
``ok = False``, commands not delivered (the drone hovers after its command timeout).

Cost (``python -m benchmarks.bench_flying_anchor``): a 480 x 360 frame of a pillar
with tags renders in about 3-5 ms; 960 x 720 in about 12-16 ms.
"""

from __future__ import annotations

import math

import numpy as np

from cubix_mission.errors import ConfigError, LinkError
from drone.camera_model import CameraIntrinsics, tello_edu_intrinsics
from drone.link import DroneState, Frame
from sim.camera import TagRenderer
from sim.drones import SimDrone

__all__ = ["SimDroneLink"]


class SimDroneLink:
    """A :class:`drone.link.DroneLink` to a :class:`SimDrone` in the same process.

    Args:
        drone: the simulated drone.
        clock: the world (``now()`` [s]); frames are rendered up to ``now - latency``.
        renderer: draws the tags and pillar faces (its intrinsics are the camera's).
        renderer_without_tags: the same scene without tags (``tags_hidden`` fault).
        rng: image-noise generator (a child stream of the run seed).
        rate_hz: camera frame rate [Hz].
        latency: video delay [s].
    """

    def __init__(
        self,
        drone: SimDrone,
        clock,
        renderer: TagRenderer,
        renderer_without_tags: TagRenderer | None = None,
        rng: np.random.Generator | None = None,
        rate_hz: float = 30.0,
        latency: float = 0.1,
    ) -> None:
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 120.0):
            raise ConfigError(f"camera rate_hz must be in (0, 120] Hz, got {rate_hz}")
        if not (math.isfinite(latency) and 0.0 <= latency <= 0.9):
            raise ConfigError(f"camera latency must be in [0, 0.9] s, got {latency}")
        self.drone = drone
        self.clock = clock
        self.renderer = renderer
        self.renderer_without_tags = renderer_without_tags or TagRenderer(
            renderer.intrinsics, (), renderer.surfaces
        )
        self.rng = rng
        self.rate_hz = float(rate_hz)
        self.latency = float(latency)
        self.connected = False
        self.lost = False
        self.tags_hidden = False
        self.frames_rendered = 0
        self._last_frame_index = -1
        self._last_state: DroneState | None = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.renderer.intrinsics

    @staticmethod
    def default_intrinsics(scale: float = 1.0) -> CameraIntrinsics:
        """Tello EDU intrinsics resized by ``scale`` (0.5: 480 x 360)."""
        base = tello_edu_intrinsics()
        return base if scale == 1.0 else base.scaled(scale)

    # ------------------------------------------------------------------ DroneLink
    def connect(self) -> None:
        self.connected = True

    def _check(self) -> None:
        if not self.connected:
            raise LinkError(f"drone {self.drone.name}: link not connected; call connect() first")

    def takeoff(self) -> None:
        self._check()
        if not self.lost:
            self.drone.takeoff()

    def land(self) -> None:
        self._check()
        if not self.lost:
            self.drone.land()

    def send_velocity(self, v_body: np.ndarray, yaw_rate: float) -> None:
        self._check()
        if not self.lost:
            self.drone.set_velocity_command(v_body, yaw_rate)

    def state(self) -> DroneState:
        self._check()
        if self.lost and self._last_state is not None:
            s = self._last_state
            return DroneState(
                s.t,
                s.position_in_odom,
                s.yaw_in_odom,
                s.velocity_in_odom,
                s.battery,
                s.flying,
                s.armed,
                ok=False,
                message="no telemetry (link lost)",
            )
        d = self.drone
        position, yaw, velocity = d.odometry()
        state = DroneState(
            t=d.t,
            position_in_odom=position,
            yaw_in_odom=yaw,
            velocity_in_odom=velocity,
            battery=d.battery,
            flying=d.flying,
            armed=d.armed,
            ok=True,
            message="" if d.crashed is None else f"crashed: {d.crashed}",
            crashed=d.crashed is not None,
        )
        self._last_state = state
        return state

    def frame(self) -> Frame | None:
        """The newest frame captured at least ``latency`` ago, once; else None."""
        self._check()
        if self.lost:
            return None
        index = math.floor((self.clock.now() - self.latency) * self.rate_hz + 1e-9)
        if index < 0 or index <= self._last_frame_index:
            return None
        self._last_frame_index = index
        t = index / self.rate_hz
        renderer = self.renderer_without_tags if self.tags_hidden else self.renderer
        image = renderer.render(self.drone.transform_camera_to_world_at(t), self.rng)
        self.frames_rendered += 1
        return Frame(image, t, renderer.intrinsics)

    def close(self) -> None:
        self.connected = False
