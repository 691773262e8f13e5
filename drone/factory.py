"""Build a protocol drone link from a mission's ``link`` mapping.

::

    link_from_config({"type": "mavlink", "url": "udpin:0.0.0.0:14540", "signing_key": "d1.key"})
    link_from_config({"type": "tello", "host": "192.168.10.1", "port": 8889, "state_port": 8890})
    link_from_config({"type": "mavlink"}, sim_drone=drone)   # served by a simulated vehicle

With ``sim_drone`` the matching simulated endpoint (:mod:`sim.mavlink_vehicle`
or :mod:`sim.tello_server`) is started on an ephemeral 127.0.0.1 port to
serve that drone, and the returned link talks to it; closing the link stops
the endpoint. (Only that branch imports :mod:`sim`, lazily: the composition
root asks for it, ``drone`` itself does not depend on the simulator.) A
``signing_key`` then configures both ends. Connection keys (``url``,
``host``, ``port``, ``state_port``) are ignored in that case: the endpoint
picks free loopback ports.

The ``sim`` link type (in-process) is not built here.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from cubix_mission.errors import ConfigError
from drone.link import DroneState, Frame
from drone.mavlink import MavlinkLink
from drone.tello import TelloLink

__all__ = ["link_from_config", "MAVLINK_KEYS", "TELLO_KEYS"]

#: Optional keys of ``{type: mavlink}`` -> MavlinkLink argument.
MAVLINK_KEYS = {
    "url": "url", "signing_key": "signing_key_file", "system_id": "system_id",
    "component_id": "component_id", "flavour": "flavour", "setpoint_rate_hz": "setpoint_rate_hz",
    "takeoff_height": "takeoff_height", "takeoff_speed": "takeoff_speed",
    "heartbeat_timeout": "heartbeat_timeout", "command_timeout": "command_timeout",
}  # fmt: skip
#: Optional keys of ``{type: tello}`` -> TelloLink argument.
TELLO_KEYS = {
    "host": "host", "port": "port", "state_port": "state_port", "video_port": "video_port",
    "bind_host": "bind_host", "video": "video", "rc_full_scale": "rc_full_scale",
    "rc_yaw_full_scale": "rc_yaw_full_scale", "command_timeout": "command_timeout",
}  # fmt: skip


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


def _kwargs(config: Mapping, keys: dict[str, str], kind: str) -> dict:
    unknown = sorted(set(config) - set(keys) - {"type"})
    if unknown:
        raise ConfigError(
            f"link of type {kind}: unknown key(s) {', '.join(unknown)}; known: {', '.join(keys)}"
        )
    return {keys[k]: v for k, v in config.items() if k != "type"}


def link_from_config(config: Mapping, *, sim_drone=None, step_physics: bool = True):
    """A :class:`drone.link.DroneLink` for ``config`` (module docstring).

    Args:
        config: ``{type: mavlink | tello, ...}`` (:data:`MAVLINK_KEYS`, :data:`TELLO_KEYS`).
        sim_drone: serve this simulated drone on loopback and link to it.
        step_physics: the endpoint steps ``sim_drone`` in wall time (False when
            a world steps it).

    Raises:
        ConfigError: unknown type or key, missing ``url`` for a real MAVLink drone.
    """
    kind = config.get("type")
    if kind == "mavlink":
        kwargs = _kwargs(config, MAVLINK_KEYS, kind)
        if sim_drone is None:
            if "url" not in kwargs:
                raise ConfigError("link of type mavlink needs a url, e.g. udpin:0.0.0.0:14540")
            return MavlinkLink(kwargs.pop("url"), **kwargs)
        from drone.mavlink_signing import load_signing_key
        from sim.mavlink_vehicle import SimMavlinkVehicle

        key_file = kwargs.get("signing_key_file")
        key = None if key_file is None else load_signing_key(Path(key_file))
        vehicle = SimMavlinkVehicle(sim_drone, signing_key=key, step_physics=step_physics).start()
        kwargs.pop("url", None)
        return _ServedLink(MavlinkLink(f"udpout:127.0.0.1:{vehicle.port}", **kwargs), vehicle)
    if kind == "tello":
        kwargs = _kwargs(config, TELLO_KEYS, kind)
        if sim_drone is None:
            return TelloLink(**kwargs)
        from sim.tello_server import SimTelloServer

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
    raise ConfigError(f"link type {kind!r} is not built here; choose mavlink or tello")
