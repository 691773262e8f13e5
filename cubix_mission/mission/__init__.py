"""Missions: the YAML format (schema), the typed model, steps and the executor."""

from cubix_mission.mission.executor import Executor, RunOutcome, RunResult, SafetyLimits
from cubix_mission.mission.model import Mission, OnFailure, StepSpec, WireSpec
from cubix_mission.mission.schema import load_mission

__all__ = [
    "Executor",
    "RunOutcome",
    "RunResult",
    "SafetyLimits",
    "Mission",
    "OnFailure",
    "StepSpec",
    "WireSpec",
    "load_mission",
]
