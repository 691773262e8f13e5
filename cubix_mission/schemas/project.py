"""JSON schemas (draft 2020-12) of the project's own log topics (DESIGN section 6).

Every message carries ``t``, the run time [s]. Vectors are JSON arrays in SI
units; 3-vectors of positions and velocities are in ``world`` unless the field
says otherwise. The schemas are written so that Foxglove can build its message
definitions from them: every property has exactly one ``type``, every object has
``properties``, and arrays never nest directly (lists of points are lists of
``{x, y, z}`` objects). ``docs/log-topics.md`` is the prose form of this file.
"""

from __future__ import annotations

from typing import Any

from cubix_mission.schemas import topics

__all__ = ["PROJECT_SCHEMAS", "DRONE_SCHEMAS", "SCHEMA_DIALECT"]

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

Schema = dict[str, Any]


def _num(description: str) -> Schema:
    return {"type": "number", "description": description}


def _int(description: str, minimum: int | None = 0) -> Schema:
    out: Schema = {"type": "integer", "description": description}
    if minimum is not None:
        out["minimum"] = minimum
    return out


def _str(description: str, choices: tuple[str, ...] | None = None) -> Schema:
    out: Schema = {"type": "string", "description": description}
    if choices is not None:
        out["enum"] = list(choices)
    return out


def _bool(description: str) -> Schema:
    return {"type": "boolean", "description": description}


def _vec(description: str, size: int | None = None) -> Schema:
    out: Schema = {"type": "array", "items": {"type": "number"}, "description": description}
    if size is not None:
        out["minItems"] = out["maxItems"] = size
    return out


def _list(item: Schema, description: str) -> Schema:
    return {"type": "array", "items": item, "description": description}


def _obj(properties: dict[str, Schema], required: list[str] | None = None, **extra: Any) -> Schema:
    out: Schema = {
        "type": "object",
        "properties": properties,
        "required": list(properties) if required is None else required,
        "additionalProperties": False,
    }
    out.update(extra)
    return out


def _point(description: str) -> Schema:
    return _obj(
        {"x": _num("x [m]"), "y": _num("y [m]"), "z": _num("z [m]")}, description=description
    )


def _topic(
    title: str, description: str, properties: dict[str, Schema], optional: tuple[str, ...] = ()
) -> Schema:
    props = {"t": _num("run time [s] (the log time of the message)"), **properties}
    schema = _obj(props, [k for k in props if k not in optional], title=title)
    schema["description"] = description
    return {"$schema": SCHEMA_DIALECT, **schema}


_WRENCH = "about the body centre in world, [Fx, Fy, Fz, Mx, My, Mz] [N, N, N, N m, N m, N m]"
_STEP_STATUS = ("started", "succeeded", "failed", "aborted", "retrying", "paused", "resumed")
_SEVERITY = ("info", "warning", "error", "fatal")

CUBIX_STATE = _topic(
    "cubix_mission.CubixState",
    "The robot's own state estimate (odometry and winch encoders).",
    {
        "position": _vec("body centre in world [m]", 3),
        "quat_xyzw": _vec("body orientation, body -> world, quaternion x, y, z, w [-]", 4),
        "rpy": _vec("roll, pitch, yaw [rad], R = Rz(yaw) Ry(pitch) Rx(roll)", 3),
        "linear_velocity": _vec("body-centre velocity in world [m/s]", 3),
        "angular_velocity": _vec("angular velocity in world [rad/s]", 3),
        "wire_lengths": _vec("free wire length per winch, exit point to anchor [m]"),
        "wire_speeds": _vec("d(wire length)/dt per winch, positive paying out [m/s]"),
        "winch_currents": _vec("measured motor current per winch [A]"),
        "odometry_ok": _bool("false when the pose estimate is stale or lost"),
        "odometry_age": _num("time since the last odometry sample [s]"),
    },
    optional=("winch_currents", "odometry_age"),
)

CUBIX_REFERENCE = _topic(
    "cubix_mission.CubixReference",
    "Pose reference fed to the controller (cubic spline, paper Sec. III-A), world frame.",
    {
        "position": _vec("reference body-centre position in world [m]", 3),
        "rpy": _vec("reference roll, pitch, yaw [rad]", 3),
        "quat_xyzw": _vec("reference orientation, body -> world, x, y, z, w [-]", 4),
        "linear_velocity": _vec("reference velocity in world [m/s]", 3),
        "angular_velocity": _vec("reference angular velocity in world [rad/s]", 3),
        "linear_acceleration": _vec("reference acceleration in world [m/s^2]", 3),
        "angular_acceleration": _vec("reference angular acceleration in world [rad/s^2]", 3),
        "step": _str("name of the mission step that owns the reference"),
    },
)

CUBIX_WRENCH = _topic(
    "cubix_mission.Wrench",
    "Wrenches of the pose controller, each " + _WRENCH + ".",
    {
        "feedback": _vec("PID feedback wrench, " + _WRENCH, 6),
        "gravity": _vec("gravity compensation wrench, " + _WRENCH, 6),
        "reference": _vec("wrench asked of the wires, w_ref = feedback + gravity, " + _WRENCH, 6),
        "achieved": _vec("wrench of the tension reference, W f (the QP's solution), " + _WRENCH, 6),
        "residual": _vec("reference - achieved, " + _WRENCH, 6),
    },
)

CUBIX_TENSION = _topic(
    "cubix_mission.Tension",
    "Tension distribution (paper eq. 2): per-wire tensions and the solver outcome.",
    {
        "wires": _list(_str("wire name"), "wire names, in winch order"),
        "reference": _vec("tensions returned by the distribution solver [N]"),
        "final": _vec("tensions commanded after clamping and rate limits [N]"),
        "min": _vec("lower tension bound per wire used by the solver [N]"),
        "max": _vec("upper tension bound per wire used by the solver [N]"),
        "saturated_low": _list(
            _bool("at lower bound"), "per wire: final tension at its lower bound"
        ),
        "saturated_high": _list(
            _bool("at upper bound"), "per wire: final tension at its upper bound"
        ),
        "status": _str("solver status, e.g. solved, infeasible, unreachable, degraded"),
        "solve_time_us": _num("solver wall time [us]"),
        "capacity_indicator": _num("distance to the tension bounds, larger is safer [N]"),
    },
    optional=("capacity_indicator",),
)

CUBIX_CURRENT = _topic(
    "cubix_mission.Current",
    "Winch commands sent to the backend.",
    {
        "winches": _list(_int("winch index"), "winch indices, 0-based"),
        "current": _vec("commanded motor current per winch [A]"),
        "clamped": _list(_bool("clamped"), "per winch: current clamped to the driver limit"),
        "modes": _list(
            _str("WinchMode name"), "per winch: WinchMode name, CURRENT, BRAKE, PAYOUT or OFF"
        ),
        "control_step_us": _num("wall time of the controller step that computed this command [us]"),
    },
    optional=("control_step_us",),
)

MISSION_STEP = _topic(
    "cubix_mission.MissionStep",
    "Mission step lifecycle events, one message per transition.",
    {
        "index": _int(
            "position of the step in its list (the mission, or its parallel group), 0-based"
        ),
        "name": _str("step name"),
        "kind": _str("step kind, e.g. move, tension_up, deploy_anchor"),
        "status": _str("lifecycle event", _STEP_STATUS),
        "message": _str("human-readable detail, empty if none"),
        "attempt": _int("attempt number, 1 for the first try", minimum=1),
        "parent": _int(
            "nested steps only: index of the enclosing parallel group (index is then the "
            "step's position in that group)"
        ),
    },
    optional=("parent",),
)

MISSION_FAULT = _topic(
    "cubix_mission.MissionFault",
    "Faults and notable events detected during the run.",
    {
        "kind": _str("fault kind, e.g. odometry_lost, wrench_unreachable, anchor_lost"),
        "source": _str("component that raised it, e.g. executor, controller, drone/d1"),
        "severity": _str("severity", _SEVERITY),
        "message": _str("human-readable description"),
        "data": {
            "type": "object",
            "properties": {},
            "description": "free-form details (numbers in SI units, names say the unit)",
        },
    },
)

MISSION_COMMAND = _topic(
    "cubix_mission.MissionCommand",
    "An operator command to the running mission (pause, resume, abort, safe stop), "
    "accepted or refused, with where it came from.",
    {
        "command": _str("pause, resume, abort, safe_stop (anything else is refused)"),
        "source": _str("where it came from: keyboard, live, mavlink"),
        "accepted": _bool("the executor acted on it"),
        "message": _str("what was done, or why it was refused"),
        "step": _str("the step running when it was taken, empty if none"),
    },
)

_CALIBRATED_WIRE = _obj(
    {
        "name": _str("wire name"),
        "anchor": _vec("estimated anchor in world [m]", 3),
        "anchor_nominal": _vec("the anchor before calibration, in world [m]", 3),
        "anchor_sigma": _vec("1-sigma uncertainty per world axis [m]", 3),
        "anchor_sigma_max": _num("1-sigma along the worst direction [m]"),
        "offset": _num("encoder length minus free length [m]"),
        "offset_estimated": _bool("whether the offset was estimated (else given)"),
        "offset_sigma": _num("1-sigma of the offset [m] (0 when given)"),
        "residual_rms": _num("RMS of the encoder residuals at the solution [m]"),
        "residual_max": _num("largest encoder residual [m]"),
        "rank": _int("numerical rank of the fit's Jacobian [-]"),
    },
    description="one wire's estimate",
)

CUBIX_CALIBRATION = _topic(
    "cubix_mission.AnchorCalibration",
    "The result of a calibrate_anchors step: every wire's estimated anchor and length "
    "offset with its uncertainty and residuals, or the reason it was refused.",
    {
        "step": _str("the step's name"),
        "status": _str(
            "calibrated (the run uses the estimates) or refused", ("calibrated", "refused")
        ),
        "message": _str("summary, or why it was refused"),
        "num_poses": _int("static poses sampled"),
        "wires": _list(
            _CALIBRATED_WIRE, "per wire (empty when the fit was refused before it ended)"
        ),
    },
)

_POSE = _obj(
    {
        "position": _vec("tag centre in the camera frame [m]", 3),
        "quat_xyzw": _vec("tag orientation, tag -> camera, x, y, z, w [-]", 4),
    },
    description="tag pose in the camera's optical frame (x right, y down, z forward)",
)
_CORNER = _obj({"x": _num("column [px]"), "y": _num("row [px]")}, description="image point")

DRONE_STATE = _topic(
    "cubix_mission.DroneState",
    "A drone's state estimate, in the frame named by `frame`.",
    {
        "frame": _str("frame of position, yaw and velocity: world or pillar/<name>"),
        "position": _vec("drone position in `frame` [m]", 3),
        "yaw": _num("heading about z of `frame` [rad]"),
        "velocity": _vec("drone velocity in `frame` [m/s]", 3),
        "battery": _num("state of charge, 0 (empty) to 1 (full) [-]"),
        "flying": _bool("airborne"),
        "link_ok": _bool("the link answered within its timeout"),
    },
    optional=("link_ok",),
)

DRONE_COMMAND = _topic(
    "cubix_mission.DroneCommand",
    "Velocity command sent to a drone.",
    {
        "velocity": _vec(
            "commanded velocity in the drone body frame (x fwd, y left, z up) [m/s]", 3
        ),
        "yaw_rate": _num("commanded yaw rate, positive counter-clockwise seen from above [rad/s]"),
        "mode": _str("guidance mode that produced it, e.g. approach, wrap, hold"),
    },
    optional=("mode",),
)

DRONE_TAG = _topic(
    "cubix_mission.DroneTag",
    "AprilTag (36h11) detections in one camera frame and the fused pillar-relative estimate.",
    {
        "detections": _list(
            _obj(
                {
                    "id": _int("tag id in the 36h11 family"),
                    "corners": _list(_CORNER, "4 corners [px], detector order"),
                    "pose": _POSE,
                    "reprojection_error": _num("RMS corner reprojection error [px]"),
                },
                required=["id", "corners", "pose"],
            ),
            "tags seen in this frame",
        ),
        "estimate": _obj(
            {
                "ok": _bool("the estimate is valid"),
                "frame": _str("pillar/<name>"),
                "position": _vec("drone position in the pillar frame [m]", 3),
                "yaw": _num("drone heading in the pillar frame [rad]"),
            },
            description="fused drone pose relative to the pillar",
        ),
    },
)

_PAYLOAD = _obj(
    {
        "name": _str("payload name"),
        "position": _vec("payload centre in world [m]", 3),
        "quat_xyzw": _vec("payload orientation, payload -> world, x, y, z, w [-]", 4),
        "attached": _bool("hooked under the cube"),
    },
    required=["name", "position", "quat_xyzw"],
)

_DRONE_TRUTH = _obj(
    {
        "name": _str("drone name"),
        "position": _vec("true drone centre in world [m]", 3),
        "yaw": _num("true heading about world z [rad]"),
        "velocity": _vec("true velocity in world [m/s]", 3),
        "flying": _bool("airborne"),
        "battery": _num("state of charge, 0 to 1 [-]"),
        "odometry_position": _vec("the drone's own (drifting) odometry position [m]", 3),
    },
    required=["name", "position", "yaw"],
)

_WRAP_TRUTH = _obj(
    {
        "winch": _int("winch of the wire"),
        "drone": _str("drone carrying its end"),
        "state": _str("carried (the drone holds the end) or anchored", ("carried", "anchored")),
        "winding": _num("winding angle round the pillar now [rad]"),
        "max_winding": _num("largest winding angle so far [rad]"),
        "direction": _int(
            "wrap sign: 1 counter-clockwise seen from above, -1 clockwise, 0 none", minimum=-1
        ),
        "contacts": _list(_point("corner point [m]"), "pillar corners the wire touches [m]"),
        "pillar": _str("pillar of the first contact, empty when none"),
        "path_length": _num("wire length from the exit point over the contacts to the drone [m]"),
        "anchor": _vec("anchor point when anchored [m]", 3),
        "drone_clearance": _num("drone centre to the nearest pillar section [m]"),
    },
    required=["winch", "drone", "state", "winding"],
)

SIM_TRUTH = _topic(
    "cubix_mission.SimTruth",
    "Simulator ground truth (only in simulated runs).",
    {
        "position": _vec("true body centre in world [m]", 3),
        "quat_xyzw": _vec("true orientation, body -> world, x, y, z, w [-]", 4),
        "linear_velocity": _vec("true velocity in world [m/s]", 3),
        "angular_velocity": _vec("true angular velocity in world [rad/s]", 3),
        "tensions": _vec("true wire tensions [N]"),
        "unstretched_lengths": _vec("unstretched free wire lengths [m]"),
        "anchors": _list(
            _point("anchor point in world [m]"), "per wire: anchor point in world [m]"
        ),
        "exit_points": _list(
            _point("exit point in world [m]"), "per wire: exit point on the cube in world [m]"
        ),
        "attached": _list(_bool("tied"), "per wire: the wire end is tied to its anchor"),
        "broken": _list(
            _bool("broken"), "per wire: the wire broke (tension above its breaking strength)"
        ),
        "payloads": _list(_PAYLOAD, "payloads in the world"),
        "drones": _list(_DRONE_TRUTH, "simulated drones (flying anchors)"),
        "wraps": _list(_WRAP_TRUTH, "wires carried by drones: their wrap round pillars"),
    },
    optional=("drones", "wraps"),
)

SIM_EVENT = _topic(
    "cubix_mission.SimEvent",
    "What happened in the simulated world (the robot does not know it): wires attached "
    "or broken, anchors slipping, drone contacts and crashes, injected faults.",
    {
        "kind": _str("event kind, e.g. wire_attached, anchor_slip, drone_contact, fault_injected"),
        "data": {
            "type": "object",
            "properties": {},
            "description": "the event's fields (numbers in SI units, names say the unit)",
        },
    },
)

#: topic -> (schema name, schema) for the fixed project topics.
PROJECT_SCHEMAS: dict[str, tuple[str, Schema]] = {
    topics.STATE: (CUBIX_STATE["title"], CUBIX_STATE),
    topics.REFERENCE: (CUBIX_REFERENCE["title"], CUBIX_REFERENCE),
    topics.WRENCH: (CUBIX_WRENCH["title"], CUBIX_WRENCH),
    topics.TENSION: (CUBIX_TENSION["title"], CUBIX_TENSION),
    topics.CURRENT: (CUBIX_CURRENT["title"], CUBIX_CURRENT),
    topics.STEP: (MISSION_STEP["title"], MISSION_STEP),
    topics.FAULT: (MISSION_FAULT["title"], MISSION_FAULT),
    topics.COMMAND: (MISSION_COMMAND["title"], MISSION_COMMAND),
    topics.CALIBRATION: (CUBIX_CALIBRATION["title"], CUBIX_CALIBRATION),
    topics.TRUTH: (SIM_TRUTH["title"], SIM_TRUTH),
    topics.EVENT: (SIM_EVENT["title"], SIM_EVENT),
}

#: leaf of ``/drone/<name>/<leaf>`` -> (schema name, schema).
DRONE_SCHEMAS: dict[str, tuple[str, Schema]] = {
    "state": (DRONE_STATE["title"], DRONE_STATE),
    "command": (DRONE_COMMAND["title"], DRONE_COMMAND),
    "tag": (DRONE_TAG["title"], DRONE_TAG),
}
