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

# before any kernel loads its cache: drop every cache when a kernel's source changed
# (a cached kernel keeps the machine code of the kernels it calls; compile_cache)
from cubix_mission.compile_cache import drop_stale_kernels as _drop_stale_kernels  # noqa: E402

_drop_stale_kernels()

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
