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

# before any kernel loads its cache: the kernels are cached by the fingerprint of all
# kernel sources (a cached kernel keeps the machine code of the kernels it calls), in
# the user's cache directory (every clone and install of the same sources shares it)
from cubix_mission.compile_cache import use_kernel_cache as _use_kernel_cache  # noqa: E402

_use_kernel_cache()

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
