"""A simulated Tello SDK 2.0 endpoint on UDP loopback, backed by a velocity-mode drone.

:class:`SimTelloServer` listens for SDK text commands on ``host:port``, answers
them from that port as a Tello does, and, once in SDK mode, sends the state
string (:mod:`drone.tello` documents its fields, units and frames) at
``state_rate_hz`` to the commanding host's ``state_port``. One thread runs
the wall-clock loop: answer commands, apply rc / moves, step the drone
(``step_physics``), finish pending commands, send state, watch the 15 s
no-command auto-land (counted from the end of the last command; rc counts).

Replies (SDK semantics):

- before ``command``: nothing is answered (the Tello ignores it);
- ``takeoff`` / ``land``: ``ok`` when hovering at ``hover_height`` / on the
  ground; ``takeoff`` in flight or below 10 % battery, ``land`` on the ground:
  ``error ...``;
- ``up/down/left/right/forward/back x`` (x 20..500 cm), ``cw/ccw x`` (1..360 deg),
  ``speed x`` (10..100 cm/s): ``ok`` when done; out of range ``error Out of range``;
- ``rc a b c d``: no reply, each in -100..100 (else ``error Out of range``);
- ``emergency``: motors off, ``ok``; ``stop``: hover, ``ok``;
  ``streamon`` / ``streamoff``: ``ok`` (no video is produced);
- queries ``battery?``, ``speed?``, ``time?``, ``height?``, ``tof?``,
  ``baro?``, ``wifi?``, ``sdk?``, ``sn?``: the value;
- while a command is running, another (except rc, stop, emergency): ``error Busy``;
- anything else: ``unknown command: ...``.

Hostile input (the SDK says nothing; the simulated Tello chooses):

- it binds 127.0.0.1 only (another ``host`` is a :class:`ConfigError`), ignores
  datagrams from a non-loopback source, and checks its ports at construction
  (command port 0..65535, 0 = any free; state port 1..65535, 0 = not known yet);
- only the *controller*, the address that sent ``command`` first, is obeyed.
  Anyone else gets ``error Not the controlling client`` to every datagram
  (``command`` included), and nothing is done. A new client may take over by
  sending ``command`` only after the controller has been silent for
  ``client_timeout`` (15 s, the auto-land time: a flying drone has landed by then);
- a datagram from the controller that is not printable ASCII, or is longer
  than :data:`MAX_COMMAND_BYTES`, is answered ``error Not an ASCII command`` /
  ``error Command too long``; before ``command`` nothing is answered;
- an exception while handling a datagram or flying is caught and counted in
  :attr:`SimTelloServer.handler_errors` (logged at most every 5 s): the
  server thread never dies on input.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time

import numpy as np

from cubix_mission.errors import LinkError
from drone.loopback import check_port, is_loopback_source, loopback_host
from drone.rotation import matrix_from_yaw, rotate_by_yaw

__all__ = ["SimTelloServer", "MAX_COMMAND_BYTES", "command_text"]

log = logging.getLogger(__name__)

_MOVES = {"up": (0, 0, 1), "down": (0, 0, -1), "left": (0, 1, 0), "right": (0, -1, 0),
          "forward": (1, 0, 0), "back": (-1, 0, 0)}  # fmt: skip
_QUERIES = ("battery?", "speed?", "time?", "height?", "tof?", "baro?", "wifi?", "sdk?", "sn?")
MAX_COMMAND_BYTES = 256  #: longest SDK command accepted (the longest real one is ~60)
NOT_CONTROLLER = "error Not the controlling client"


class SimTelloServer:
    """Simulated Tello (module docstring).

    Args:
        drone: the flying body, a :class:`sim.drones.SimDrone` (the missions' model).
        host, port: where to listen for commands (``127.0.0.1`` only; port 0: any
            free one; read :attr:`port`).
        state_port: the client's state port, 1..65535 (0: set it after :meth:`start`).
        state_rate_hz: state string rate [Hz]; rate_hz: loop rate [Hz].
        auto_land_timeout: no command for this long in flight lands the drone [s].
        rc_full_scale [m/s], rc_yaw_full_scale [rad/s]: speed at rc 100.
        step_physics: step the drone in this loop; max_step: longest step [s].
        client_timeout: controller silence after which another client may send
            ``command`` and take over [s].

    Raises:
        ConfigError: a host other than loopback, or a port out of range.
    """

    def __init__(
        self,
        drone,
        host: str = "127.0.0.1",
        port: int = 8889,
        state_port: int = 8890,
        *,
        state_rate_hz: float = 10.0,
        rate_hz: float = 50.0,
        auto_land_timeout: float = 15.0,
        rc_full_scale: float = 1.0,
        rc_yaw_full_scale: float = math.radians(100.0),
        step_physics: bool = True,
        max_step: float = 0.05,
        client_timeout: float = 15.0,
    ) -> None:
        self.drone = drone
        self.host = loopback_host(host, "simulated Tello")
        self._port = check_port(port, "simulated Tello command port", allow_zero=True)
        self.state_port = state_port
        self.client_timeout = float(client_timeout)
        self.handler_errors = 0  #: datagrams or loop steps that raised (caught, counted)
        self.datagrams = 0  #: datagrams received (all of them)
        self.refused_datagrams = 0  #: from non-controllers, non-ASCII or too long
        self.foreign_datagrams = 0  #: from a non-loopback source (dropped)
        self._t_error_log = -math.inf
        self.state_rate_hz, self.rate_hz = float(state_rate_hz), float(rate_hz)
        self.auto_land_timeout = float(auto_land_timeout)
        self.rc_full_scale, self.rc_yaw_full_scale = float(rc_full_scale), float(rc_yaw_full_scale)
        self.step_physics, self.max_step = step_physics, float(max_step)
        self._sock: socket.socket | None = None

    def start(self) -> SimTelloServer:
        """Bind and start the loop thread."""
        if self._sock is not None:
            return self
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self._port))
        except OSError as e:
            sock.close()
            raise LinkError(f"simulated Tello cannot bind {self.host}:{self._port}: {e}") from e
        sock.settimeout(1.0 / self.rate_hz)
        self._sock = sock
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.sdk_mode = False
        self.client: tuple[str, int] | None = None
        self.t_client = -math.inf  # last datagram from the client
        self.speed = 0.5  # move speed [m/s] ("speed x" sets it in cm/s)
        self.pending: dict | None = None  # running command: kind, target, reply
        self.rc = (np.zeros(3), 0.0)
        self.t_command = time.monotonic()
        self.t_takeoff = math.nan
        self.commands_received = 0
        self.auto_landed = False
        self._thread = threading.Thread(target=self._loop, name="sim-tello", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop and close the socket (idempotent)."""
        if self._sock is None:
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sock.close()
        self._sock = None

    def __enter__(self) -> SimTelloServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def state_port(self) -> int:
        """The controller's state port (0: not known yet, no state is sent)."""
        return self._state_port

    @state_port.setter
    def state_port(self, value: int) -> None:
        port = check_port(value, "simulated Tello state port", allow_zero=True)
        self._state_port = port

    @property
    def port(self) -> int:
        """The command port actually bound."""
        if self._sock is None:
            raise LinkError("the simulated Tello is not started")
        return self._sock.getsockname()[1]

    # -- loop -------------------------------------------------------------
    def _loop(self) -> None:
        last = next_state = time.monotonic()
        while not self._stop.is_set():
            try:
                data, addr = self._sock.recvfrom(MAX_COMMAND_BYTES + 1)
            except TimeoutError:
                data = None
            except OSError:
                if self._stop.is_set():
                    return
                data = None  # e.g. ICMP port unreachable of a state datagram: keep serving
            with self._lock:
                try:
                    if data is not None:
                        self._on_datagram(data, addr)
                    now = time.monotonic()
                    if now - last >= 0.5 / self.rate_hz:
                        self._fly(now)
                        if self.step_physics:
                            self.drone.step(min(now - last, self.max_step))
                        last = now
                        self._finish_pending()
                    if self.sdk_mode and now >= next_state:
                        next_state = max(next_state + 1.0 / self.state_rate_hz, now)
                        if self._state_port:
                            self._send(self.state_string(), (self.client[0], self._state_port))
                except Exception as e:  # noqa: BLE001 (the server outlives any input)
                    self._count_error(e)

    def _count_error(self, e: BaseException) -> None:
        self.handler_errors += 1
        now = time.monotonic()
        if now - self._t_error_log >= 5.0:
            self._t_error_log = now
            log.warning("simulated Tello: %r (%d so far); serving on", e, self.handler_errors)

    def _send(self, text: str, addr) -> None:
        try:
            self._sock.sendto(text.encode("ascii", "replace"), addr)
        except OSError as e:
            log.debug("tello send to %s failed: %s", addr, e)

    def _on_datagram(self, data: bytes, addr) -> None:
        self.datagrams += 1
        if not is_loopback_source(addr):
            self.foreign_datagrams += 1
            return
        now = time.monotonic()
        text, problem = command_text(data)
        if self.client is not None and addr != self.client:
            silent = now - self.t_client > self.client_timeout
            if not (silent and text == "command"):
                self.refused_datagrams += 1
                self._send(NOT_CONTROLLER, addr)
                return
            log.info("simulated Tello: controller %s silent, %s takes over", self.client, addr)
        if not self.sdk_mode and text != "command":
            return  # before SDK mode a Tello answers nothing
        self.t_client = now
        if problem:
            self.refused_datagrams += 1
            self._send(f"error {problem}", addr)
            return
        self.commands_received += 1
        self.t_command = now
        reply = self._command(text, addr)
        if reply is not None:
            self._send(reply, addr)

    def _command(self, text: str, addr) -> str | None:  # noqa: C901 (one branch per SDK verb)
        d = self.drone
        words = text.split()
        verb = words[0] if words else ""
        if verb == "command":
            self.sdk_mode, self.client = True, addr
            return "ok"
        if verb == "rc":
            vals = _ints(words[1:], 4, -100, 100)
            if vals is None:
                return "error Out of range"
            a, b, c, yaw = vals
            s, sy = self.rc_full_scale / 100.0, self.rc_yaw_full_scale / 100.0
            self.rc = (np.array([b * s, -a * s, c * s]), -yaw * sy)
            return None
        if verb == "emergency":
            d.emergency()
            self.pending = None
            return "ok"
        if verb == "stop":
            self.pending, self.rc = None, (np.zeros(3), 0.0)
            return "ok"
        if verb in _QUERIES:
            return self._query(verb)
        if self.pending is not None:
            return "error Busy"
        if verb == "takeoff":
            if d.flying:
                return "error Already flying"
            if d.battery < 0.1:
                return "error Not enough battery"
            d.takeoff()
            self.t_takeoff, self.auto_landed = time.monotonic(), False
            self.pending = {"kind": "takeoff", "addr": addr}
            return None
        if verb == "land":
            if not d.flying:
                return "error Not flying"
            d.land()
            self.pending = {"kind": "land", "addr": addr}
            return None
        if verb in ("streamon", "streamoff"):
            return "ok"
        if verb == "speed":
            vals = _ints(words[1:], 1, 10, 100)
            if vals is None:
                return "error Out of range"
            self.speed = vals[0] / 100.0
            return "ok"
        if verb in _MOVES or verb in ("cw", "ccw"):
            lo, hi = (1, 360) if verb in ("cw", "ccw") else (20, 500)
            vals = _ints(words[1:], 1, lo, hi)
            if vals is None:
                return "error Out of range"
            if not d.flying:
                return "error Not flying"
            p, yaw, _ = d.odometry()
            self.pending = {"kind": verb, "addr": addr, "start": p.copy(), "yaw0": yaw,
                            "amount": vals[0]}  # fmt: skip
            self.rc = (np.zeros(3), 0.0)
            return None
        return f"unknown command: {text}"

    def _query(self, verb: str) -> str:
        d, s = self.drone, self.drone.state
        height = max(0.0, float(d.odometry()[0][2]))
        flight = 0 if math.isnan(self.t_takeoff) else int(time.monotonic() - self.t_takeoff)
        return {
            "battery?": f"{round(100 * d.battery)}",
            "speed?": f"{100 * self.speed:.1f}",
            "time?": f"{flight}s",
            "height?": f"{round(10 * height)}dm",
            "tof?": f"{round(1000 * height) + 100}mm",
            "baro?": f"{s.position_in_world[2]:.2f}",
            "wifi?": "90",
            "sdk?": "20",
            "sn?": "0TQZSIMULATED",
        }[verb]

    # -- flight -----------------------------------------------------------
    def _fly(self, now: float) -> None:
        d = self.drone
        if self.pending is not None:
            self.t_command = now  # the SDK's timer runs from the end of the current command
        elif d.flying and now - self.t_command > self.auto_land_timeout and not self.auto_landed:
            log.info("simulated Tello: no command for %.0f s, auto-landing", self.auto_land_timeout)
            self.auto_landed = True
            self.pending = None
            d.land()
        p = self.pending
        if p is None:
            d.set_velocity_command(*self.rc)
        elif p["kind"] in _MOVES:
            pos, yaw, _ = d.odometry()
            direction = np.array(_MOVES[p["kind"]], dtype=float)
            moved_body = matrix_from_yaw(-p["yaw0"]) @ (pos - p["start"])
            left = p["amount"] / 100.0 - float(direction @ moved_body)
            if left <= 0.01:
                p["done"] = True
                d.set_velocity_command(np.zeros(3), 0.0)
            else:
                d.set_velocity_command(direction * min(self.speed, 2.0 * left + 0.05), 0.0)
        elif p["kind"] in ("cw", "ccw"):
            yaw = d.odometry()[1]
            sign = -1.0 if p["kind"] == "cw" else 1.0  # clockwise is negative about z up
            p["turned"] = p.get("turned", 0.0) + sign * math.remainder(yaw - p["yaw0"], 2 * math.pi)
            p["yaw0"] = yaw
            left = math.radians(p["amount"]) - p["turned"]
            if left <= math.radians(1.0):
                p["done"] = True
                d.set_velocity_command(np.zeros(3), 0.0)
            else:
                rate = min(math.radians(90.0), 3.0 * left + 0.05)
                d.set_velocity_command(np.zeros(3), sign * rate)

    def _finish_pending(self) -> None:
        p, d = self.pending, self.drone
        if p is None:
            return
        done = p.get("done", False)
        if p["kind"] == "takeoff":
            # a Tello answers once it hovers; the drone takes velocity commands from then
            done = d.flying and d.phase == "fly"
        elif p["kind"] == "land":
            # on the ground with the motors stopped: touchdown ends the landing phase
            # (``flying`` is false already in the last millimetre of the descent)
            done = d.phase == "idle"
        if done:
            self.pending = None
            self._send("ok", p["addr"])

    def state_string(self) -> str:
        """The SDK 2.0 (EDU) state string of the drone now."""
        d, s = self.drone, self.drone.state
        p, yaw_odom, _ = d.odometry()
        v_body = rotate_by_yaw(s.velocity_in_world, -s.yaw_in_world)  # FLU
        vgx, vgy, vgz = (round(10 * x) for x in (v_body[0], -v_body[1], -v_body[2]))  # FRD [dm/s]
        height = max(0.0, float(p[2]))
        flight = 0 if math.isnan(self.t_takeoff) else int(time.monotonic() - self.t_takeoff)
        return (
            f"mid:-2;x:-200;y:-200;z:-200;mpry:0,0,0;pitch:{round(math.degrees(-s.pitch))};"
            f"roll:{round(math.degrees(s.roll))};yaw:{round(math.degrees(-yaw_odom))};"
            f"vgx:{vgx};vgy:{vgy};vgz:{vgz};templ:60;temph:63;tof:{round(100 * height) + 10};"
            f"h:{round(100 * height)};bat:{round(100 * d.battery)};"
            f"baro:{s.position_in_world[2]:.2f};"
            f"time:{flight};agx:0.00;agy:0.00;agz:-1000.00;\r\n"
        )


def _ints(words: list[str], n: int, lo: int, hi: int) -> list[int] | None:
    """``n`` integers in ``lo..hi``, or None."""
    if len(words) != n:
        return None
    try:
        vals = [int(w) for w in words]
    except ValueError:
        return None
    return vals if all(lo <= x <= hi for x in vals) else None


def command_text(data: bytes) -> tuple[str, str]:
    """``(text, problem)`` of one datagram: the stripped ASCII command, or a reason
    (``"Not an ASCII command"``, ``"Command too long"``) with empty text."""
    if len(data) > MAX_COMMAND_BYTES:
        return "", "Command too long"
    if not all(32 <= b < 127 or b in (9, 10, 13) for b in data):
        return "", "Not an ASCII command"
    return data.decode("ascii").strip(), ""
