"""Exception hierarchy of cubix-mission.

Every error raised on purpose by this project derives from :class:`CubixError`,
so a caller (the CLI above all) can tell our diagnostics from bugs.
"""

from __future__ import annotations


class CubixError(Exception):
    """Root of all cubix-mission errors."""


class ConfigError(CubixError, ValueError):
    """A configuration value (robot description, parameters) is invalid."""


class MissionError(CubixError):
    """A mission file is malformed or inconsistent (see ``mission.schema``)."""


class SolverError(CubixError, RuntimeError):
    """A numerical solver failed for a reason other than an unreachable target."""


class SafetyStop(CubixError):
    """The run was stopped to keep the robot safe."""


class LinkTimeout(CubixError, TimeoutError):
    """A link (drone, backend) did not answer within its time bound."""


class LinkError(CubixError, ConnectionError):
    """A link refused a command or was lost."""


class LogError(CubixError):
    """A log file cannot be written or read."""
