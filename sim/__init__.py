"""Simulated world for cubix-mission: bodies, wires, winches, drones.

The default backend: :func:`create_backend` builds a :class:`SimWorld` (physics
and clock) and a :class:`SimRobot` (the :class:`cubix_mission.interfaces.RobotBackend`
that sees it only through its sensors). Models: ``docs/simulator.md``.
"""

from sim.backend import create_backend
from sim.robot import SimRobot
from sim.world import SimWorld

__all__ = ["SimWorld", "SimRobot", "create_backend"]
