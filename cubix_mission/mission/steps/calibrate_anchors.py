"""``calibrate_anchors``: estimate the true anchors from encoder lengths and odometry.

The body moves under the pose controller through a short excitation set of poses
around a centre (by default the current pose; ``around`` moves there first),
rests ``settle`` at each, averages ``average`` seconds of odometry pose, encoder
lengths and commanded tensions, and fits each wire's anchor (and, with
``estimate_offsets``, its length offset) with
:func:`~cubix_mission.calibration.estimate_anchors`. On success the run context's
anchors and length offsets change (:meth:`RunContext.set_anchors`), so the
controller, the monitors and later steps' checks use them; the result goes to
``/cubix/calibration``. An anchor the poses cannot determine, or a fit whose
residuals exceed ``max_residual``, fails the step with the reason and keeps the
nominal anchors.

While it runs, the wire-length monitor does not judge the calibrated wires (their
anchors are what is in question: 5 cm off trips it within a few cm of motion);
the residuals of the fit take its place, and the wires are judged again after.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from cubix_mission.calibration import CalibrationError, estimate_anchors
from cubix_mission.mission.context import RunContext
from cubix_mission.mission.model import PoseSpec
from cubix_mission.mission.steps.base import Step, StepFailure, StepParams, StepStatus
from cubix_mission.mission.steps.checks import (
    no_pose_controller,
    unattached_wires,
    winding_speed_problem,
)
from cubix_mission.mission.steps.move import continuing_pose, pose_from_spec
from cubix_mission.mission.steps.parsing import ParseContext, all_set, pose, pose_of, wire_list
from cubix_mission.preflight import Disturbance, check_rest
from cubix_mission.preflight_path import check_path
from cubix_mission.schemas import topics
from cubix_mission.spatial import matrix_from_rpy
from cubix_mission.trajectory import Pose, Trajectory
from cubix_mission.yamlio import Reader

__all__ = ["CHECK_HOLD", "CHECK_SAMPLES", "CalibrateAnchorsStep", "default_excitation"]

#: how long the step holds the centre after the fit while the rest of the mission is
#: checked on the calibrated anchors (in a thread; the step waits for it after) [s]
CHECK_HOLD = 0.5
#: samples per spline of that check (the preflight's 60 took 1.4 s for frame_8wire)
CHECK_SAMPLES = 30


def default_excitation(step: float = 0.07, angle: float = np.radians(5.0)) -> tuple:
    """The centre, then ``+-step`` [m] along x, y, z and ``+-angle`` [rad] about them:
    13 ``(offset [m], rpy [rad])`` pairs. (The cube's corners at ``+-step`` were tried
    too: with 5 cm anchor errors the diagonal legs tripped the pose-error monitor.)"""
    out = [(np.zeros(3), np.zeros(3))]
    for axis in range(3):
        for sign in (1.0, -1.0):
            d = np.zeros(3)
            d[axis] = sign * step
            out.append((d, np.zeros(3)))
    for axis in range(3):
        for sign in (1.0, -1.0):
            r = np.zeros(3)
            r[axis] = sign * angle
            out.append((np.zeros(3), r))
    return tuple(out)


@dataclass(frozen=True)
class CalibrateAnchorsParams(StepParams):
    """Attributes:
    wires: the wires to calibrate (None: every attached wire).
    around: the centre of the excitation (None: the pose where the step starts).
    poses: ``(offset [m], rpy [rad])`` from the centre (``rpy_deg`` in YAML); default
        :func:`default_excitation` with ``step`` and ``angle``.
    move_time: duration of the spline to each pose [s].
    settle: rest at each pose before sampling [s].
    average: samples averaged at each pose over this long [s].
    max_tension: tension bound during the step [N] (None: the mission's).
    estimate_offsets: fit each wire's length offset too (needs large poses).
    max_residual: a wire's RMS residual above this fails the step [m].
    max_uncertainty: an anchor's worst 1-sigma above this fails the step [m] ...
    max_angle: ... unless it is within this angle seen from the body [rad] (a far
        anchor: :func:`~cubix_mission.calibration.estimate_anchors`).
    refine: from the 4th pose on, fly the rest of the excitation on the anchors the
        poses so far determine (:meth:`CalibrateAnchorsStep._refine`).
    noise_floor: the least residual spread taken for the uncertainty [m].
    """

    wires: tuple[str, ...] | None
    around: PoseSpec | None
    poses: tuple
    move_time: float
    settle: float
    average: float
    max_tension: float | None
    estimate_offsets: bool
    max_residual: float
    max_uncertainty: float
    max_angle: float
    noise_floor: float
    refine: bool

    @classmethod
    def parse(cls, p: Reader, ctx: ParseContext) -> CalibrateAnchorsParams | None:
        wires = None if p.raw("wires", "all") == "all" else wire_list(p, ctx)
        around = pose(p, "around", required=False)
        step = p.number("step", 0.07, lo=0.0, lo_open=True, hi=0.5, unit="m")
        angle = p.number("angle_deg", 5.0, lo=0.0, hi=45.0, unit="deg")
        poses = None
        if p.raw("poses", None) is not None:
            poses = []
            for vpath, vdata in p.items("poses"):
                spec = pose_of(p.sub(vpath, vdata))
                if spec is None:
                    return None
                poses.append((np.asarray(spec.position, float), np.asarray(spec.rpy, float)))
            if len(poses) < 4:
                p.error(f"{len(poses)} poses: at least 4 (3 unknowns per anchor)", "poses")
                poses = None
        elif step is not None and angle is not None:
            poses = default_excitation(step, float(np.radians(angle)))
        move_time = p.number("move_time", 1.0, lo=0.0, lo_open=True, hi=60.0, unit="s")
        settle = p.number("settle", 0.3, lo=0.0, hi=60.0, unit="s")
        average = p.number("average", 0.2, lo=0.0, lo_open=True, hi=60.0, unit="s")
        max_tension = p.number("max_tension", None, lo=ctx.f_min, hi=ctx.f_max, unit="N")
        estimate = p.boolean("estimate_offsets", False)
        max_res = p.number("max_residual", 0.002, lo=0.0, lo_open=True, hi=1.0, unit="m")
        max_unc = p.number("max_uncertainty", 0.01, lo=0.0, lo_open=True, hi=1.0, unit="m")
        max_angle = p.number("max_angle_deg", 1.0, lo=0.0, hi=10.0, unit="deg")
        floor = p.number("noise_floor", 2e-4, lo=0.0, lo_open=True, hi=0.1, unit="m")
        refine = p.boolean("refine", False)
        values = (poses, move_time, settle, average, estimate, max_res, max_unc, max_angle, floor)
        if not all_set(*values) or (p.raw("wires", "all") != "all" and wires is None):
            return None
        return cls(
            tuple(wires) if wires is not None else None, around, tuple(poses), move_time,
            settle, average, max_tension, bool(estimate), max_res, max_unc,
            float(np.radians(max_angle)), floor, bool(refine),
        )  # fmt: skip


def _targets(centre: Pose, poses) -> tuple[list[Pose], list[bool]]:
    """The excitation path from ``centre``: each pose in turn (an offset from ``centre``
    in world, rotations about its centre), then back to ``centre``; and whether each
    pose of the path is sampled. (Returning to the centre between poses was tried:
    twice the time, and the odometry's drift doubled the residuals.)"""
    path = [Pose(centre.position + d, matrix_from_rpy(r) @ centre.rotation) for d, r in poses]
    return [*path, centre], [True] * len(path) + [False]


class CalibrateAnchorsStep(Step):
    """Move through the excitation poses, fit the anchors, use them (module docstring)."""

    kind = "calibrate_anchors"
    Params = CalibrateAnchorsParams
    params: CalibrateAnchorsParams
    drives_body = True

    @classmethod
    def timeout_for(cls, params: CalibrateAnchorsParams) -> float:
        per_pose = params.move_time + params.settle + params.average
        return (len(params.poses) + 2) * per_pose + 10.0

    def least_duration(self) -> float:
        p = self.params
        legs = len(p.poses) + 1 + (p.around is not None)
        return legs * p.move_time + len(p.poses) * (p.settle + p.average) + CHECK_HOLD

    def preflight(self, plan, verdict) -> None:
        """The wires attached, then every spline of the excitation checked on the
        nominal model (winding speed, capacity margin, clearance) like a move."""
        p = self.params
        problem = no_pose_controller(plan.attached) or (
            unattached_wires(p.wires, plan.attached, self.kind) if p.wires else None
        )
        if problem:
            verdict.fail(problem)
            return
        if plan.pose is None and p.around is None:
            verdict.fail("starts where direct tension control left the robot: give `around`")
            return
        here = plan.pose if plan.pose is not None else pose_from_spec(p.around)
        centre = pose_from_spec(p.around) if p.around is not None else here
        layout = plan.layout()
        path = [here, *_targets(centre, p.poses)[0]]
        for a, b in zip(path[:-1], path[1:], strict=True):
            traj = Trajectory.between(a, b, p.move_time)
            problem = winding_speed_problem(traj, layout, plan.robot, p.move_time)
            if problem:
                verdict.fail(problem)
                return
            check_path(plan, traj, layout, verdict, max(8, plan.samples // 4))
            if verdict.problems:
                return
        plan.pose = centre

    def setup(self, ctx: RunContext) -> None:
        p = self.params
        problem = no_pose_controller(ctx.attached) or (
            unattached_wires(p.wires, ctx.attached, self.kind) if p.wires else None
        )
        if problem:
            raise StepFailure(problem)

    def start(self, ctx: RunContext) -> None:
        super().start(ctx)
        p = self.params
        here = continuing_pose(ctx)
        centre = pose_from_spec(p.around) if p.around is not None else here
        self.wires = list(p.wires or sorted(ctx.attached, key=lambda n: ctx.attached[n].winch))
        self.winches = [ctx.attached[n].winch for n in self.wires]
        # the excitation: to the centre (when away), then every pose, then back
        path, sampled = _targets(centre, p.poses)
        first = [centre] if p.around is not None else []
        self.path = [here, *first, *path]
        self.sampled = [False] * (1 + len(first)) + sampled
        self.leg = 0
        self._saved_taut = ctx.taut & set(self.wires)
        ctx.taut.difference_update(self.wires)  # module docstring: not judged meanwhile
        self._saved_f_max = None
        if p.max_tension is not None and p.max_tension < ctx.f_max:
            self._saved_f_max = ctx.f_max
            ctx.set_f_max(p.max_tension)
        if ctx.pose_controller is not None:
            ctx.pose_controller.reset()
        self.samples: list[tuple] = []
        self._nominal = np.array([ctx.attached[n].anchor_position for n in self.wires])
        self._offsets0 = [float(ctx.length_offsets.get(n, 0.0)) for n in self.wires]
        self.refined = 0
        self._check: _RestCheck | None = None
        self._begin_leg(ctx)

    def _begin_leg(self, ctx: RunContext) -> None:
        p = self.params
        t0 = ctx.clock.now()
        a, b = self.path[self.leg], self.path[self.leg + 1]
        self.traj = Trajectory.between(a, b, p.move_time, start_time=t0)
        self.t_sample = t0 + p.move_time + p.settle
        self.t_done = self.t_sample + (p.average if self.sampled[self.leg + 1] else 0.0)
        self._acc: list[tuple] = []
        ctx.set_pose_reference(self.traj.sample(t0), self.spec.name, self.traj)

    def shift_time(self, dt: float) -> None:
        super().shift_time(dt)
        self.traj = self.traj.with_start_time(self.traj.start_time + dt)
        self.t_sample += dt
        self.t_done += dt

    def update(self, ctx: RunContext) -> StepStatus:
        now = ctx.clock.now()
        ctx.set_pose_reference(self.traj.sample(now), self.spec.name, self.traj)
        if self._check is not None:  # holding at the centre while the rest is checked
            return StepStatus.RUNNING if now < self._check_until else self._checked(ctx)
        if now >= self.t_sample and self.sampled[self.leg + 1]:
            self._acc.append(self._sample(ctx))
        if now < self.t_done:
            return StepStatus.RUNNING
        if self._acc:
            self.samples.append(_average(self._acc))
            if self.params.refine and len(self.samples) >= 4 and any(self.sampled[self.leg + 2 :]):
                self._refine(ctx)
        self.leg += 1
        if self.leg + 1 < len(self.path):
            self._begin_leg(ctx)
            return StepStatus.RUNNING
        return self._finish(ctx)

    def _sample(self, ctx: RunContext) -> tuple:
        s = ctx.state
        names = ctx.layout.names
        f = np.full(len(self.wires), np.nan)
        out = None if ctx.last_command is None else ctx.last_command.control
        ref = None if out is None else out.tension_reference
        if ref is not None and len(ref) == len(names):
            by_name = dict(zip(names, np.asarray(ref, dtype=float), strict=True))
            f = np.array([by_name.get(n, np.nan) for n in self.wires])
        return (
            s.position_in_world.copy(),
            s.rotation.copy(),
            np.asarray(s.wire_lengths, dtype=float)[self.winches].copy(),
            f,
        )

    def _fit(self, ctx: RunContext):
        """:func:`estimate_anchors` on the poses sampled so far, from the anchors and
        offsets the step started with."""
        p = self.params
        P, R, E, F = (np.array([x[j] for x in self.samples]) for j in range(4))
        tensions = None if np.any(~np.isfinite(F)) else np.clip(F, 0.0, None)
        return estimate_anchors(
            ctx.robot.exit_points_in_body[self.winches], self._nominal, P, R, E,
            tensions=tensions, axial_stiffness=ctx.robot.wire.axial_stiffness,
            offsets=None if p.estimate_offsets else self._offsets0, names=self.wires,
            noise_floor=p.noise_floor, max_uncertainty=p.max_uncertainty,
            max_angle=p.max_angle,
        )  # fmt: skip

    def _refine(self, ctx: RunContext) -> None:
        """Between poses (``refine``): the anchors the poses so far determine, in use for
        the rest of the excitation. With anchors far enough off the later, rotated poses
        otherwise turn the body past the pose monitor's limit (three_trees, tree anchors
        10 cm off, the default drum damping, nominal seed 0: 6.2 deg against 5). Off by
        default: where the excitation flies anyway it does not make the anchors better
        (frame_8wire 5 cm off, seeds 0-2: worst anchor within 0.8 mm of the same) and
        lift_off tracked 0-1.3 mm worse. A fit the checks refuse changes nothing; the
        final fit starts again from the nominal anchors."""
        try:
            cal = self._fit(ctx)
        except CalibrationError:
            return
        if all(w.residual_rms <= self.params.max_residual for w in cal.wires):
            ctx.set_anchors(
                {w.name: w.anchor for w in cal.wires}, {w.name: w.offset for w in cal.wires}
            )
            self.refined += 1

    def _restore(self, ctx: RunContext) -> None:
        """The anchors and offsets the step started with (a refused final fit)."""
        if self.refined:
            ctx.set_anchors(
                dict(zip(self.wires, self._nominal, strict=True)),
                dict(zip(self.wires, self._offsets0, strict=True)),
            )

    def _finish(self, ctx: RunContext) -> StepStatus:
        p = self.params
        message = {"t": ctx.clock.now(), "step": self.spec.name, "num_poses": len(self.samples)}
        try:
            cal = self._fit(ctx)
        except CalibrationError as exc:
            partial = getattr(exc, "calibration", None)
            entries = [] if partial is None else [_entry(w) for w in partial.wires]
            self._log(ctx, {**message, "status": "refused", "message": str(exc), "wires": entries})
            self._restore(ctx)
            return self.fail(f"anchors not calibrated: {exc}")
        high = [w for w in cal.wires if w.residual_rms > p.max_residual]
        entries = [_entry(w) for w in cal.wires]
        if high:
            text = ", ".join(f"{w.name} {w.residual_rms * 1000:.1f} mm" for w in high)
            reason = (
                f"residuals above {p.max_residual * 1000:.1f} mm RMS: {text} (a slack or "
                "slipping wire, or an anchor that moves)"
            )
            self._log(ctx, {**message, "status": "refused", "message": reason, "wires": entries})
            self._restore(ctx)
            return self.fail(f"anchors not calibrated: {reason}")
        ctx.set_anchors(
            {w.name: w.anchor for w in cal.wires}, {w.name: w.offset for w in cal.wires}
        )
        worst = max(cal.wires, key=lambda w: np.linalg.norm(w.correction))
        text = (
            f"{len(cal.wires)} anchors from {len(self.samples)} poses: largest correction "
            f"{np.linalg.norm(worst.correction) * 1000:.1f} mm ({worst.name}), worst 1-sigma "
            f"{max(w.anchor_sigma_max for w in cal.wires) * 1000:.1f} mm, residual RMS "
            f"{cal.residual_rms * 1000:.2f} mm"
        )
        # the rest of the mission is checked on these anchors in a thread while the body
        # holds the centre: on hardware the control loop must not wait for it
        self._check = _RestCheck(ctx.mission, self.spec, {w.name: w.anchor for w in cal.wires})
        self._check_until = ctx.clock.now() + CHECK_HOLD
        self._result = (message, entries, text)
        return StepStatus.RUNNING

    def _checked(self, ctx: RunContext) -> StepStatus:
        """After the hold: the rest of the mission's verdict (:func:`_verdict`)."""
        message, entries, text = self._result
        failed, text = _verdict(self._check.result(), text)
        self._check = None
        self._log(ctx, {**message, "status": "calibrated", "message": text, "wires": entries})
        if failed:
            return self.fail(text)
        return self.succeed(text)

    def _log(self, ctx: RunContext, record: dict) -> None:
        ctx.pending_messages.append((topics.CALIBRATION, record["t"], record))

    def stop(self, ctx: RunContext, status: StepStatus) -> None:
        if getattr(self, "_saved_f_max", None) is not None:
            ctx.set_f_max(self._saved_f_max)
        ctx.taut.update(n for n in getattr(self, "_saved_taut", ()) if n in ctx.attached)


class _RestCheck:
    """The preflight of the rest of the mission on calibrated anchors, in a thread
    (:func:`~cubix_mission.preflight.check_rest`, :data:`CHECK_SAMPLES` per spline):
    first with the preflight's disturbance box, and when that fails, for the steps'
    own loads alone. :meth:`result` waits for it and re-raises what it raised."""

    def __init__(self, mission, spec, anchors: dict) -> None:
        self._out: tuple | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run, args=(mission, spec, anchors), name="calibration-check",
            daemon=True,
        )  # fmt: skip
        self._thread.start()

    def _run(self, mission, spec, anchors) -> None:
        try:
            boxed = check_rest(mission, spec, anchors, samples=CHECK_SAMPLES) or []
            bare = Disturbance(force=0.0, moment=0.0)
            loads = check_rest(mission, spec, anchors, bare, CHECK_SAMPLES) if boxed else []
            self._out = (boxed, loads or [])
        except BaseException as exc:  # handed to the step's thread by result()
            self._error = exc

    def result(self) -> tuple[list, list]:
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._out


def _verdict(checks: tuple[list, list], text: str) -> tuple[bool, str]:
    """The rest of the mission was checked on the nominal anchors; ``checks`` are its
    failed verdicts on the calibrated ones, with the disturbance box and for the steps'
    own loads (gravity, payloads) alone. Not flyable for its own loads fails the step;
    flyable, but without the preflight's margin for the box, is said and the run goes
    on (the nominal plan had that margin, the site has not). Returns (failed, the
    step's message)."""
    boxed, loads = checks
    if not boxed:
        return False, text
    v = (loads or boxed)[0]
    more = len(loads or boxed) - 1
    where = f"step {v.index} {v.name} ({v.kind}): {v.problems[0]}" + (
        f" (and {more} more steps)" if more else ""
    )
    if loads:
        return True, f"{text}; but the rest of the mission is not flyable on them: {where}"
    return False, (
        f"{text}; on them the rest of the mission keeps no margin for the preflight's "
        f"disturbance box (flying on): {where}"
    )


def _average(acc: list[tuple]) -> tuple:
    """The mean of a pose's samples (rotations: the nearest rotation to their mean)."""
    U, _, Vt = np.linalg.svd(np.mean([x[1] for x in acc], axis=0))
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return (
        np.mean([x[0] for x in acc], axis=0),
        R,
        np.mean([x[2] for x in acc], axis=0),
        np.mean([x[3] for x in acc], axis=0),
    )


def _entry(w) -> dict:
    return {
        "name": w.name,
        "anchor": w.anchor.tolist(),
        "anchor_nominal": w.anchor_nominal.tolist(),
        "anchor_sigma": w.anchor_sigma.tolist(),
        "anchor_sigma_max": float(w.anchor_sigma_max),
        "offset": float(w.offset),
        "offset_estimated": bool(w.offset_estimated),
        "offset_sigma": float(w.offset_sigma),
        "residual_rms": float(w.residual_rms),
        "residual_max": float(w.residual_max),
        "rank": int(w.rank),
    }
