"""Physical ranges of mission fields: what the loader accepts before any physics runs.

A value outside its range is a malformed mission (``file:line: field: must be
<= 100.0 m, got 1e+308``, exit 2), so no number that later overflows a spline,
a mass matrix or a tension bound ever reaches them. The ranges are wide (a
site, not one experiment); whether a mission inside them can be flown is the
preflight's question (:mod:`cubix_mission.preflight`). ``docs/missions.md``
lists them.
"""

from __future__ import annotations

__all__ = [
    "WORLD_EXTENT",
    "MAX_SIZE",
    "MAX_PAYLOAD_SIZE",
    "MIN_SIZE",
    "MAX_MASS",
    "MAX_DURATION",
    "MAX_NAME_LENGTH",
    "MAX_STEP_NAME_LENGTH",
    "GAIN_LIMITS",
    "PORT_RANGE",
]

#: every position coordinate (anchors, trees, pillars, payloads, targets, drones) [m]
WORLD_EXTENT = 100.0
#: edge of a frame, platform or pillar section; tree radius is bounded on its own [m]
MAX_SIZE = 20.0
#: edge of a payload box [m]
MAX_PAYLOAD_SIZE = 2.0
#: smallest edge of anything with a size [m]
MIN_SIZE = 0.001
#: heaviest payload [kg] (the drone anchor holds 35 kg)
MAX_MASS = 50.0
#: longest mission, step or ramp [s]
MAX_DURATION = 86400.0
#: mission, environment item, drone and wire names (they name log files and topics)
MAX_NAME_LENGTH = 64
#: step names (shown in the log and the summary)
MAX_STEP_NAME_LENGTH = 100
#: upper bound of each ``control.gains`` field, about 20 times the default: beyond it
#: the 1 kHz loop is unstable for a 4.5 kg body (kd dt / m ~ 1) or saturates at once
GAIN_LIMITS = {
    "kp": (3.0e4, "N/m"),
    "ki": (3.0e4, "N/(m s)"),
    "kd": (3.0e3, "N s/m"),
    "kp_rot": (1.0e3, "N m/rad"),
    "ki_rot": (1.0e3, "N m/(rad s)"),
    "kd_rot": (100.0, "N m s/rad"),
    "integral_limit": (0.5, "m s"),
    "integral_limit_rot": (1.0, "rad s"),
    "wire_damping": (3.0e3, "N s/m"),
}
#: a UDP/TCP port
PORT_RANGE = (1, 65535)
