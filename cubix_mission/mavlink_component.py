"""CubiX as a MAVLink component: a running mission seen and commanded from a ground station.

``cubix-mission run MISSION --mavlink URL`` starts a :class:`MavlinkComponent`:
one I/O thread on a :class:`drone.mavlink_endpoint.LoopbackMavlinkEndpoint` (UDP
on 127.0.0.1 only; ``udpin:127.0.0.1:PORT`` waits for ground stations,
``udpout:127.0.0.1:14550`` sends to one, QGroundControl's default port). It is
also a :class:`~cubix_mission.progress.RunObserver`: the executor's thread hands it
the step events, the faults and, at each mission tick, references to that tick's
state, command and wire layout (new objects every tick, never changed after); the I/O
thread sends from those at its own rates and never touches the run.

Sent (docs/drones.md, "CubiX as a MAVLink component", has every field):

- ``HEARTBEAT`` 1 Hz: ``MAV_TYPE_GENERIC``, ``MAV_AUTOPILOT_GENERIC``, system id
  ``--mavlink-sysid`` (default 1), component 1; ``custom_mode`` is the run's
  phase (:data:`PHASES`);
- ``SYS_STATUS`` 1 Hz (no sensors, no battery; ``errors_count1``: faults so far);
- ``ATTITUDE`` and ``LOCAL_POSITION_NED`` 10 Hz: the body pose with the world read
  as north-west-up (``x`` north, ``y`` west, ``z`` up), so NED is ``(x, -y, -z)``
  (:mod:`drone.mavlink_protocol`'s FLU/FRD conversion);
- ``MISSION_CURRENT`` 1 Hz: the top-level step's index, the number of steps and the
  mission state;
- ``STATUSTEXT`` for each step event and each fault (longer texts in MAVLink 2
  chunks);
- ``NAMED_VALUE_FLOAT`` 2 Hz: each attached wire's tension [N], named ``T_<wire>``
  (first 10 characters; ``T_winch<i>`` when two names would collide).

``COMMAND_LONG`` (each answered with ``COMMAND_ACK``): ``MAV_CMD_DO_PAUSE_CONTINUE``
(param1 0 pause, 1 continue), ``MAV_CMD_COMPONENT_ARM_DISARM`` with param1 0 (abort:
the operator's stop, as Ctrl-C), ``MAV_CMD_DO_FLIGHTTERMINATION`` with param1 1
(safe stop: the run fails), each queued for the executor
(:mod:`cubix_mission.mission.commands_queue`) and acknowledged ``ACCEPTED`` or
``DENIED`` (with a ``STATUSTEXT`` saying why) when it took it;
``MAV_CMD_REQUEST_MESSAGE`` / ``MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES`` answered;
anything else ``UNSUPPORTED``; bad parameters ``DENIED``. A retransmission of a
command still pending is not queued twice.

Signing (``--mavlink-key FILE``) as for the drone links (:mod:`drone.mavlink_signing`):
everything sent is signed, only correctly signed packets are read (none unsigned,
not even telemetry requests), stream timestamps persist next to the key
(``<key>.component-timestamps.json``) so replays stay refused across runs.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from drone.mavlink_endpoint import LoopbackMavlinkEndpoint
from drone.mavlink_protocol import frd_from_flu, mavlink2, rpy_frd_from_flu
from drone.mavlink_signing import load_signing_key
from drone.mavlink_signing_state import SigningState, default_state_path

__all__ = ["MavlinkComponent", "PHASES"]

log = logging.getLogger(__name__)
m = mavlink2

#: ``HEARTBEAT.custom_mode`` of each phase of the run
PHASES = {"starting": 0, "running": 1, "paused": 2, "stopped": 3, "finished": 4}
_PERIODS = {"heartbeat": 1.0, "status": 1.0, "pose": 0.1, "mission": 1.0, "tensions": 0.5}
_MAX_TEXTS = 64  #: STATUSTEXTs waiting at most (older ones are dropped)
_MAX_PENDING = 16  #: commands waiting for the executor at most
_SEVERITY = {"info": 6, "warning": 4, "error": 3, "fatal": 2}  # MAV_SEVERITY
_STEP_SEVERITY = {"failed": 3, "aborted": 4, "paused": 5, "resumed": 5, "retrying": 4}
_COMMANDS = {
    m.MAV_CMD_DO_PAUSE_CONTINUE: {0.0: "pause", 1.0: "resume"},
    m.MAV_CMD_COMPONENT_ARM_DISARM: {0.0: "abort"},
    m.MAV_CMD_DO_FLIGHTTERMINATION: {1.0: "safe_stop"},
}


class MavlinkComponent:
    """The run on MAVLink (module docstring).

    Args:
        url: ``udpin:127.0.0.1:PORT`` (0: any free port, read :attr:`port`) or
            ``udpout:127.0.0.1:PORT``.
        system_id: our MAVLink system id (1..255); component id 1.
        signing_key_file: a 32-byte key file (None: no signing).
        signing_state_file: stream timestamps (default next to the key).

    Raises:
        ConfigError: a URL off loopback, a bad id, an unreadable key.
    """

    def __init__(
        self,
        url: str,
        *,
        system_id: int = 1,
        signing_key_file: str | None = None,
        signing_state_file: str | None = None,
    ) -> None:
        from drone.errors import ConfigError

        if (
            isinstance(system_id, bool)
            or not isinstance(system_id, int)
            or not 1 <= system_id <= 255
        ):
            raise ConfigError(f"MAVLink system id must be an integer in 1..255, got {system_id!r}")
        key = state = None
        if signing_key_file is not None:
            key = load_signing_key(signing_key_file)
            path = signing_state_file or default_state_path(signing_key_file, "component")
            state = SigningState(path)
        self.system_id = system_id
        self.endpoint = LoopbackMavlinkEndpoint(
            url, source_system=system_id, source_component=1, signing_key=key,
            signing_state=state, what="--mavlink",
        )  # fmt: skip
        self.url = url
        self.queue = None  # the executor's CommandQueue (attach)
        self._ctx = None
        self._commands = None
        self._lock = threading.Lock()
        self._texts: deque[tuple[int, str]] = deque(maxlen=_MAX_TEXTS)
        self._acks: deque[tuple] = deque()
        self._pending: set[tuple[int, int, int]] = set()
        self._latest: tuple | None = None
        self._phase, self._step, self._steps, self._faults = "starting", 0, 0, 0
        self._text_id = 0
        self._due = dict.fromkeys(_PERIODS, 0.0)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self.handler_errors = 0  #: packets whose handling raised (counted, skipped)

    @property
    def port(self) -> int:
        return self.endpoint.port

    # -- life ------------------------------------------------------------------------------
    def attach(self, executor: Any) -> MavlinkComponent:
        """Serve ``executor``'s run: its commands queue, its state, its step count."""
        self.queue = executor.commands.queue
        self._commands = executor.commands
        self._ctx = executor.ctx
        self._steps = len(executor.mission.steps)
        return self

    def start(self) -> MavlinkComponent:
        self._thread = threading.Thread(target=self._loop, name="mavlink-component", daemon=True)
        self._thread.start()
        return self

    def finish(self, outcome: str) -> None:
        """The run ended (``succeeded`` / ``failed`` / ``stopped``): said once more."""
        with self._lock:
            self._phase = "finished" if outcome == "succeeded" else "stopped"
        self._text(6 if outcome == "succeeded" else 3, f"mission {outcome}")

    def close(self, linger: float = 0.3) -> None:
        """Send what is queued (at most ``linger`` s more), stop the thread, close the socket."""
        if self._thread is not None:
            end = time.monotonic() + linger
            while (self._texts or self._acks) and time.monotonic() < end:
                time.sleep(0.01)
            self._stop.set()
            self._thread.join(timeout=2.0)
            self._thread = None
        self.endpoint.close()

    # -- observer (the executor's thread) ---------------------------------------------------
    def on_step(self, event: Any) -> None:
        if event.parent is None:
            with self._lock:
                self._step = int(event.index)
                if event.status in ("started", "resumed"):
                    self._phase = "running"
                elif event.status == "paused":
                    self._phase = "paused"
        text = f"{event.name} {event.status}" + (f": {event.message}" if event.message else "")
        self._text(_STEP_SEVERITY.get(event.status, 6), text)

    def on_fault(self, fault: Any) -> None:
        with self._lock:
            self._faults += 1
        self._text(_SEVERITY.get(fault.severity, 3), f"{fault.kind}: {fault.message}")

    def on_tick(self, t: float) -> None:
        ctx = self._ctx
        if ctx is None:
            return
        # references only (each tick's state and command are new objects): the I/O
        # thread turns the latest into MAVLink at its own rate
        self._latest = (t, ctx.state, ctx.last_command, ctx.layout)
        commands, phase = self._commands, self._phase
        if getattr(ctx, "safe_stopped", False):
            self._phase = "stopped"
        elif commands is not None and phase in ("running", "paused"):
            self._phase = "paused" if commands.paused else "running"

    def _text(self, severity: int, text: str) -> None:
        self._texts.append((severity, text))

    # -- the I/O thread ---------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                for msg in self.endpoint.receive(0.02):
                    self._handle(msg)
                self._send_due(time.monotonic())
            except Exception as e:  # noqa: BLE001 - the loop outlives any input
                self.handler_errors += 1
                log.debug("mavlink component: %r", e)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "MISSION_REQUEST_LIST" and msg.target_system in (0, self.system_id):
            # the steps are not MAVLink mission items: an empty plan, so a ground
            # station's download on connect ends at once (MISSION_CURRENT has the step)
            mav = self.endpoint.mav
            mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)
            return
        if kind.startswith("PARAM_") and msg.target_system in (0, self.system_id):
            self._parameter(msg)
            return
        if kind != "COMMAND_LONG":
            return
        if msg.target_system not in (0, self.system_id) or msg.target_component not in (0, 1):
            return
        who = (msg.get_srcSystem(), msg.get_srcComponent(), int(msg.command))
        cmd = int(msg.command)
        if cmd in (m.MAV_CMD_REQUEST_MESSAGE, m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            wanted = msg.param1 if cmd == m.MAV_CMD_REQUEST_MESSAGE else 148
            ok = self._send_requested(wanted)
            self._ack(who, m.MAV_RESULT_ACCEPTED if ok else m.MAV_RESULT_DENIED)
            return
        choices = _COMMANDS.get(cmd)
        if choices is None:
            self._ack(who, m.MAV_RESULT_UNSUPPORTED)
            return
        name = choices.get(msg.param1) if math.isfinite(msg.param1) else None
        if name is None or self.queue is None:
            self._ack(who, m.MAV_RESULT_DENIED)
            why = "no run to command" if name is not None else f"param1 {msg.param1!r} not valid"
            self._text(4, f"{_cmd_name(cmd)}: {why}")
            return
        if who in self._pending:
            return  # a retransmission: the first one is being answered
        if len(self._pending) >= _MAX_PENDING:
            self._ack(who, m.MAV_RESULT_TEMPORARILY_REJECTED)
            return
        self._pending.add(who)

        def reply(accepted: bool, message: str, who=who, name=name) -> None:
            self._acks.append((who, accepted, f"{name}: {message}"))

        self.queue.submit(name, "mavlink", reply)

    def _parameter(self, msg: Any) -> None:
        """One read-only parameter, ``SYSID_THISMAV`` (REAL32): the list, a read by name
        or index 0, and a set (refused: the value is sent back unchanged)."""
        kind, name = msg.get_type(), b"SYSID_THISMAV"
        if kind == "PARAM_REQUEST_READ":
            asked = msg.param_id.encode() if isinstance(msg.param_id, str) else msg.param_id
            if msg.param_index != 0 and asked.rstrip(b"\0") != name:
                return  # no such parameter: no answer (the protocol's way)
        elif kind == "PARAM_SET":
            self._text(4, "parameters are read-only (the mission file sets the run)")
        elif kind != "PARAM_REQUEST_LIST":
            return
        real32 = m.MAV_PARAM_TYPE_REAL32
        self.endpoint.mav.param_value_send(name, float(self.system_id), real32, 1, 0)

    def _ack(self, who: tuple[int, int, int], result: int) -> None:
        self.endpoint.mav.command_ack_send(who[2], result, 0, 0, who[0], who[1])

    def _send_requested(self, msg_id: float) -> bool:
        if msg_id == 148:  # AUTOPILOT_VERSION
            mav = self.endpoint.mav
            caps = m.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            mav.autopilot_version_send(caps, 0, 0, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8, 0, 0, 0)
            return True
        senders = {0: "heartbeat", 1: "status", 30: "pose", 32: "pose", 42: "mission"}
        which = senders.get(int(msg_id)) if math.isfinite(msg_id) else None
        if which is None:
            return False
        self._due[which] = 0.0
        return True

    def _send_due(self, now: float) -> None:
        mav = self.endpoint.mav
        while self._acks:
            who, accepted, message = self._acks.popleft()
            self._pending.discard(who)
            self._ack(who, m.MAV_RESULT_ACCEPTED if accepted else m.MAV_RESULT_DENIED)
            self._text(6 if accepted else 4, message)
        while self._texts:
            self._send_text(*self._texts.popleft())
        with self._lock:
            phase, step, faults = self._phase, self._step, self._faults
        due = [k for k, t in self._due.items() if now >= t]
        for kind in due:
            self._due[kind] = now + _PERIODS[kind]
        if "heartbeat" in due:
            armed = m.MAV_MODE_FLAG_SAFETY_ARMED if phase in ("running", "paused") else 0
            state = {"running": m.MAV_STATE_ACTIVE, "paused": m.MAV_STATE_ACTIVE}.get(
                phase, m.MAV_STATE_EMERGENCY if phase == "stopped" else m.MAV_STATE_STANDBY
            )
            base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed
            mav.heartbeat_send(
                m.MAV_TYPE_GENERIC, m.MAV_AUTOPILOT_GENERIC, base, PHASES[phase], state
            )
        if "status" in due:
            errors = min(self.endpoint.bad_packets, 65535)
            mav.sys_status_send(0, 0, 0, 0, 65535, -1, -1, 0, errors, min(faults, 65535), 0, 0, 0)
        if "mission" in due:
            states = {"starting": 2, "running": 3, "paused": 4, "finished": 5, "stopped": 5}
            mav.mission_current_send(step, self._steps, states[phase], 1)
        if self._latest is None or not ({"pose", "tensions"} & set(due)):
            return
        try:
            snap = _snapshot(*self._latest)
        except Exception as e:  # noqa: BLE001 - a state being replaced: next time
            log.debug("mavlink snapshot failed: %r", e)
            return
        boot_ms = int(snap["t"] * 1000) & 0xFFFFFFFF
        if "pose" in due:
            mav.attitude_send(boot_ms, *snap["rpy_ned"], *snap["rates_frd"])
            mav.local_position_ned_send(boot_ms, *snap["position_ned"], *snap["velocity_ned"])
        if "tensions" in due:
            for name, value in snap["tensions"]:
                mav.named_value_float_send(boot_ms, name.encode(), value)

    def _send_text(self, severity: int, text: str) -> None:
        """One STATUSTEXT, or up to 4 chunks of 50 characters (MAVLink 2 ``id``/``chunk_seq``)."""
        data = text.encode("ascii", "replace")[:200]
        if len(data) <= 50:
            self.endpoint.mav.statustext_send(severity, data, 0, 0)
            return
        self._text_id = self._text_id % 65535 + 1
        for seq, start in enumerate(range(0, len(data), 50)):
            self.endpoint.mav.statustext_send(
                severity, data[start : start + 50], self._text_id, seq
            )


def _cmd_name(cmd: int) -> str:
    e = m.enums["MAV_CMD"].get(cmd)
    return e.name if e is not None else str(cmd)


def _snapshot(t: float, state: Any, command: Any, layout: Any) -> dict[str, Any]:
    """What the I/O thread sends, from a tick's state, command and wire layout."""
    from cubix_mission.spatial import matrix_from_quat_xyzw, rpy_from_matrix

    R = matrix_from_quat_xyzw(state.quat_xyzw)
    roll, pitch, yaw = (float(a) for a in rpy_from_matrix(R))
    rates_body = R.T @ np.asarray(state.angular_velocity_in_world, float)
    tensions: list[tuple[str, float]] = []
    out = None if command is None else command.control
    f = (
        None
        if out is None
        else (out.tension_final if out.tension_final is not None else out.tension_reference)
    )
    names = layout.names
    if f is not None and len(f) == len(names):
        seen: set[str] = set()
        for name, winch, value in zip(names, layout.winches, f, strict=True):
            label = f"T_{name}"[:10]
            label = f"T_winch{winch}" if label in seen else label
            seen.add(label)
            tensions.append((label, float(value)))
    return {
        "t": float(t),
        "rpy_ned": rpy_frd_from_flu(roll, pitch, yaw),
        "rates_frd": tuple(float(x) for x in frd_from_flu(rates_body)),
        "position_ned": tuple(float(x) for x in frd_from_flu(state.position_in_world)),
        "velocity_ned": tuple(float(x) for x in frd_from_flu(state.linear_velocity_in_world)),
        "tensions": tensions,
    }
