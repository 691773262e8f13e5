"""Protocol links to simulated drones: a MAVLink vehicle or a Tello endpoint on loopback.

``serve_link({"type": "mavlink"}, drone)`` starts the matching simulated
endpoint (:mod:`sim.mavlink_vehicle` or :mod:`sim.tello_server`) on an
ephemeral 127.0.0.1 port to serve ``drone`` and returns a
:class:`drone.mavlink.MavlinkLink` / :class:`drone.tello.TelloLink` talking to
it; closing the link stops the endpoint. A ``signing_key`` configures both
ends; their signing timestamps persist next to the key
(``<key>.vehicle-timestamps.json`` and ``<key>.link-timestamps.json``).
Connection keys (``url``, ``host``, ``port``, ``state_port``, ``bind_host``)
are ignored: both ends bind 127.0.0.1 on free ports, never any other address.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from cubix_mission.errors import ConfigError
from drone.factory import link_kwargs
from drone.link import DroneState, Frame
from drone.mavlink import MavlinkLink
from drone.mavlink_signing import load_signing_key
from drone.mavlink_signing_state import default_state_path
from drone.tello import TelloLink
from sim.mavlink_vehicle import SimMavlinkVehicle
from sim.tello_server import SimTelloServer

__all__ = ["serve_link"]


class _ServedLink:
    """A link plus the simulated endpoint serving it; ``close`` stops both."""

    def __init__(self, link, endpoint) -> None:
        self.link, self.endpoint = link, endpoint

    def connect(self) -> None:
        self.link.connect()

    def takeoff(self) -> None:
        self.link.takeoff()

    def land(self) -> None:
        self.link.land()

    def send_velocity(self, v_body, yaw_rate: float) -> None:
        self.link.send_velocity(v_body, yaw_rate)

    def state(self) -> DroneState:
        return self.link.state()

    def frame(self) -> Frame | None:
        return self.link.frame()

    def close(self) -> None:
        self.link.close()
        self.endpoint.stop()

    def __getattr__(self, name: str):
        return getattr(self.link, name)


def serve_link(config: Mapping, sim_drone, *, step_physics: bool = True):
    """A link to ``sim_drone`` served by a simulated endpoint on loopback.

    Args:
        config: ``{type: mavlink | tello, ...}`` as for :func:`drone.factory.link_from_config`.
        sim_drone: the simulated drone to serve.
        step_physics: the endpoint steps ``sim_drone`` in wall time (False when
            a world steps it).

    Raises:
        ConfigError: unknown type or key.
    """
    kind = config.get("type")
    if kind == "mavlink":
        kwargs = link_kwargs(config, kind)
        key_file = kwargs.get("signing_key_file")
        key, state_file = None, None
        if key_file is not None:
            key = load_signing_key(Path(key_file))
            state_file = default_state_path(key_file, "vehicle")
        vehicle = SimMavlinkVehicle(
            sim_drone, signing_key=key, signing_state_file=state_file, step_physics=step_physics
        ).start()
        kwargs.pop("url", None)
        return _ServedLink(MavlinkLink(f"udpout:127.0.0.1:{vehicle.port}", **kwargs), vehicle)
    if kind == "tello":
        kwargs = link_kwargs(config, kind)
        for k in ("host", "port", "state_port", "bind_host"):
            kwargs.pop(k, None)
        scale = {k: kwargs[k] for k in ("rc_full_scale", "rc_yaw_full_scale") if k in kwargs}
        server = SimTelloServer(
            sim_drone, "127.0.0.1", 0, 0, step_physics=step_physics, **scale
        ).start()
        link = TelloLink("127.0.0.1", server.port, state_port=0, bind_host="127.0.0.1", **kwargs)
        link.open()
        server.state_port = link.bound_state_port
        return _ServedLink(link, server)
    raise ConfigError(f"link type {kind!r} is not served here; choose mavlink or tello")
