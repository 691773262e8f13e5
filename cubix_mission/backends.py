"""Backend registry: robot backends are found by name through entry points.

A backend package registers a factory under the ``cubix_mission.backends``
entry-point group (this distribution registers ``sim = "sim.backend:create_backend"``);
``cubix_mission`` never imports ``sim`` directly. A factory is called as
``factory(robot, environment, seed=..., start_position=..., start_rpy=...)`` and
returns ``(backend, world)`` where ``world`` is the clock and the site (wire and
payload actions) and may offer ``truth()``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from importlib.metadata import entry_points
from typing import Any

from cubix_mission.errors import ConfigError

__all__ = ["available_backends", "create_backend", "backend_for_mission"]

GROUP = "cubix_mission.backends"


@functools.cache
def _backend_entry_points() -> tuple:
    """The group's entry points, read once per process: scanning the installed
    distributions costs milliseconds, and every mission load asks."""
    return tuple(entry_points(group=GROUP))


def available_backends() -> list[str]:
    return sorted(ep.name for ep in _backend_entry_points())


def create_backend(name: str, robot, environment, **kw: Any):
    """Build backend ``name``; raises :class:`ConfigError` for an unknown name."""
    for ep in _backend_entry_points():
        if ep.name == name:
            return ep.load()(robot, environment, **kw)
    raise ConfigError(
        f"unknown backend {name!r}; installed backends: {', '.join(available_backends()) or 'none'}"
    )


def backend_for_mission(
    mission,
    *,
    name: str | None = None,
    faults: Sequence[Any] = (),
    reality: Any = None,
    seed: int | None = None,
):
    """The backend of a :class:`~cubix_mission.mission.model.Mission` (or backend ``name``)
    at the mission's start pose, with its seed (or ``seed``), ``faults`` injected
    (:class:`~cubix_mission.faults.FaultSpec`) and the simulated plant ``reality``
    (None: the backend's default). One composition for ``run``, ``sweep``, the
    benchmarks and the tests, so they build the same world."""
    extra: dict[str, Any] = {}
    if faults:
        extra["faults"] = list(faults)
        extra["winch_of"] = {w.name: w.winch for w in mission.wires}
    if reality is not None:
        extra["reality"] = reality
    return create_backend(
        name or mission.backend,
        mission.robot,
        mission.environment,
        seed=mission.seed if seed is None else seed,
        start_position=mission.start.position,
        start_rpy=mission.start.rpy,
        **extra,
    )
