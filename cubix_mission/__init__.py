"""cubix-mission: autonomy stack for CubiX-style portable cable-driven parallel robots."""

from cubix_mission.errors import (
    ConfigError,
    CubixError,
    LinkError,
    LinkTimeout,
    LogError,
    MissionError,
    SafetyStop,
    SolverError,
)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "CubixError",
    "ConfigError",
    "MissionError",
    "SolverError",
    "SafetyStop",
    "LinkTimeout",
    "LinkError",
    "LogError",
]
