"""Simulated world for cubix-mission: bodies, wires, winches, drones.

The default backend: :func:`create_backend` builds a :class:`SimWorld` (physics
and clock) and a :class:`SimRobot` (the :class:`cubix_mission.interfaces.RobotBackend`
that sees it only through its sensors). Models: ``docs/simulator.md``.
"""

import cubix_mission  # noqa: F401  (first: its kernel cache is in place before a kernel loads)
from drone.lazy_exports import lazy_exports

__all__ = ["SimWorld", "SimRobot", "create_backend"]

# Loaded on first use (PEP 562): a light module of the package (the ``sim-drone``
# subcommand the CLI's parser loads) does not pull in the physics.
_SOURCES = {"SimWorld": "sim.world", "SimRobot": "sim.robot", "create_backend": "sim.backend"}

__getattr__, __dir__ = lazy_exports(__name__, _SOURCES)
