"""Backend registry: robot backends are found by name through entry points.

A backend package registers a factory under the ``cubix_mission.backends``
entry-point group (this distribution registers ``sim = "sim.backend:create_backend"``);
``cubix_mission`` never imports ``sim`` directly. A factory is called as
``factory(robot, environment, seed=..., start_position=..., start_rpy=...)`` and
returns ``(backend, world)`` where ``world`` is the clock and the site (wire and
payload actions) and may offer ``truth()``.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

from cubix_mission.errors import ConfigError

__all__ = ["available_backends", "create_backend"]

GROUP = "cubix_mission.backends"


def available_backends() -> list[str]:
    return sorted(ep.name for ep in entry_points(group=GROUP))


def create_backend(name: str, robot, environment, **kw: Any):
    """Build backend ``name``; raises :class:`ConfigError` for an unknown name."""
    for ep in entry_points(group=GROUP):
        if ep.name == name:
            return ep.load()(robot, environment, **kw)
    raise ConfigError(
        f"unknown backend {name!r}; installed backends: {', '.join(available_backends()) or 'none'}"
    )
