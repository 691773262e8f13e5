"""The project's log topic names (DESIGN section 6, docs/log-topics.md): one place for
the writer (:mod:`cubix_mission.mission.telemetry`), the schemas, the review and the
layout. Drone topics are per drone: :func:`drone_topic`."""

from __future__ import annotations

from cubix_mission.errors import ConfigError

__all__ = [
    "STATE",
    "REFERENCE",
    "WRENCH",
    "TENSION",
    "CURRENT",
    "STEP",
    "FAULT",
    "COMMAND",
    "CALIBRATION",
    "TRUTH",
    "EVENT",
    "SCENE",
    "SCENE_STATIC",
    "TF",
    "LOG",
    "DRONE_KINDS",
    "drone_topic",
]

STATE = "/cubix/state"
REFERENCE = "/cubix/reference"
WRENCH = "/cubix/wrench"
TENSION = "/cubix/tension"
CURRENT = "/cubix/current"
STEP = "/mission/step"
FAULT = "/mission/fault"
COMMAND = "/mission/command"
CALIBRATION = "/cubix/calibration"
TRUTH = "/sim/truth"
EVENT = "/sim/event"
SCENE = "/scene"
SCENE_STATIC = "/scene/static"
TF = "/tf"
LOG = "/log"

#: the per-drone topics: ``/drone/<name>/<kind>``
DRONE_KINDS = ("state", "command", "tag", "image")


def drone_topic(name: str, kind: str) -> str:
    """``/drone/<name>/<kind>`` for one of :data:`DRONE_KINDS`."""
    if kind not in DRONE_KINDS:
        raise ConfigError(f"unknown drone topic kind {kind!r} (choices: {', '.join(DRONE_KINDS)})")
    return f"/drone/{name}/{kind}"
