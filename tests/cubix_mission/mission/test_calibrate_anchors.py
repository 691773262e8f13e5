"""``calibrate_anchors`` on the MockBackend: the body follows its pose reference, and
the wires are tied to anchors 5 cm off the mission's (the truth the step must find)."""

from __future__ import annotations

import numpy as np
import pytest

from cubix_mission.errors import MissionError
from cubix_mission.mission.executor import RunOutcome
from cubix_mission.preflight import check_mission
from cubix_mission.schemas import topics

from .helpers import FRAME, FRAME_START, mission, run

TIE = "  - attach_anchor: {name: tie, wires: all}\n"
CALIBRATE = (
    "  - calibrate_anchors: {name: cal, around: {position: [0.0, 0.0, 0.3]}, step: 0.05,\n"
    "                        move_time: 1.0, settle: 0.1, average: 0.1}\n"
)
REFINE = CALIBRATE.replace("average: 0.1}", "average: 0.1, refine: true}")
MOVE = "  - move: {name: up, to: {position: [0.0, 0.0, 0.35]}, duration: 1.0, settle: 0.1}\n"


def offset_anchors(offsets: np.ndarray):
    """The body follows the reference; once tied, each wire's true anchor is moved."""

    def setup(backend, ex):
        backend.follow(lambda: ex.ctx.reference)
        done = []

        def script(b, t):
            if not done and len(b.anchors) == 8:
                for winch in range(8):
                    b.anchors[winch] = b.anchors[winch] + offsets[winch]
                done.append(True)

        backend.script(script)

    return setup


OFFSETS = np.random.default_rng(0).normal(size=(8, 3)) * 0.03


def test_it_finds_the_true_anchors_and_the_run_uses_them(tmp_path):
    steps = TIE + CALIBRATE + MOVE
    result, ev, backend, ex = run(
        tmp_path, steps, head=FRAME, setup=offset_anchors(OFFSETS), position=FRAME_START
    )
    assert result.outcome is RunOutcome.SUCCEEDED, result.message
    ctx = ex.ctx
    for name, wire in ctx.attached.items():
        truth = backend.anchors[wire.winch]
        nominal = ex.mission.wire(name).anchor_position
        # the mock's wires do not stretch, while the fit corrects the commanded tensions'
        # stretch f L / EA (up to ~1 mm): a bias of a few mm, against 5 cm before
        assert np.linalg.norm(wire.anchor_position - truth) < 0.004, name
        assert np.linalg.norm(nominal - truth) > 0.01, name
    # the controller's and the monitors' layout is the calibrated one
    calibrated = [ctx.attached[n].anchor_position for n in ctx.pose_controller.layout.names]
    np.testing.assert_allclose(ctx.pose_controller.layout.anchors_in_world, calibrated)
    np.testing.assert_allclose(ctx.layout.anchors_in_world, calibrated)
    assert ev.message("cal", "succeeded").startswith("8 anchors from 13 poses: largest correction")
    (topic, t, record), *_ = ctx.pending_messages  # the Events sink does not write them
    assert topic == topics.CALIBRATION and record["status"] == "calibrated"
    assert [w["name"] for w in record["wires"]] == sorted(
        ctx.attached, key=lambda n: ctx.attached[n].winch
    )


def test_poses_at_one_place_are_refused_and_the_nominal_anchors_kept(tmp_path):
    same = "{position: [0.0, 0.0, 0.0]}"
    steps = TIE + (
        "  - calibrate_anchors: {name: cal, around: {position: [0.0, 0.0, 0.3]}, settle: 0.1,\n"
        f"                        poses: [{same}, {same}, {same}, {same}]}}\n"
    )
    result, ev, backend, ex = run(
        tmp_path, steps, head=FRAME, setup=offset_anchors(OFFSETS), position=FRAME_START
    )
    assert result.outcome is RunOutcome.FAILED
    message = ev.message("cal", "failed")
    assert message.startswith("anchors not calibrated: the 4 poses do not determine 8 anchor(s)")
    assert "the Jacobian has rank 1 of 3" in message
    for name, wire in ex.ctx.attached.items():
        np.testing.assert_array_equal(wire.anchor_position, ex.mission.wire(name).anchor_position)
    record = ex.ctx.pending_messages[0][2]
    assert record["status"] == "refused" and len(record["wires"]) == 8


def test_a_wire_whose_readings_do_not_fit_fails_on_its_residuals(tmp_path):
    # wire 3 slips a little at every tick: its lengths fit no fixed anchor
    def setup(backend, ex):
        offset_anchors(OFFSETS)(backend, ex)
        inner = backend._script

        def script(b, t):
            inner(b, t)
            b.length_offsets[3] = 0.01 * np.sin(3.0 * t)

        backend.script(script)

    result, ev, _, ex = run(
        tmp_path, TIE + CALIBRATE, head=FRAME, setup=setup, position=FRAME_START
    )
    assert result.outcome is RunOutcome.FAILED
    message = ev.message("cal", "failed")
    assert "w3" in message and ("residuals above 2.0 mm RMS" in message or "1-sigma" in message)
    for name, wire in ex.ctx.attached.items():
        np.testing.assert_array_equal(wire.anchor_position, ex.mission.wire(name).anchor_position)


def test_a_refusal_after_fits_were_taken_up_puts_the_nominal_anchors_back(tmp_path):
    # w3 slips 2 cm at the 10th pose: the fits after the 4th to the 9th were in use,
    # the final one is refused on w3's residuals
    def setup(backend, ex):
        offset_anchors(OFFSETS)(backend, ex)
        inner = backend._script

        def script(b, t):
            inner(b, t)
            if t > 12.5:
                b.length_offsets[3] = 0.02

        backend.script(script)

    seen = []

    def spy(ex):
        original = ex.ctx.set_anchors

        def set_anchors(anchors, offsets):
            seen.append(dict(anchors))
            original(anchors, offsets)

        ex.ctx.set_anchors = set_anchors

    def both(backend, ex):
        setup(backend, ex)
        spy(ex)

    result, ev, _, ex = run(tmp_path, TIE + REFINE, head=FRAME, setup=both, position=FRAME_START)
    assert result.outcome is RunOutcome.FAILED
    assert "residuals above 2.0 mm RMS: w3" in ev.message("cal", "failed")
    assert len(seen) >= 3  # fits taken up, then the nominal anchors put back
    for name, wire in ex.ctx.attached.items():
        nominal = ex.mission.wire(name).anchor_position
        assert np.linalg.norm(seen[0][name] - nominal) > 0.01
        np.testing.assert_array_equal(wire.anchor_position, nominal)


def test_the_anchors_found_so_far_are_used_for_the_rest_of_the_excitation(tmp_path):
    # refine: after the 4th pose the fit is taken up: the later poses are flown on anchors near
    # the truth, not on the nominal ones 3-9 cm off
    in_use: list[tuple[float, float]] = []

    def setup(backend, ex):
        offset_anchors(OFFSETS)(backend, ex)
        inner = backend._script

        def script(b, t):
            inner(b, t)
            ctx = ex.ctx
            if len(ctx.attached) == 8 and len(b.anchors) == 8:
                truth = [b.anchors[ctx.attached[n].winch] for n in ctx.layout.names]
                err = np.linalg.norm(ctx.layout.anchors_in_world - truth, axis=1).max()
                in_use.append((t, float(err)))

        backend.script(script)

    result, ev, _, ex = run(
        tmp_path, TIE + REFINE + MOVE, head=FRAME, setup=setup, position=FRAME_START
    )
    assert result.outcome is RunOutcome.SUCCEEDED, result.message
    t_cal = [t for t, _ in in_use]
    errors = np.array([e for _, e in in_use])
    assert errors[0] > 0.03  # the nominal anchors at the start
    # per leg: 1 s move + 0.1 s settle + 0.1 s average; the 4th pose is sampled by the
    # end of leg 5 (the first leg goes to the centre), 6.0 s after the step starts
    start = t_cal[0]
    later = errors[np.array(t_cal) > start + 6.2]
    before = errors[np.array(t_cal) < start + 5.0]
    assert before.min() > 0.03 and later.max() < 0.006, (before.min(), later.max())


def test_too_few_poses_is_a_file_error(tmp_path):
    steps = (
        TIE + "  - calibrate_anchors: {poses: [{position: [0, 0, 0]}, {position: [0, 0, 0.01]}]}\n"
    )
    with pytest.raises(MissionError, match=r"calibrate_anchors\.poses: 2 poses: at least 4"):
        mission(tmp_path, steps, FRAME)


def test_preflight_checks_the_excitation_on_the_nominal_model(tmp_path):
    fast = TIE + (
        "  - calibrate_anchors: {name: cal, around: {position: [0.0, 0.0, 0.3]}, move_time: 0.3}\n"
    )
    report = check_mission(mission(tmp_path, fast, FRAME), samples=8)
    assert "above the winding speed" in report.steps[2].problems[0]
    before = "  - calibrate_anchors: {name: cal}\n"
    report = check_mission(mission(tmp_path, before, FRAME), samples=8)
    assert report.steps[1].problems == ["no wires attached: a move needs the pose controller"]


def test_max_tension_bounds_the_controller_during_the_step_only(tmp_path):
    steps = TIE + CALIBRATE.replace("average: 0.1}", "average: 0.1, max_tension: 60}") + MOVE
    seen = []

    def setup(backend, ex):
        offset_anchors(OFFSETS)(backend, ex)
        inner = backend._script

        def script(b, t):
            inner(b, t)
            if ex.ctx.pose_controller is not None:
                seen.append((ex.ctx.reference_step, ex.ctx.pose_controller.f_max, ex.ctx.f_max))

        backend.script(script)

    result, *_ = run(tmp_path, steps, head=FRAME, setup=setup, position=FRAME_START)
    assert result.outcome is RunOutcome.SUCCEEDED, result.message
    during = {(f, g) for step, f, g in seen if step == "cal"}
    after = {(f, g) for step, f, g in seen if step == "up"}
    assert during == {(60.0, 60.0)}
    assert len(after) == 1 and next(iter(after))[0] > 60.0


HIGH = "  - move: {name: high, to: {position: [0.0, 0.0, 0.6]}, duration: 2.0}\n"


def run_with_top_anchors_lowered(tmp_path, drop: float):
    """Calibrate, then move up to z = 0.6 m, with the frame's top anchors really ``drop``
    [m] lower than the mission says."""
    offsets = np.zeros((8, 3))
    offsets[4:, 2] = -drop
    return run(
        tmp_path, TIE + CALIBRATE + HIGH, head=FRAME, setup=offset_anchors(offsets),
        position=FRAME_START,
    )  # fmt: skip


def test_a_rest_of_the_mission_that_the_true_anchors_cannot_fly_is_refused(tmp_path):
    # the frame's top anchors are really 0.55 m lower (z = 0.45 m): calibrated around
    # z = 0.3 they are found, and the move up to z = 0.6 would put the body above them
    # (nothing pulls it up): the step fails before that move starts, keeping the found
    # anchors (the best knowledge of the site) for the safe stop
    result, ev, backend, ex = run_with_top_anchors_lowered(tmp_path, 0.55)
    assert result.outcome is RunOutcome.FAILED
    message = ev.message("cal", "failed")
    assert "but the rest of the mission is not flyable on them: step 2 high (move)" in message
    assert "wrench-infeasible" in message
    assert ("started", 1) not in ev.of("high")  # never started
    for wire in ex.ctx.attached.values():
        assert np.linalg.norm(wire.anchor_position - backend.anchors[wire.winch]) < 0.005
    # on the nominal anchors the same mission passes the preflight
    assert check_mission(mission(tmp_path, TIE + CALIBRATE + HIGH, FRAME), samples=8).flyable


def test_a_rest_without_margin_for_the_disturbance_box_is_said_and_flown(tmp_path):
    # top anchors 0.4 m lower (z = 0.6 m): at z = 0.6 the body can still be held
    # (gravity alone: flyable) but not against the preflight's +-10 N / 1 N m box
    result, ev, *_ = run_with_top_anchors_lowered(tmp_path, 0.4)
    assert result.outcome is RunOutcome.SUCCEEDED, result.message
    message = ev.message("cal", "succeeded")
    assert "keeps no margin for the preflight's disturbance box (flying on): step 2 high" in message
    assert ("succeeded", 1) in ev.of("high")


def test_the_rest_is_checked_while_the_body_holds_and_its_errors_reach_the_step(
    tmp_path, monkeypatch
):
    # the check runs in a thread while the control loop holds the centre for
    # CHECK_HOLD; what it raises is raised in the step (the run stops safely)
    import threading

    from cubix_mission.mission.steps import calibrate_anchors as module

    def check_rest(*args, **kwargs):
        assert threading.current_thread() is not threading.main_thread()
        raise RuntimeError("the check broke")

    monkeypatch.setattr(module, "check_rest", check_rest)
    result, ev, _, ex = run(
        tmp_path, TIE + CALIBRATE, head=FRAME, setup=offset_anchors(OFFSETS),
        position=FRAME_START,
    )  # fmt: skip
    assert result.outcome is not RunOutcome.SUCCEEDED
    assert "the check broke" in result.message
    (t0,) = [e[4] for e in ev.events if e[0] == "cal" and e[1] == "started"]
    t1 = max(e[4] for e in ev.events if e[0] == "cal")
    # 15 legs (to the centre, 13 poses, back) of 1 s and a 0.1 s settle each, and
    # 0.1 s averaging at each of the 13 poses
    flown = 15 * (1.0 + 0.1) + 13 * 0.1
    assert t1 - t0 == pytest.approx(flown + module.CHECK_HOLD, abs=0.05), (t0, t1)
