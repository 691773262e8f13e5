"""Guidance of a flying anchor: PID tracking in the pillar frame and the wrap flight.

Loop (paper Sec. III-B: on the robot's PC, commands to the drone over Wi-Fi),
at the drone's command rate (25 Hz by default):

1. the pose estimate in the pillar frame (:class:`drone.estimator.PillarEstimator`:
   tags fused with odometry);
2. the reference: a carrot on the path (:class:`PathFollower`) that advances at
   ``path_speed`` and slows down when the drone lags or a turn comes,
   ``d sigma / dt = v_path k_turn max(0, 1 - e / e_slow)``;
3. PID on the position error, with the path velocity as feedforward,

   .. math::

       v_{pillar} = v_{ff} + K_p e + K_i \\textstyle\\int e\\, dt, \\qquad
       e = p_{ref} - \\hat p,

   saturated (horizontal ``max_speed_xy``, vertical ``max_speed_z``; the
   integral is bounded and frozen while saturated), then rotated into the FLU
   body frame with the estimated heading, ``v_body = R_z(\\hat\\psi)^T v_pillar``;
4. yaw toward the pillar's axis so the camera keeps a tag in view,
   ``r = sat(K_psi wrap(psi_ref - psi))``.

:class:`WrapFlight` sequences approach (on the odometry prior until a tag is
seen: the paper's dashed lines), a search when no tag was seen on arrival,
the wrap of :func:`drone.wrap_path.plan_wrap` (or the unwrap of
:func:`drone.wrap_path.plan_unwrap`), and a short hold. It fails, with a
message saying why, when no tag is seen by the end of the search, or when the
tags stay out of sight longer than ``blind_timeout`` during the wrap.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from drone.errors import ConfigError
from drone.estimator import PillarEstimator
from drone.rotation import rotate_by_yaw
from drone.wrap_path import OffsetCurve, Path, Section, WrapPlan, plan_unwrap, plan_wrap

__all__ = [
    "GuidanceConfig",
    "Command",
    "PositionController",
    "PathFollower",
    "FlightPhase",
    "WrapFlight",
]


@dataclass(frozen=True)
class GuidanceConfig:
    """Gains, limits and timing of the guidance (SI).

    Attributes:
        command_rate_hz: command rate [Hz] (20-30 Hz, the Tello's Wi-Fi loop).
        kp: position gain [1/s]; ki: integral gain [1/s^2]; integral_limit [m s].
        kp_yaw: heading gain [1/s].
        max_speed_xy, max_speed_z: command limits [m/s].
        max_yaw_rate: [rad/s].
        path_speed: nominal speed along the path [m/s]; below the winch's payout
            speed (its no-load winding speed, 242 mm/s), since the wire's length
            grows about as fast as the drone flies round the pillar.
        slow_error: tracking error at which the carrot stops [m].
        arrive_tolerance: distance to a path's end that counts as arrived [m].
        approach_standoff: approach point's distance outside the wrap curve [m].
        departure: departure length along the wire's last segment [m].
        hold_time: hover at the end of a flight before it is done [s].
        search_time: hover and look for tags on arrival before failing [s].
        search_yaw: amplitude of the heading sweep while searching [rad].
        fix_timeout: a fix older than this does not count as "seeing the tags" [s].
        blind_timeout: no fix for this long during a wrap fails it [s].
    """

    command_rate_hz: float = 25.0
    kp: float = 1.2
    ki: float = 0.15
    integral_limit: float = 0.3
    kp_yaw: float = 2.0
    max_speed_xy: float = 0.5
    max_speed_z: float = 0.4
    max_yaw_rate: float = math.radians(60.0)
    path_speed: float = 0.2
    slow_error: float = 0.3
    arrive_tolerance: float = 0.12
    approach_standoff: float = 0.6
    departure: float = 0.3
    hold_time: float = 1.0
    search_time: float = 6.0
    search_yaw: float = math.radians(30.0)
    fix_timeout: float = 2.0
    blind_timeout: float = 10.0

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"GuidanceConfig.{name} must be finite and > 0, got {value}")
        if not 5.0 <= self.command_rate_hz <= 100.0:
            raise ConfigError(
                f"GuidanceConfig.command_rate_hz must be in [5, 100] Hz, got {self.command_rate_hz}"
            )


class Command(NamedTuple):
    """A velocity command: FLU body velocity (3,) [m/s], yaw rate [rad/s], guidance mode."""

    v_body: np.ndarray
    yaw_rate: float
    mode: str


class PositionController:
    """PI position control with velocity feedforward in the pillar frame (module docstring)."""

    def __init__(self, config: GuidanceConfig) -> None:
        self.config = config
        self.integral = np.zeros(3)

    def reset(self) -> None:
        self.integral[:] = 0.0

    def command(
        self,
        dt: float,
        position: np.ndarray,
        yaw: float,
        reference: np.ndarray,
        feedforward: np.ndarray,
        yaw_reference: float,
    ) -> tuple[np.ndarray, float]:
        """FLU body velocity [m/s] and yaw rate [rad/s] from pose and reference (pillar frame)."""
        c = self.config
        error = reference - position
        v = feedforward + c.kp * error + c.ki * self.integral
        speed_xy = math.hypot(v[0], v[1])
        saturated = speed_xy > c.max_speed_xy or abs(v[2]) > c.max_speed_z
        if speed_xy > c.max_speed_xy:
            v[:2] *= c.max_speed_xy / speed_xy
        v[2] = min(max(v[2], -c.max_speed_z), c.max_speed_z)
        if not saturated:
            self.integral = np.clip(self.integral + error * dt, -c.integral_limit, c.integral_limit)
        yaw_error = math.remainder(yaw_reference - yaw, 2.0 * math.pi)
        rate = min(max(c.kp_yaw * yaw_error, -c.max_yaw_rate), c.max_yaw_rate)
        return rotate_by_yaw(v, -yaw), rate


class PathFollower:
    """A carrot that moves along a path at ``path_speed``, slowing when the drone lags
    and before a turn: by ``((1 + t . t_ahead) / 2)^2`` (at least 0.15) with ``t_ahead``
    the tangent ``LOOK_AHEAD`` further on, so a right-angle turn is taken at a quarter
    of the speed and the first-order velocity response does not overshoot it."""

    LOOK_AHEAD = 0.25  #: [m]
    MIN_TURN_FACTOR = 0.15

    def __init__(self, path: Path, config: GuidanceConfig) -> None:
        self.path = path
        self.config = config
        self.sigma = 0.0

    @property
    def finished(self) -> bool:
        return self.sigma >= self.path.length - 1e-9

    def advance(self, dt: float, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Move the carrot and return its position (3,) and feedforward velocity (3,)."""
        c = self.config
        p_ref, here = self.path.sample(self.sigma)
        _, ahead = self.path.sample(self.sigma + self.LOOK_AHEAD)
        lag = float(np.linalg.norm(p_ref - position))
        turn = max(self.MIN_TURN_FACTOR, (0.5 * (1.0 + float(here @ ahead))) ** 2)
        rate = c.path_speed * turn * max(0.0, 1.0 - lag / c.slow_error)
        self.sigma = min(self.path.length, self.sigma + rate * dt)
        p_ref, tangent = self.path.sample(self.sigma)
        return p_ref, (0.0 if self.finished else rate) * tangent


class FlightPhase(enum.Enum):
    APPROACH = "approach"
    SEARCH = "search"
    WRAP = "wrap"
    UNWRAP = "unwrap"
    HOLD = "hold"
    DONE = "done"
    FAILED = "failed"


class WrapFlight:
    """Approach, wrap (or unwrap) and hold, around one pillar (module docstring).

    Args:
        estimator: the pillar-relative estimator (fed by the caller).
        config: guidance parameters.
        height: anchoring height [m].
        clearance: drone centre to the pillar faces on the wrap [m].
        robot_xy: (2,) the wire's origin (the robot's exit point) seen from
            above, in the pillar frame [m].
        direction: +1 counter-clockwise, -1 clockwise (seen from above).
        winding: target winding [rad] (turns x 2 pi + crossing).
        unwrap_of: a flown :class:`WrapPlan` to unwind instead (release).
    """

    def __init__(
        self,
        estimator: PillarEstimator,
        config: GuidanceConfig,
        *,
        height: float,
        clearance: float,
        robot_xy,
        direction: int = 1,
        winding: float = 2.0 * math.pi + math.radians(40.0),
        unwrap_of: WrapPlan | None = None,
    ) -> None:
        self.estimator = estimator
        self.config = config
        self.height = float(height)
        self.clearance = float(clearance)
        self.robot_xy = np.asarray(robot_xy, dtype=float)[:2]
        self.direction = int(direction)
        self.winding = float(winding)
        self.unwrap_of = unwrap_of
        self.section = Section.from_size(estimator.tag_map.size)
        self.controller = PositionController(config)
        self.phase = FlightPhase.APPROACH
        self.message = ""
        self.plan: WrapPlan | None = None
        self.follower: PathFollower | None = None
        self._t_phase: float | None = None
        self._t_last: float | None = None
        self._search_yaw = 0.0

    # ------------------------------------------------------------------ helpers
    def _seeing(self, t: float) -> bool:
        return t - self.estimator.last_fix_t <= self.config.fix_timeout

    def _enter(self, phase: FlightPhase, t: float) -> None:
        self.phase = phase
        self._t_phase = t

    def _approach_point(self) -> np.ndarray:
        if self.unwrap_of is not None:
            return np.asarray(self.unwrap_of.path.pieces[2][2], dtype=float)
        curve = self._curve()
        angle = math.atan2(self.robot_xy[1], self.robot_xy[0])
        xy, tangent = curve.point(curve.s_at_angle(angle))
        outward = np.array([tangent[1], -tangent[0]])  # right of the ccw tangent
        a = xy + self.config.approach_standoff * outward
        return np.array([a[0], a[1], self.height])

    def _start_path(self, path: Path) -> None:
        self.follower = PathFollower(path, self.config)

    @staticmethod
    def _facing(p: np.ndarray) -> float:
        return math.atan2(-float(p[1]), -float(p[0]))

    def shift_time(self, dt: float) -> None:
        """The flight was set aside ``dt`` [s] (the drone hovered: a paused mission): its
        phase clock and last tick move on by ``dt``, so it goes on where it was. The
        tags' last fix does not move: a drone that lost sight of them while hovering
        is as blind as it is."""
        if self._t_phase is not None:
            self._t_phase += dt
        if self._t_last is not None:
            self._t_last += dt

    # ------------------------------------------------------------------ the loop
    @property
    def done(self) -> bool:
        return self.phase in (FlightPhase.DONE, FlightPhase.FAILED)

    def update(self, t: float, position: np.ndarray, yaw: float) -> Command:
        """One guidance tick at time ``t`` with the estimated pose (pillar frame)."""
        dt = 0.0 if self._t_last is None else max(0.0, t - self._t_last)
        self._t_last = t
        if self._t_phase is None:
            self._t_phase = t
            start = np.asarray(position, float)
            if self.unwrap_of is not None:
                self.plan = plan_unwrap(self.unwrap_of, start)
                self._start_path(self.plan.path)
                self._enter(FlightPhase.UNWRAP, t)
            else:
                self._start_path(Path(self._curve(), (("line", start, self._approach_point()),)))
        if self.done:
            return Command(np.zeros(3), 0.0, self.phase.value)
        c = self.config
        if self.phase in (FlightPhase.WRAP, FlightPhase.UNWRAP) and not self._seeing(t):
            blind = t - max(self.estimator.last_fix_t, self._t_phase)
            if blind > c.blind_timeout:
                return self._fail(
                    f"lost sight of the tags of {self.estimator.tag_map.pillar} for "
                    f"{blind:.1f} s during the {self.phase.value} (limit {c.blind_timeout} s)"
                )
        follower = self.follower
        p_ref, v_ff = follower.advance(dt, position)
        yaw_ref = self._facing(p_ref)
        arrived = follower.finished and np.linalg.norm(p_ref - position) < c.arrive_tolerance
        if self.phase is FlightPhase.APPROACH and arrived:
            self._enter(FlightPhase.SEARCH, t)
        if self.phase is FlightPhase.SEARCH:
            if self._seeing(t):
                self.plan = plan_wrap(
                    self.section,
                    self.clearance,
                    self.height,
                    position,
                    self.robot_xy,
                    self.direction,
                    self.winding,
                    c.departure,
                )
                self._start_path(self.plan.path)
                self.controller.reset()
                self._enter(FlightPhase.WRAP, t)
            elif t - self._t_phase > c.search_time:
                return self._fail(
                    f"no AprilTag of {self.estimator.tag_map.pillar} seen during the approach "
                    f"({self.estimator.fixes} fixes, searched {c.search_time:.0f} s at the "
                    f"approach point): check the camera, the tag map and the pillar position"
                )
            else:
                phase = 2.0 * math.pi * (t - self._t_phase) / c.search_time
                yaw_ref += c.search_yaw * math.sin(2.0 * phase)
        elif self.phase in (FlightPhase.WRAP, FlightPhase.UNWRAP) and arrived:
            self._enter(FlightPhase.HOLD, t)
        elif self.phase is FlightPhase.HOLD and t - self._t_phase >= c.hold_time:
            self._enter(FlightPhase.DONE, t)
            return Command(np.zeros(3), 0.0, self.phase.value)
        v, rate = self.controller.command(dt, position, yaw, p_ref, v_ff, yaw_ref)
        return Command(v, rate, self.phase.value)

    def _curve(self) -> OffsetCurve:
        return OffsetCurve(self.section, self.clearance)

    def _fail(self, message: str) -> Command:
        self.phase = FlightPhase.FAILED
        self.message = message
        return Command(np.zeros(3), 0.0, self.phase.value)
