"""The telemetry writes one tick's messages with ``RunLogger.write_many``; any other logger
(the live view's, a test's) gets a ``write`` each: both give the same log. The per-tick
caches (winch mode names, clamp flags by winch) give what the plain conversions give."""

from __future__ import annotations

import math
import re
from types import SimpleNamespace

import numpy as np
from mcap.reader import make_reader

from cubix_mission.feasibility import tension_headroom
from cubix_mission.interfaces import WinchMode
from cubix_mission.log import RunLogger, run_metadata
from cubix_mission.mission.executor import Executor, RunOutcome
from cubix_mission.mission.mock_backend import MockBackend
from cubix_mission.mission.telemetry import Telemetry, _headroom
from cubix_mission.schemas.encoding import encode_message

from .mission.helpers import FRAME, FRAME_START, mission

STEPS = (
    "  - attach_anchor: {name: tie, wires: all, slack: 0.05}\n"
    "  - move: {name: up, to: {position: [0.0, 0.0, 0.14]}, duration: 0.2, settle: 0.02}\n"
)
WALL_CLOCK = re.compile(rb'"(solve_time_us|control_step_us)":[^,}]*')


class WriteOnly:
    """A logger with only ``write`` (as the live view's): no batching."""

    def __init__(self, logger: RunLogger) -> None:
        self.logger = logger

    def write(self, topic, t, message) -> None:
        self.logger.write(topic, t, message)


def _truth(backend: MockBackend, n: int):
    """A simulator's truth record of the mock's pose (``TruthSource.truth``)."""

    def truth() -> dict:
        state = backend.read()
        exits = [backend.exit_point(i).tolist() for i in range(n)]
        return {
            "t": backend.now(),
            "position_in_world": state.position_in_world.tolist(),
            "quat_xyzw": state.quat_xyzw.tolist(),
            "linear_velocity_in_world": [0.0, 0.0, 0.01],
            "angular_velocity_in_world": [0.0, -0.0, 0.0],
            "tensions": np.linspace(5.0, 90.0, n).tolist(),
            "unstretched_lengths": state.wire_lengths.tolist(),
            "attached": [True] * (n - 1) + [False],
            "broken": [False] * n,
            "anchors_in_world": [[1.0, 2, 3.0]] * (n - 1) + [None],
            "exit_points_in_world": exits,
            "payloads": {
                "box": {
                    "position_in_world": [0.0, 0.0, 0.1],
                    "quat_xyzw": [0, 0, 0, 1.0],
                    "hooked": 0,
                }
            },
        }

    return truth


def _log(tmp_path, name: str, wrap) -> list[tuple]:
    m = mission(tmp_path, STEPS, head=FRAME)
    backend = MockBackend(m.robot, position=FRAME_START, payloads=("box",))
    path = tmp_path / f"{name}.mcap"
    meta = run_metadata(
        mission_file="unit.yaml", mission_text=m.text, robot=m.robot,
        environment=m.environment, seed=0,
    )  # fmt: skip
    events = [{"t": 0.0, "kind": "wire_attached", "winch": 2}]
    with RunLogger(path, metadata=meta) as logger:
        telemetry = Telemetry(wrap(logger), m, _truth(backend, m.robot.num_winches), events)
        result = Executor(m, backend, backend, site=backend, telemetry=telemetry, drones={}).run()
    assert result.outcome is RunOutcome.SUCCEEDED
    with open(path, "rb") as f:
        return [
            (c.topic, msg.log_time, WALL_CLOCK.sub(rb'"\1":0', msg.data))
            for _, c, msg in make_reader(f).iter_messages(log_time_order=False)
        ]


def test_batched_and_message_by_message_telemetry_write_the_same_log(tmp_path):
    batched = _log(tmp_path, "batched", lambda logger: logger)
    each = _log(tmp_path, "each", WriteOnly)
    topics = {topic for topic, _, _ in batched}
    assert {"/cubix/state", "/cubix/wrench", "/cubix/tension", "/sim/truth", "/scene"} <= topics
    assert len(batched) > 200
    assert batched == each
    t = next(t for topic, t, _ in reversed(batched) if topic == "/cubix/wrench")
    scene = [topic for topic, t_msg, _ in batched if t_msg == t and topic in ("/scene", "/tf")]
    assert [topic for topic, t_msg, _ in batched if t_msg == t] == [
        "/cubix/state",
        "/cubix/current",
        "/cubix/reference",
        "/cubix/wrench",
        "/cubix/tension",
        "/sim/truth",  # after the control topics, as the log has always had it
        *scene,
    ]


def _telemetry() -> Telemetry:
    return Telemetry(
        SimpleNamespace(write=lambda *a: None),
        SimpleNamespace(log=SimpleNamespace(state_rate_hz=100.0, scene_rate_hz=10.0)),
    )


def test_mode_names_and_clamp_flags_are_the_plain_conversions():
    tel = _telemetry()
    tel._winches, tel._all_winches = list(range(4)), (0, 1, 2, 3)
    for modes in ([0, 1, 2, 3], [3, 3, 0, 1], [0, 1, 2, 3]):
        for array in (np.array(modes), np.array(modes, dtype=np.int32), modes):
            names = tel._mode_names(array)
            assert names == [WinchMode(m).name.lower() for m in modes]
    cmd = SimpleNamespace(currents=np.zeros(4), control=None)
    assert tel._clamped(SimpleNamespace(), cmd) == [False] * 4

    def flags(winches, clamped):
        ctx = SimpleNamespace(layout=SimpleNamespace(winches=winches))
        cmd = SimpleNamespace(currents=np.zeros(4), control=SimpleNamespace(clamped=clamped))
        return tel._clamped(ctx, cmd)

    assert flags((0, 1, 2, 3), np.array([True, False, False, True])) == [True, False, False, True]
    assert flags((1, 3), np.array([True, False])) == [False, True, False, False]
    assert flags((3, 0), np.array([True, True])) == [True, False, False, True]
    assert flags((0, 1, 2, 3), np.array([1.0, 0.0, 0.0, 2.0])) == [True, False, False, True]
    assert flags((0, 1, 2, 3), [False, True, True, False]) == [False, True, True, False]


def test_the_capacity_indicator_is_tension_headroom_to_the_bit():
    rng = np.random.default_rng(3)
    cases = [rng.uniform(-10.0, 200.0, size=n) for n in (1, 4, 8, 8, 8)]
    cases += [np.array([5.0, 5.0, 180.0]), np.array([0.0, -0.0, 3.0]), np.array([-0.0, 0.0])]
    cases += [np.array([1.0, np.inf]), np.array([np.nan, 1.0, 2.0]), np.array([1.0, np.nan])]
    cases += [np.array([np.inf, -np.inf]), np.array([3, 4], dtype=np.int64)]
    for f in cases:
        for f_min, f_max in ((5.0, 180.0), (0.0, 180.0), (-0.0, 50.0), (5.0, 0.0), (180.0, 5.0)):
            for lo, hi in ((f_min, f_max), (np.float64(f_min), f_max)):
                with np.errstate(all="ignore"):
                    expected = tension_headroom(f, lo, hi)
                    got = _headroom(f, lo, hi)
                assert encode_message({"c": got}) == encode_message({"c": expected}), (f, lo, hi)
                assert math.copysign(1.0, got) == math.copysign(1.0, expected)
