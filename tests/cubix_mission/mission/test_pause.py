"""Pause, resume, abort and safe stop through the executor's command queue (MockBackend).

Commands are put on the queue at given run times by a backend script (as the
keyboard, the live view or the MAVLink component would from their threads), so the
runs are exact and cost no wall time.
"""

from __future__ import annotations

import numpy as np
import pytest

from cubix_mission.mission.context import ControlMode
from cubix_mission.mission.executor import RunOutcome
from cubix_mission.schemas import schema_problem, topic_definition, topics

from .helpers import FRAME, FRAME_START, run

MOVE = """  - attach_anchor: {name: tie, wires: all}
  - move: {name: up, to: {position: [0.0, 0.0, 0.2]}, duration: 0.5, settle: 0.1}
"""
TENSION = """  - attach_anchor: {name: tie, wires: all}
  - tension: {name: pull, targets: {w1: 30.0}, ramp: 0.4, hold: 0.1}
"""


def commands_at(plan, follow=True, replies=None):
    """A setup that puts ``(t, command)`` on the executor's queue when the run reaches t;
    the body follows the pose reference."""

    def setup(backend, ex):
        pending = sorted(plan)
        seen: list = []

        def script(b, t):
            ref = ex.ctx.reference
            speed = 0.0 if ref is None else float(np.abs(ref.linear_velocity).max())
            seen.append((t, b.position_in_world.copy(), speed))
            while pending and t >= pending[0][0] - 1e-9:
                _, name = pending.pop(0)
                reply = (
                    None if replies is None else (lambda ok, m, n=name: replies.append((n, ok, m)))
                )
                ex.commands.queue.submit(name, "test", reply)

        if follow:
            backend.follow(lambda: ex.ctx.reference)
        backend.script(script)
        ex.positions = seen

    return setup


def commands_logged(ex):
    return [m for topic, _, m in ex.ctx.pending_messages if topic == topics.COMMAND]


def test_a_paused_move_holds_then_resumes_and_ends_where_an_unpaused_one_does(tmp_path):
    plain, *_ = run(tmp_path, MOVE, head=FRAME, setup=commands_at([]), position=FRAME_START)
    replies: list = []
    plan = [(0.25, "pause"), (0.3, "pause"), (1.25, "resume")]
    result, ev, backend, ex = run(
        tmp_path, MOVE, head=FRAME, setup=commands_at(plan, replies=replies), position=FRAME_START
    )
    assert result.outcome is RunOutcome.SUCCEEDED, result.message
    np.testing.assert_allclose(backend.position_in_world, [0.0, 0.0, 0.2], atol=1e-9)
    assert ev.message("up", "succeeded") == "reached within 0.0 mm, 0.00 deg"
    up = [r for r in result.steps if r["name"] == "up"][0]
    base = [r for r in plain.steps if r["name"] == "up"][0]
    assert up["t_end"] - up["t_start"] == pytest.approx(
        base["t_end"] - base["t_start"] + 1.0, abs=0.015
    )
    # held still while paused: the reference stopped where it was
    during = [p for t, p, _ in ex.positions if 0.27 <= t <= 1.24]
    assert np.ptp(np.array(during), axis=0).max() < 1e-12
    assert max(v for t, _, v in ex.positions if 0.27 <= t <= 1.24) == 0.0  # a pose to hold
    assert max(v for t, _, v in ex.positions if 0.1 <= t <= 0.24) > 0.05  # was moving
    assert 0.02 < during[0][2] - FRAME_START[2] < 0.05  # mid-way up (0.07 m in all)
    assert [s for s, _ in ev.of("up")] == ["started", "paused", "resumed", "succeeded"]
    assert ev.message("up", "resumed") == "from test after 1.00 s"
    assert [(n, ok) for n, ok, _ in replies] == [
        ("pause", True),
        ("pause", False),
        ("resume", True),
    ]
    logged = commands_logged(ex)
    assert [(m["command"], m["accepted"], m["message"]) for m in logged] == [
        ("pause", True, "paused up"),
        ("pause", False, "already paused"),
        ("resume", True, "resumed up after 1.00 s"),
    ]
    definition = topic_definition(topics.COMMAND)
    assert all(schema_problem(definition, m) is None for m in logged)


def test_a_pause_stops_the_step_timeout(tmp_path):
    steps = MOVE.replace("settle: 0.1}", "settle: 0.1, timeout: 1.0}")
    plan = [(0.2, "pause"), (2.2, "resume")]
    result, ev, *_ = run(tmp_path, steps, head=FRAME, setup=commands_at(plan), position=FRAME_START)
    assert result.outcome is RunOutcome.SUCCEEDED, result.message


def test_a_paused_tension_ramp_holds_its_tension_and_resumes_the_ramp(tmp_path):
    wire = _first_wire(tmp_path)

    def ramp_of(plan):
        targets: list = []

        def setup(backend, ex):
            commands_at(plan, follow=False)(backend, ex)
            inner = backend._script

            def script(b, t):
                inner(b, t)
                if ex.ctx.mode is ControlMode.TENSION:
                    targets.append((round(t, 3), ex.ctx.tension_targets[wire]))

            backend.script(script)

        steps = TENSION.replace("w1", wire)
        result, ev, *_ = run(tmp_path, steps, head=FRAME, setup=setup, position=FRAME_START)
        assert result.outcome is RunOutcome.SUCCEEDED, result.message
        return targets, ev

    plain, _ = ramp_of([])
    targets, ev = ramp_of([(0.2, "pause"), (0.7, "resume")])
    held = [f for t, f in targets if 0.22 <= t <= 0.69]
    assert len(held) > 40 and max(held) - min(held) < 1e-12
    assert 10.0 < held[0] < 25.0  # mid-ramp (5 N to 30 N)
    # after the pause the ramp goes on where it stopped: what the unpaused ramp did 0.5 s
    # earlier, to the end
    before, after = dict(plain), dict(targets)
    for t in (0.25, 0.3, 0.35, 0.4):
        assert after[round(t + 0.5, 3)] == pytest.approx(before[t], abs=1e-9), t
    assert before[0.25] < before[0.3] < before[0.35] < 30.0
    assert [s for s, _ in ev.of("pull")] == ["started", "paused", "resumed", "succeeded"]


def _first_wire(tmp_path):
    from .helpers import mission

    return mission(tmp_path, MOVE, FRAME).wires[0].name


def test_a_pause_longer_than_the_limit_safe_stops(tmp_path):
    def setup(backend, ex):
        ex.commands.pause_limit = 0.5
        commands_at([(0.2, "pause")])(backend, ex)

    steps = MOVE.replace(
        "attach_anchor: {name: tie, wires: all}",
        "attach_anchor: {name: tie, wires: all, on_failure: continue}",
    )
    steps = steps.replace("settle: 0.1}", "settle: 0.1, retries: 2}")
    result, ev, _, ex = run(tmp_path, steps, head=FRAME, setup=setup, position=FRAME_START)
    assert result.outcome is RunOutcome.FAILED
    assert result.message.startswith("step up failed: paused for 0.5")
    assert "longer than the pause limit 0.5 s: safe stop" in result.message
    assert [s for s, _ in ev.of("up")] == ["started", "paused", "failed"]  # no retry
    kinds = [f.kind for f in result.faults]
    assert "pause_limit" in kinds and "safe_stop" in kinds
    assert ex.ctx.safe_stopped and ex.ctx.mode is ControlMode.BRAKE


def test_abort_mid_move_stops_the_run_and_safe_stop_fails_it(tmp_path):
    result, ev, _, ex = run(
        tmp_path,
        MOVE,
        head=FRAME,
        setup=commands_at([(0.2, "abort"), (0.3, "abort")]),
        position=FRAME_START,
    )
    assert result.outcome is RunOutcome.STOPPED
    assert result.message == "stopped: abort from test"
    assert [s for s, _ in ev.of("up")] == ["started", "aborted"]
    assert ex.ctx.safe_stopped
    result, ev, _, ex = run(
        tmp_path, MOVE, head=FRAME, setup=commands_at([(0.2, "safe_stop")]), position=FRAME_START
    )
    assert result.outcome is RunOutcome.FAILED
    assert result.message == "step up failed: safe stop commanded from test"
    assert ex.ctx.safe_stopped


def test_refusals_are_answered_and_logged(tmp_path):
    replies: list = []
    plan = [(0.0, "resume"), (0.2, "jump"), (0.2, "resume")]
    result, _, _, ex = run(
        tmp_path, MOVE, head=FRAME, setup=commands_at(plan, replies=replies), position=FRAME_START
    )
    assert result.outcome is RunOutcome.SUCCEEDED
    assert [(n, ok) for n, ok, _ in replies] == [
        ("resume", False),
        ("jump", False),
        ("resume", False),
    ]
    assert replies[1][2].startswith("unknown command")
    # after the run every command is refused at once
    late: list = []
    assert not ex.commands.queue.submit("pause", "test", lambda ok, m: late.append((ok, m)))
    assert late == [(False, "the run has ended")]


def _fake_drones(backend, ex):
    from types import SimpleNamespace

    from .test_drone_steps import FakeDrone

    for name in ("d_a", "d_b"):
        drone = FakeDrone(name, backend)
        drone.spec.guidance = ex.mission.drone(name).guidance
        drone.pilot.estimator_for = lambda tags: SimpleNamespace(tag_map=tags, last_fix_t=-1e9)
        ex.ctx.drones[name] = drone


def test_a_paused_deploy_hovers_its_drones_and_resumes_their_flights(tmp_path):
    from .helpers import DRONES
    from .test_drone_steps import DEPLOYS

    replies: list = []

    def setup(backend, ex):
        _fake_drones(backend, ex)
        plan = [(0.3, "pause"), (0.8, "resume"), (1.2, "abort")]
        commands_at(plan, follow=False, replies=replies)(backend, ex)

    result, ev, _, ex = run(tmp_path, DEPLOYS, head=DRONES, setup=setup)
    assert [(n, ok) for n, ok, _ in replies] == [("pause", True), ("resume", True), ("abort", True)]
    assert result.outcome is RunOutcome.STOPPED
    for name in ("d_a", "d_b"):
        flown = ex.ctx.drones[name].flown  # what the pilot was told to fly
        flight = flown[0]
        assert flight is not None and flown[1:3] == [None, flight], name  # hover, resume
        assert flown[3:] and not any(flown[3:])  # hover again: the step's end, the safe stop
    assert [s for s, _ in ev.of("deploy_both")] == ["started", "paused", "resumed", "aborted"]


def test_a_drone_taking_off_cannot_be_paused(tmp_path):
    from .helpers import DRONES
    from .test_drone_steps import DEPLOYS

    replies: list = []

    def setup(backend, ex):
        _fake_drones(backend, ex)
        commands_at([(0.1, "pause")], follow=False, replies=replies)(backend, ex)

    end = "  - hold: {name: end, duration: 0.1, timeout: 0.001}\n"
    steps = "  - takeoff: {name: up, drone: d_a}\n" + end + DEPLOYS
    run(tmp_path, steps, head=DRONES, setup=setup)
    assert replies == [("pause", False, "step up: a drone's takeoff cannot be paused")]


def test_a_pause_on_a_simulated_clock_is_paced_at_real_time(tmp_path):
    """A world running as fast as it computes (pacing 0) is held to the wall clock while
    paused, so the pause lasts on the wall clock what it lasts in run time."""
    pacing: list = []

    def setup(backend, ex):
        backend.real_time_pacing = 0.0  # a PacedClock now
        commands_at([(0.2, "pause"), (0.3, "resume")])(backend, ex)
        inner = backend._script

        def script(b, t):
            inner(b, t)
            pacing.append((t, b.real_time_pacing))

        backend.script(script)

    result, *_ = run(tmp_path, MOVE, head=FRAME, setup=setup, position=FRAME_START)
    assert result.outcome is RunOutcome.SUCCEEDED
    assert {p for t, p in pacing if 0.22 <= t <= 0.29} == {1.0}
    assert {p for t, p in pacing if t < 0.19 or t > 0.32} == {0.0}
