"""``cubix-mission review RUN.mcap [--plots DIR [--format F] [--dpi N]] [--json] [--lenient]``.

The report and the command line.

The text report is printed from the same document as ``--json``
(:func:`~cubix_mission.review.summary.summarize`), in friendlier units (mm,
degrees); the JSON document is SI. With ``--json`` standard output holds the
JSON document only; notes (truncation, figures written) go to standard error.

Exit codes: 0 reviewed (whatever the run's outcome; with ``--lenient`` also an
invalid log, of which the messages that validate are reviewed), 2 bad input
(missing file, not MCAP, another tool's log, a newer log format, an unreadable
record, bad options, or a log that breaks its schemas, reviewed without ``--lenient``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from cubix_mission.errors import CubixError

__all__ = ["format_text", "to_json", "add_review_parser", "run_review"]

EXIT_OK, EXIT_BAD_INPUT = 0, 2


def _plain(value: Any) -> Any:
    """JSON-ready copy: numpy scalars to Python, NaN and infinities to None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def to_json(doc: dict[str, Any]) -> str:
    """The review document as indented, strictly valid JSON (no NaN)."""
    return json.dumps(_plain(doc), indent=2, allow_nan=False)


def _num(x: float | None, scale: float = 1.0, fmt: str = ".1f") -> str:
    return "-" if x is None else format(x * scale, fmt)


def _axes(stats: dict[str, float | None]) -> str:
    pos = " ".join(_num(stats[a], 1e3) for a in ("x", "y", "z"))
    rot = " ".join(_num(stats[a], 180.0 / math.pi, ".2f") for a in ("roll", "pitch", "yaw"))
    return f"{pos} mm / {rot} deg"


def _steps(doc: dict, out: list[str]) -> None:
    out.append("steps (tracking per axis: x y z [mm] / roll pitch yaw [deg])")
    for rec in doc["steps"]:
        start = "-" if rec["start"] is None else f"{rec['start']:8.3f}"
        dur = "-" if rec["duration"] is None else f"{rec['duration']:6.2f} s"
        attempt = f" (attempt {rec['attempt']})" if rec["attempt"] > 1 else ""
        out.append(
            f"  {rec['index']:>2} {rec['name']:<24} {rec['kind']:<15} {rec['status']:<10} "
            f"t={start:>8} {dur:>9}{attempt}"
        )
        if rec["message"]:
            out.append(f"       {rec['message']}")
        tr = rec.get("tracking")
        if tr:
            out.append(f"       rms {_axes(tr['rms'])}")
            out.append(f"       max {_axes(tr['max'])}")
        tr = rec.get("tracking_truth")
        if tr:
            out.append(f"       true rms {_axes(tr['rms'])}, max {_axes(tr['max'])}")
        for name, d in (rec.get("drones") or {}).items():
            out.append(f"       drone {name}: {_drone_line(d)}")


def _drone_line(d: dict) -> str:
    parts = [f"pillar {d['pillar'] or '?'}"]
    if d["winding_angle"] is not None:
        parts.append(f"winding {math.degrees(d['winding_angle']):.0f} deg ({d['turns']:.2f} turns)")
    if d["closest_approach"] is not None:
        parts.append(
            f"closest approach {d['closest_approach'] * 1e3:.0f} mm "
            f"at t={d['closest_approach_t']:.2f} s"
        )
    tag = d.get("tag")
    if tag:
        first = (
            "never" if tag["first_detection_t"] is None else f"t={tag['first_detection_t']:.2f} s"
        )
        parts.append(
            f"tag first seen {first}, {tag['frames_with_tag']}/{tag['frames']} frames, longest "
            f"without {tag['longest_without_tag']:.2f} s, "
            f"without tag {tag['time_without_tag']:.2f} s"
        )
    err = d.get("estimate_error")
    if err:
        parts.append(
            f"tag estimate error rms {err['position_rms'] * 1e3:.0f} mm, "
            f"max {err['position_max'] * 1e3:.0f} mm"
        )
    return "; ".join(parts)


def _tensions(doc: dict, out: list[str]) -> None:
    ten = doc["tensions"]
    if ten is None:
        return
    out.append(f"tensions [N] (f_min {ten['f_min']:g}, f_max {ten['f_max']:g}); times [s]")
    out.append("  wire        winch  final min    max   true min    max  on f_min  on f_max  slack")
    for w in ten["per_wire"]:
        winch = "-" if w["winch"] is None else str(w["winch"])
        out.append(
            f"  {w['wire']:<12}{winch:>5} {_num(w['final_min']):>10} {_num(w['final_max']):>6} "
            f"{_num(w['true_min']):>10} {_num(w['true_max']):>6} {w['time_on_f_min']:9.2f} "
            f"{w['time_on_f_max']:9.2f} {_num(w['slack_time'], fmt='.2f'):>6}"
        )
    merge = doc["settings"]["merge_gap"]
    high = [s for s in doc["saturation"] if s["bound"] == "f_max"]
    out.append(f"wires on f_max (gaps <= {merge:g} s merged): {len(high) or 'none'}")
    for s in high:
        out.append(
            f"  {s['wire']:<12} {s['start']:8.3f} - {s['end']:8.3f} s ({s['duration']:.2f} s)"
        )
    low = [s for s in doc["saturation"] if s["bound"] == "f_min"]
    if low:
        out.append("wires on f_min: intervals, longest")
        for name in ten["wires"]:
            mine = [s for s in low if s["wire"] == name]
            if mine:
                top = max(mine, key=lambda s: s["duration"])
                out.append(
                    f"  {name:<12} {len(mine):4d}, longest {top['duration']:.2f} s "
                    f"({top['start']:.2f} - {top['end']:.2f} s)"
                )


def _wrench(doc: dict, out: list[str]) -> None:
    un = doc["unrealised_wrench"]
    if un is None:
        return
    out.append(
        f"reference wrench not realised (residual > {un['threshold_force']:g} N or "
        f"> {un['threshold_torque']:g} N m): {len(un['intervals']) or 'none'}; max residual "
        f"{_num(un['max_residual_force'], fmt='.3g')} N, "
        f"{_num(un['max_residual_torque'], fmt='.3g')} N m"
    )
    for iv in un["intervals"]:
        wires = ", ".join(iv["wires_on_f_max"]) or "none"
        out.append(
            f"  {iv['start']:8.3f} - {iv['end']:8.3f} s ({iv['duration']:.2f} s): max "
            f"{iv['max_residual_force']:.2f} N, {iv['max_residual_torque']:.3f} N m; "
            f"wires on f_max: {wires}"
        )


def _problems(doc: dict, out: list[str]) -> None:
    v = doc.get("validation")
    if not v or v["valid"]:
        return
    skipped = sum(v["skipped_messages"].values())
    listed = len(v["problems"])
    more = f", the first {listed} listed" if listed < v["problem_count"] else ""
    verdict = "INVALID" if doc["outcome"] == "invalid" else "INVALID, reviewed with --lenient"
    out.append(
        f"log {verdict}: {v['problem_count']} problem(s){more}; "
        f"{skipped} message(s) left out of the review"
    )
    for p in v["problems"]:
        when = "" if p["t"] is None else f" at t={p['t']:.6f} s"
        out.append(f"  {p['topic']}{when}, field {p['field']}: {p['message']}")


def format_text(doc: dict[str, Any]) -> str:
    """The terminal summary of a review document."""
    log, mission = doc["log"], doc["mission"]
    out = [f"{mission['name'] or '?'}: {doc['outcome'].upper()} - {doc['outcome_message']}"]
    last = log["last_time"]
    span = "no messages" if last is None else f"{last:.3f} s of run time"
    if log["truncated"]:
        note = f" ({log['recovery_note']})" if log["recovery_note"] else ""
        out.append(
            f"log {log['path']}: TRUNCATED - no whole footer; recovered {span}, "
            f"up to t={last or 0.0:.3f} s{note}"
        )
    else:
        out.append(f"log {log['path']}: complete, {span}")
    _problems(doc, out)
    if doc["outcome"] == "invalid":
        return "\n".join(out)
    out.append(
        f"mission file {mission['file']}, backend {mission['backend']}, seed {mission['seed']}, "
        + (f"plant {mission['reality']}, " if mission.get("reality") else "")
        + f"cubix-mission {mission['software_version']}, started {mission['start_wall_time']}"
    )
    _steps(doc, out)
    if doc["faults"]:
        out.append("faults")
        for f in doc["faults"]:
            out.append(
                f"  t={f['t']:8.3f} s {f['severity']:<7} {f['kind']} ({f['source']}): "
                f"{f['message']}"
            )
    else:
        out.append("faults: none")
    if doc["tracking"]:
        tr = doc["tracking"]
        out.append(
            f"tracking, all {tr['samples']} pose-control ticks: x y z [mm] / roll pitch yaw [deg]"
        )
        out.append(f"  rms {_axes(tr['rms'])}")
        out.append(
            f"  max {_axes(tr['max'])}; largest position error "
            f"{tr['max_position_error'] * 1e3:.1f} mm at t={tr['max_position_error_t']:.2f} s"
        )
    tr = doc["tracking_truth"]
    if tr:
        out.append(f"  true pose (simulator): rms {_axes(tr['rms'])}")
        out.append(
            f"  true pose (simulator): max {_axes(tr['max'])}; largest position error "
            f"{tr['max_position_error'] * 1e3:.1f} mm at t={tr['max_position_error_t']:.2f} s"
        )
    est = doc["estimate_error"]
    if est:
        out.append(
            f"pose estimate vs simulator truth: position rms {est['position_rms'] * 1e3:.2f} mm, "
            f"max {est['position_max'] * 1e3:.2f} mm; rotation max "
            f"{math.degrees(est['rotation_max']):.2f} deg"
        )
    for cal in doc.get("calibration", []):
        out.append(f"calibration {cal['step']} at t={cal['t']:.2f} s: {cal['status']}: "
                   f"{cal['message']}")  # fmt: skip
        for w in cal["wires"]:
            line = (
                f"  {w['name']}: moved {w['shift'] * 1e3:.1f} mm, 1-sigma "
                f"{w['sigma_max'] * 1e3:.1f} mm, residual rms {w['residual_rms'] * 1e3:.2f} mm"
            )
            if w["error"] is not None:
                line += (
                    f"; off the true anchor {w['error'] * 1e3:.1f} mm "
                    f"(nominal {w['error_nominal'] * 1e3:.1f} mm)"
                )
            out.append(line)
    _tensions(doc, out)
    _wrench(doc, out)
    for d in doc["drones"]:
        out.append(f"drone {d['name']}: {_drone_line(d)}")
    timing = doc["timing"]
    solve = timing["solve_time_us"]
    step = timing["control_step_us"]
    line = "timing: control step not logged"
    if step:
        line = (
            f"timing: control step median {step['median']:.0f} us, p99 {step['p99']:.0f} us"
            f" ({step['samples']} logged)"
        )
    if solve:
        line += f"; tension solve median {solve['median']:.0f} us, p99 {solve['p99']:.0f} us"
    if timing["real_time_factor"] is not None:
        line += (
            f"; real-time factor ~{timing['real_time_factor']:.2f} "
            f"(wall {timing['wall_time']:.1f} s from the file's times)"
        )
    out.append(line)
    return "\n".join(out)


# -- command line ----------------------------------------------------------------------------


def add_review_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``review`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("review", help="summarise a run log and draw its figures")
    p.add_argument("log", type=Path, help="MCAP run log (also a truncated one)")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write the figures into DIR")
    p.add_argument(
        "--format",
        dest="formats",
        action="append",
        type=_formats,
        metavar="F",
        help="figure format(s): png, svg; repeat or separate by commas (default png)",
    )
    p.add_argument(
        "--dpi", type=_dpi, default=150, metavar="N", help="resolution of PNG figures (default 150)"
    )
    p.add_argument("--json", action="store_true", help="print the JSON document only")
    p.add_argument(
        "--layout",
        type=Path,
        metavar="OUT.json",
        help="write a Foxglove layout for this run's drones, wires and topics",
    )
    p.add_argument(
        "--lenient",
        action="store_true",
        help="review an invalid log: leave out what breaks its schemas and list it (exit 0)",
    )
    p.add_argument(
        "--residual-force",
        type=float,
        default=2.0,
        metavar="N",
        help="unrealised-wrench force threshold [N]",
    )
    p.add_argument(
        "--residual-torque",
        type=float,
        default=0.25,
        metavar="NM",
        help="... torque threshold [N m]",
    )
    p.add_argument(
        "--merge-gap",
        type=float,
        default=0.1,
        metavar="S",
        help="merge intervals closer than S [s]",
    )
    p.add_argument(
        "--tag-gap",
        type=float,
        default=0.5,
        metavar="S",
        help="drone tag gaps longer than S count [s]",
    )
    return p


def _write_layout(reader, path: Path) -> Path:
    from cubix_mission.review.layout import run_layout

    try:
        path.write_text(json.dumps(run_layout(reader), indent=1) + "\n")
    except OSError as e:
        raise CubixError(f"cannot write the layout {path}: {e}") from e
    return path


def _formats(text: str) -> list[str]:
    from cubix_mission.review.figures import FORMATS

    out = [f.strip().lower() for f in text.split(",") if f.strip()]
    bad = [f for f in out if f not in FORMATS]
    if bad or not out:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a figure format; choose from {', '.join(FORMATS)} (e.g. png,svg)"
        )
    return out


def _dpi(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 10 <= value <= 1200:
        raise argparse.ArgumentTypeError(f"{text!r}: the dpi must be an integer 10..1200, e.g. 150")
    return value


def run_review(args: argparse.Namespace) -> int:
    """Run ``review`` with parsed arguments; returns the exit code."""
    try:
        return _review(args)
    except CubixError as e:
        print(f"error: {e}", file=sys.stderr)
    except Exception as e:  # a bug the hostile-log tests did not find: no traceback either
        print(
            f"error: internal error while reviewing {args.log} ({type(e).__name__}: {e}); "
            "please report it with the log",
            file=sys.stderr,
        )
    return EXIT_BAD_INPUT


def _review(args: argparse.Namespace) -> int:
    if args.log.is_dir():  # a sweep directory (cubix-mission sweep): its own report
        from cubix_mission.sweep.report import review_sweep

        return review_sweep(args)
    from cubix_mission.review.data import load_run
    from cubix_mission.review.summary import ReviewSettings, invalid_document, summarize

    settings = ReviewSettings(
        residual_force=args.residual_force,
        residual_torque=args.residual_torque,
        merge_gap=args.merge_gap,
        tag_gap=args.tag_gap,
    )
    run = load_run(args.log)
    strict_invalid = not run.validation.valid and not args.lenient
    doc = invalid_document(run) if strict_invalid else summarize(run, settings)
    doc["validation"]["lenient"] = bool(args.lenient)
    written = []
    if args.plots is not None and not strict_invalid:
        from cubix_mission.review.figures import write_figures

        try:
            formats = [f for group in (args.formats or [["png"]]) for f in group]
            written = write_figures(run, doc, args.plots, formats=formats, dpi=args.dpi)
        except OSError as e:
            raise CubixError(f"cannot write figures into {args.plots}: {e}") from e
    layout = None if args.layout is None else _write_layout(run.reader, args.layout)
    notes = sys.stderr if args.json else sys.stdout
    print(to_json(doc) if args.json else format_text(doc))
    if args.json and doc["log"]["truncated"]:
        print(
            f"warning: {args.log} is truncated; recovered up to t={doc['log']['last_time']} s",
            file=sys.stderr,
        )
    if written:
        print(f"figures: {', '.join(str(p) for p in written)}", file=notes)
    if layout is not None:
        print(f"Foxglove layout: {layout}", file=notes)
    if strict_invalid:
        print(f"error: {args.log} is invalid: {doc['outcome_message']}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not run.validation.valid:
        print(
            f"warning: {args.log} is invalid; {run.validation.count} problem(s) left out "
            "of the review (--lenient)",
            file=sys.stderr,
        )
    return EXIT_OK
