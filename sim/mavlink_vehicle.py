"""A simulated PX4-flavoured multicopter speaking MAVLink 2 on UDP loopback.

:class:`SimMavlinkVehicle` wraps a velocity-mode drone (:class:`sim.drones.SimDrone`, the
model the missions fly) and serves it as system 1 / component 1 so that
our :class:`drone.mavlink.MavlinkLink` and standard tools (MAVSDK, MAVProxy,
QGroundControl) take it for a vehicle. One thread runs a wall-clock loop at
``rate_hz``: read every pending packet, apply the flight mode, step the drone
by the elapsed time (bounded by ``max_step``), send the telemetry that is due.

Telemetry (default rates; ``MAV_CMD_SET_MESSAGE_INTERVAL`` changes them):
``HEARTBEAT`` 1 Hz (quadrotor, PX4, armed flag, PX4 custom mode),
``SYS_STATUS`` 2 Hz (sensor present/enabled/health and pre-arm bits, battery),
``ATTITUDE`` and ``LOCAL_POSITION_NED`` 30 Hz, ``GLOBAL_POSITION_INT`` 10 Hz,
``GPS_RAW_INT`` 2 Hz, ``EXTENDED_SYS_STATE`` 2 Hz, ``BATTERY_STATUS`` 1 Hz,
``HOME_POSITION`` 0.5 Hz, ``MISSION_CURRENT`` 1 Hz; ``AUTOPILOT_VERSION`` on request.

Frames: the vehicle's local NED frame is the drone's odometry frame turned by
:data:`drone.mavlink_protocol.F_FLU_FRD` (x along the heading at start-up,
"north" of a compass-less visual-odometry drone), so its position is the
drifting estimate, not the truth; global positions are that local position
on a flat earth around ``home`` (WGS-84 radius 6378137 m).

Modes (PX4 semantics): ``AUTO.LOITER`` (hold) at start; ``OFFBOARD`` only
while ``SET_POSITION_TARGET_LOCAL_NED`` arrives (refused with
``TEMPORARILY_REJECTED`` otherwise); a stream silent for ``COM_OF_LOSS_T``
switches to hold for ``SIM_OBL_HOLD_T``, then ``AUTO.LAND``; ``AUTO.TAKEOFF``
climbs to ``MIS_TAKEOFF_ALT``; ``AUTO.MISSION`` flies the uploaded mission
(:mod:`sim.mavlink_mission`) and ``AUTO.RTL`` returns home and lands
(:mod:`sim.mavlink_navigator`). Every ``COMMAND_LONG`` / ``COMMAND_INT`` gets a
``COMMAND_ACK``; unknown commands get ``UNSUPPORTED``, malformed ones (NaN,
inf, out-of-range ids, enums or intervals) ``DENIED``, and one whose handler
raises ``FAILED``.

Hostile input: the socket is on 127.0.0.1 only and telemetry goes only to
peers that sent a valid packet (:mod:`drone.mavlink_endpoint`). With a signing
key every unsigned or wrongly signed packet is dropped before it reaches the
vehicle, signatures are checked before timestamps, and the stream timestamps
are kept in ``signing_state_file`` so a replay is refused after a restart too
(:mod:`drone.mavlink_signing`, :mod:`drone.mavlink_signing_state`). An
exception in a message handler or in the flight step is caught, counted in
:attr:`SimMavlinkVehicle.handler_errors` / ``loop_errors`` and logged at most
every 5 s: the loop never stops on input.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from pathlib import Path

import numpy as np

from cubix_mission.errors import ConfigError, LinkError
from drone.loopback import parse_udp_url
from drone.mavlink_endpoint import LoopbackMavlinkEndpoint
from drone.mavlink_protocol import (
    F_FLU_FRD,
    Px4AutoMode,
    Px4MainMode,
    mavlink2,
    px4_custom_mode,
)
from drone.mavlink_signing import SigningKey
from drone.mavlink_signing_state import SigningState
from sim.mavlink_commands import DEFAULT_INTERVALS, CommandHandler
from sim.mavlink_mission import EARTH_RADIUS, MissionProtocol
from sim.mavlink_navigator import Navigator
from sim.mavlink_params import ParamTable, default_params

__all__ = ["SimMavlinkVehicle", "EARTH_RADIUS"]

log = logging.getLogger(__name__)
m = mavlink2

_SENSORS = (
    m.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | m.MAV_SYS_STATUS_SENSOR_3D_MAG
    | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | m.MAV_SYS_STATUS_SENSOR_GPS
    | m.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | m.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | m.MAV_SYS_STATUS_SENSOR_BATTERY
)


class SimMavlinkVehicle:
    """A simulated PX4 multicopter on a pymavlink connection (module docstring).

    Args:
        drone: the flying body (``arm``, ``disarm``, ``land``, ``emergency``,
            ``set_velocity_command``, ``step``, ``state``, ``odometry``,
            ``armed``, ``flying``, ``phase``, ``battery``).
        url: where to serve: ``udpin:127.0.0.1:0`` (wait for a client; read
            :attr:`port`) or ``udpout:127.0.0.1:14540`` (send to a ground
            station); loopback only, another host is a :class:`ConfigError`.
        signing_key: enforce MAVLink 2 signing with this key.
        signing_state_file: where the signing timestamps persist
            (:mod:`drone.mavlink_signing_state`; None: memory only, so a
            restarted vehicle cannot refuse replays of packets older than one minute).
        system_id, component_id: the vehicle's ids (1 / 1 like PX4).
        rate_hz: loop rate [Hz]; max_step: longest physics step [s].
        step_physics: step the drone in this loop (False when a world steps it).
        params: overrides of the parameter table (:mod:`sim.mavlink_params`).
        home: (lat [deg], lon [deg], alt AMSL [m]) of the start point.
    """

    def __init__(
        self,
        drone,
        url: str = "udpin:127.0.0.1:0",
        *,
        signing_key: SigningKey | None = None,
        signing_state_file: str | Path | None = None,
        system_id: int = 1,
        component_id: int = 1,
        rate_hz: float = 100.0,
        max_step: float = 0.05,
        step_physics: bool = True,
        params: dict[str, float] | None = None,
        home: tuple[float, float, float] = (47.397742, 8.545594, 488.0),
    ) -> None:
        parse_udp_url(url, "simulated MAVLink vehicle url")  # refuse bad URLs before start()
        for name, value in (("system_id", system_id), ("component_id", component_id)):
            if not 1 <= int(value) <= 255:
                raise ConfigError(f"MAVLink {name} must be in 1..255, got {value}")
        self.drone = drone
        self.url = url
        self.signing_key = signing_key
        self.signing_state_file = None if signing_state_file is None else Path(signing_state_file)
        self.handler_errors = 0  #: messages whose handler raised (answered FAILED if a command)
        self.loop_errors = 0  #: exceptions in the flight step or telemetry
        self._t_error_log = -math.inf
        self.system_id, self.component_id = int(system_id), int(component_id)
        self.rate_hz, self.max_step, self.step_physics = (
            float(rate_hz),
            float(max_step),
            step_physics,
        )
        self.param_overrides = dict(params or {})
        self.home = tuple(float(x) for x in home)
        self._conn = None
        self._thread: threading.Thread | None = None

    # -- lifecycle --------------------------------------------------------
    def start(self) -> SimMavlinkVehicle:
        """Open the socket and start the loop thread."""
        if self._conn is not None:
            return self
        self.params = ParamTable(default_params(self.system_id), self.param_overrides)
        state = None
        if self.signing_key is not None:
            state = SigningState(self.signing_state_file)
        try:
            conn = LoopbackMavlinkEndpoint(
                self.url,
                source_system=self.system_id,
                source_component=self.component_id,
                signing_key=self.signing_key,
                signing_state=state,
                what="simulated MAVLink vehicle url",
            )
        except OSError as e:
            raise LinkError(f"simulated vehicle cannot bind {self.url}: {e}") from e
        self._conn = conn
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.t0 = time.monotonic()
        self.main_mode, self.sub_mode = int(Px4MainMode.AUTO), int(Px4AutoMode.LOITER)
        self.setpoint: tuple[np.ndarray, float] = (np.zeros(3), 0.0)  # v body FLU, yaw rate FLU
        self.setpoint_yaw: float | None = None  # absolute yaw target in odom [rad]
        self.t_setpoint = -math.inf
        self.setpoints_received = 0
        self.takeoff_height = 0.0
        self.t_offboard_loss = math.nan
        self.t_touchdown = math.nan
        self.intervals = dict(DEFAULT_INTERVALS)
        self._next_send = {k: 0.0 for k in self.intervals}
        self.commands = CommandHandler(self)
        self.mission = MissionProtocol(self)
        self.navigator = Navigator(self)
        self._thread = threading.Thread(target=self._loop, name="sim-mavlink-vehicle", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop and close the socket (idempotent). The drone keeps its state."""
        if self._conn is None:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._conn.close()
        self._conn = None

    def __enter__(self) -> SimMavlinkVehicle:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def port(self) -> int:
        """Local UDP port (of ``udpin:...:0``, chosen by the OS)."""
        if self._conn is None:
            raise LinkError("the simulated vehicle is not started")
        return self._conn.port

    @property
    def endpoint(self) -> LoopbackMavlinkEndpoint:
        """The socket and its counters (``bad_packets``, ``foreign_datagrams``, peers)."""
        if self._conn is None:
            raise LinkError("the simulated vehicle is not started")
        return self._conn

    @property
    def mav(self):
        """The pymavlink encoder (loop thread only)."""
        return self._conn.mav

    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(
            self.main_mode, self.sub_mode if self.main_mode == Px4MainMode.AUTO else 0
        )

    def now(self) -> float:
        return time.monotonic() - self.t0

    # -- loop -------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        last = time.monotonic()
        while not self._stop.is_set():
            try:
                msgs = self._conn.receive(period)
            except Exception as e:  # noqa: BLE001 (the loop outlives any input)
                msgs = []
                self._count_error("loop_errors", "receive", e)
            for msg in msgs:
                with self._lock:
                    try:
                        self.commands.handle(msg)
                    except Exception as e:  # noqa: BLE001
                        self._count_error("handler_errors", msg.get_type(), e)
            now = time.monotonic()
            dt = now - last
            if dt >= period:
                last = now
                with self._lock:
                    try:
                        self.mission.tick(now - self.t0)
                        self._fly(now - self.t0)
                        if self.step_physics:
                            self.drone.step(min(dt, self.max_step))
                        self._send_due(now - self.t0)
                    except Exception as e:  # noqa: BLE001
                        self._count_error("loop_errors", "flight step", e)

    def _count_error(self, counter: str, where: str, e: BaseException) -> None:
        """Count an exception in ``counter``; log at most one every 5 s."""
        setattr(self, counter, getattr(self, counter) + 1)
        now = time.monotonic()
        if now - self._t_error_log >= 5.0:
            self._t_error_log = now
            log.warning(
                "simulated vehicle: %s raised %r (handler errors %d, loop errors %d); loop goes on",
                where,
                e,
                self.handler_errors,
                self.loop_errors,
            )

    def set_mode(self, main: int, sub: int = 0) -> None:
        if (main, sub) != (self.main_mode, self.sub_mode):
            log.info("mode %d.%d -> %d.%d", self.main_mode, self.sub_mode, main, sub)
        self.main_mode, self.sub_mode = int(main), int(sub)
        if main == Px4MainMode.AUTO and sub == Px4AutoMode.LAND:
            self.drone.land()

    def statustext(self, severity: int, text: str) -> None:
        self.mav.statustext_send(severity, text[:50].encode())

    def _fly(self, t: float) -> None:
        d, P = self.drone, self.params
        if self.main_mode == Px4MainMode.OFFBOARD:
            if t - self.t_setpoint > P["COM_OF_LOSS_T"]:
                self.statustext(m.MAV_SEVERITY_WARNING, "Offboard setpoints lost: hold, then land")
                self.t_offboard_loss = t
                self.set_mode(Px4MainMode.AUTO, Px4AutoMode.LOITER)
            else:
                v, r = self.setpoint
                if self.setpoint_yaw is not None:
                    r = 2.0 * math.remainder(self.setpoint_yaw - d.odometry()[1], 2.0 * math.pi)
                d.set_velocity_command(v, r)
                return
        if self.main_mode != Px4MainMode.AUTO:
            d.set_velocity_command(np.zeros(3), 0.0)
            return
        if self.sub_mode in (Px4AutoMode.MISSION, Px4AutoMode.RTL):
            self.navigator.fly(t)
        elif self.sub_mode == Px4AutoMode.TAKEOFF:
            left = self.takeoff_height - self.height()
            if left <= 0.03:
                self.set_mode(Px4MainMode.AUTO, Px4AutoMode.LOITER)
                d.set_velocity_command(np.zeros(3), 0.0)
            else:
                d.set_velocity_command([0.0, 0.0, min(P["MPC_TKO_SPEED"], 1.5 * left + 0.05)], 0.0)
        elif self.sub_mode == Px4AutoMode.LOITER:
            d.set_velocity_command(np.zeros(3), 0.0)
            hold = P["SIM_OBL_HOLD_T"]
            if not math.isnan(self.t_offboard_loss) and t - self.t_offboard_loss > hold:
                self.t_offboard_loss = math.nan
                self.statustext(m.MAV_SEVERITY_WARNING, "Offboard loss: landing")
                self.set_mode(Px4MainMode.AUTO, Px4AutoMode.LAND)
        if d.armed and not d.flying and self.sub_mode == Px4AutoMode.LAND:
            if math.isnan(self.t_touchdown):
                self.t_touchdown = t
            elif 0.0 <= P["COM_DISARM_LAND"] < t - self.t_touchdown:
                d.disarm()
        if not d.armed:
            self.t_touchdown = math.nan
            if self.sub_mode in (Px4AutoMode.LAND, Px4AutoMode.TAKEOFF, Px4AutoMode.RTL):
                self.set_mode(Px4MainMode.AUTO, Px4AutoMode.LOITER)

    def height(self) -> float:
        """Height above the start point from odometry [m]."""
        return float(self.drone.odometry()[0][2])

    # -- telemetry --------------------------------------------------------
    def landed_state(self) -> int:
        d = self.drone
        if not d.flying:
            return m.MAV_LANDED_STATE_ON_GROUND
        if self.main_mode == Px4MainMode.AUTO and self.sub_mode == Px4AutoMode.TAKEOFF:
            return m.MAV_LANDED_STATE_TAKEOFF
        if d.phase == "land":
            return m.MAV_LANDED_STATE_LANDING
        return m.MAV_LANDED_STATE_IN_AIR

    def heartbeat_fields(self) -> tuple[int, int, int, int, int]:
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
        base |= m.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.main_mode == Px4MainMode.AUTO:
            base |= m.MAV_MODE_FLAG_AUTO_ENABLED
        if self.drone.armed:
            base |= m.MAV_MODE_FLAG_SAFETY_ARMED
        status = m.MAV_STATE_ACTIVE if self.drone.armed else m.MAV_STATE_STANDBY
        if not math.isnan(self.t_offboard_loss):
            status = m.MAV_STATE_CRITICAL
        return m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, base, self.custom_mode, status

    def local_ned(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Position [m], velocity [m/s] and yaw [rad] in the local NED frame."""
        p, yaw, v = self.drone.odometry()
        return F_FLU_FRD @ p, F_FLU_FRD @ v, -yaw

    def global_position(self) -> tuple[int, int, int, int]:
        """lat, lon [deg 1e7], alt AMSL and relative [mm] (flat earth)."""
        p, _, _ = self.local_ned()
        lat0, lon0, alt0 = self.home
        lat = lat0 + math.degrees(p[0] / EARTH_RADIUS)
        lon = lon0 + math.degrees(p[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
        return (
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round((alt0 - p[2]) * 1e3)),
            int(round(-p[2] * 1e3)),
        )

    def battery_fields(self) -> tuple[int, int, int]:
        """Voltage [mV] (4S LiPo, 14.0-16.8 V), current [cA], remaining [%]."""
        frac = float(self.drone.battery)
        return int(14000 + 2800 * frac), 800 if self.drone.flying else 30, int(round(100 * frac))

    def _send_due(self, t: float) -> None:
        for msg_id, interval in self.intervals.items():
            if interval > 0.0 and t >= self._next_send[msg_id]:
                self._next_send[msg_id] = max(
                    self._next_send[msg_id] + interval, t + 0.5 * interval
                )
                self.send_message(msg_id)

    def send_message(self, msg_id: int) -> bool:
        """Send one message by id; False if this vehicle does not produce it."""
        mav, d, t_ms = self.mav, self.drone, int(1e3 * self.now()) & 0xFFFFFFFF
        if msg_id == 0:
            mav.heartbeat_send(*self.heartbeat_fields())
        elif msg_id == 1:
            health = _SENSORS | (
                m.MAV_SYS_STATUS_PREARM_CHECK if self.commands.arm_refusal() == "" else 0
            )
            mv, ca, pct = self.battery_fields()
            mav.sys_status_send(_SENSORS, _SENSORS, health, 200, mv, ca, pct, 0, 0, 0, 0, 0, 0)
        elif msg_id == 30:
            s = d.state
            roll, pitch, yaw = s.roll, -s.pitch, self.local_ned()[2]
            mav.attitude_send(t_ms, roll, pitch, yaw, 0.0, 0.0, -s.yaw_rate)
        elif msg_id == 32:
            p, v, _ = self.local_ned()
            mav.local_position_ned_send(t_ms, *map(float, p), *map(float, v))
        elif msg_id == 33:
            lat, lon, alt, rel = self.global_position()
            _, v, yaw = self.local_ned()
            hdg = int(round(math.degrees(yaw) * 100)) % 36000
            vx, vy, vz = (int(round(100 * x)) for x in v)
            mav.global_position_int_send(t_ms, lat, lon, alt, rel, vx, vy, vz, hdg)
        elif msg_id == 24:
            lat, lon, alt, _ = self.global_position()
            _, v, _ = self.local_ned()
            cog = int(round(math.degrees(math.atan2(v[1], v[0])) * 100)) % 36000
            vel = int(round(100 * math.hypot(v[0], v[1])))
            mav.gps_raw_int_send(
                int(1e6 * self.now()), m.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, 80, 120, vel, cog, 12
            )
        elif msg_id == 245:
            mav.extended_sys_state_send(m.MAV_VTOL_STATE_UNDEFINED, self.landed_state())
        elif msg_id == 147:
            mv, ca, pct = self.battery_fields()
            cells = [mv // 4] * 4 + [65535] * 6
            mav.battery_status_send(
                0,
                m.MAV_BATTERY_FUNCTION_ALL,
                m.MAV_BATTERY_TYPE_LIPO,
                32767,
                cells,
                ca,
                -1,
                -1,
                pct,
            )
        elif msg_id == 242:
            lat0, lon0, alt0 = self.home
            mav.home_position_send(
                int(lat0 * 1e7),
                int(lon0 * 1e7),
                int(alt0 * 1e3),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
            )
        elif msg_id == 148:
            self.commands.send_autopilot_version()
        elif msg_id == 42:
            self.mission.send_current()
        else:
            return False
        return True

    # -- test and CLI helpers ---------------------------------------------
    def snapshot(self) -> dict:
        """Mode, armed, flying and truth position, read under the loop's lock."""
        with self._lock:
            s = self.drone.state
            return {
                "main_mode": self.main_mode,
                "sub_mode": self.sub_mode,
                "armed": bool(self.drone.armed),
                "flying": bool(self.drone.flying),
                "position_in_world": s.position_in_world.copy(),
                "yaw_in_world": s.yaw_in_world,
                "setpoints_received": self.setpoints_received,
            }
