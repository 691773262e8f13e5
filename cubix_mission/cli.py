"""The ``cubix-mission`` command (composition root).

Subcommands:

- ``run MISSION [--log PATH] [--seed N] [--json]``: check and execute a mission on
  its backend (the simulator by default), logging to MCAP; each step is printed as it
  starts and ends (:mod:`cubix_mission.progress`), or written as NDJSON events.
- ``check MISSION [--json]``: load and validate a mission file without running it.
- ``sim-drone --link mavlink|tello ...``: serve one simulated drone on loopback
  (:mod:`sim.sim_drone_cli`, plugged in through :mod:`cubix_mission.commands`).
- ``review LOG [--plots DIR] [--json]``: summarise a run log, draw its figures
  (:mod:`cubix_mission.review`).

Exit codes: 0 success, 1 mission failed, 2 bad input (mission file, options),
130 stopped by the operator (SIGINT / SIGTERM) after a safe stop. docs/cli.md has
every flag and the JSON formats.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import signal
import sys
from pathlib import Path

from cubix_mission import __version__
from cubix_mission.commands import subcommands
from cubix_mission.errors import CubixError, LogError, MissionError, SafetyStop, SolverError
from cubix_mission.live import add_live_arguments, live_fields, pace_real_time, with_live_view
from cubix_mission.operator import OperatorInputs, add_operator_arguments
from cubix_mission.plan_cli import add_plan_parser, run_plan
from cubix_mission.review.report import add_review_parser, run_review
from cubix_mission.run_summary import finished_event, print_summary, started_line
from cubix_mission.stop_signals import (
    STOP_SIGNALS,
    StartupInterrupted,
    pending_stop,
    raise_if_stopped,
    startup_signal,
)
from cubix_mission.sweep_cli import add_sweep_parser, run_sweep_command

log = logging.getLogger("cubix_mission")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_STOPPED = 0, 1, 2, 130


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cubix-mission",
        description="Plan, run and review missions of a CubiX cable-driven parallel robot.",
    )
    parser.add_argument("--version", action=_VersionAction, nargs=0, help="version and exit")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser("run", help="execute a mission (simulator by default)")
    run.add_argument("mission", type=Path, help="mission YAML file")
    run.add_argument("--log", type=Path, help="MCAP log path (default runs/<mission>-<UTC>.mcap)")
    run.add_argument("--log-dir", type=Path, default=Path("runs"), help="directory for logs")
    run.add_argument("--seed", type=int, help="override the mission's seed")
    run.add_argument("--backend", help="override the mission's backend (default: sim)")
    run.add_argument(
        "--reality",
        metavar="ideal|nominal|harsh|FILE",
        help="the simulated plant (default: the mission's reality:, else nominal, a "
        "realistic plant the controller does not know exactly; ideal: the plant the "
        "robot description states); see docs/simulator.md",
    )
    run.add_argument("--quiet", action="store_true", help="print only the summary")
    add_live_arguments(run)  # --live [PORT], --realtime
    add_operator_arguments(run)  # --mavlink URL, --mavlink-sysid, --mavlink-key, --pause-limit
    run.add_argument(
        "--json",
        action="store_true",
        help="write NDJSON events to stdout (human text to stderr); see docs/cli.md",
    )
    run.add_argument(
        "--inject",
        action="append",
        default=[],
        metavar="KIND@TIME[:k=v,...]",
        help="inject a fault (simulation), e.g. wire_break@4.0:wire=w5; see docs/safety.md",
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="run even if the preflight check finds the mission unflyable",
    )

    check = sub.add_parser(
        "check",
        help="validate a mission file and check it is flyable (exit 0 flyable, "
        "1 not flyable, 2 malformed)",
    )
    check.add_argument("mission", type=Path, help="mission YAML file")
    check.add_argument("--json", action="store_true", help="the report as one JSON object")
    add_review_parser(sub)
    add_plan_parser(sub)
    add_sweep_parser(sub)
    for command in subcommands().values():  # plugged in (sim-drone): cubix_mission.commands
        command.add_parser(sub)
    return parser


class _VersionAction(argparse.Action):
    """``--version``: the version, whether the compiled core is cached, and where."""

    def __call__(self, parser, namespace, values, option_string=None):
        from cubix_mission.compile_cache import compile_notice, kernel_cache_location

        print(f"cubix-mission {__version__}\n{compile_notice()}\n{kernel_cache_location()}")
        parser.exit()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.command is None:
        parser.print_help()
        return EXIT_OK
    try:
        return _dispatch(parser, args, argv)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_STOPPED
    except BrokenPipeError:
        # The reader of our output went away (`| head`): finish quietly; the run
        # itself already completed and closed its log.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK


def _dispatch(parser, args, argv) -> int:
    try:
        if args.command == "check":
            return _check(args)
        if args.command == "run":
            return _run(args, argv)
        if args.command == "review":
            return run_review(args)
        if args.command == "plan":
            return run_plan(args)
        if args.command == "sweep":
            return run_sweep_command(args)
        if args.command in subcommands():
            return subcommands()[args.command].run(args)
    except MissionError as e:
        print(f"error: mission file is invalid\n{e}", file=sys.stderr)
        _json_error(args, e, _problems_of(e, args.mission))
        return EXIT_BAD_INPUT
    except (SolverError, SafetyStop) as e:  # the run's own failure, not the input's
        print(f"error: {e}", file=sys.stderr)
        return EXIT_FAILED
    except CubixError as e:
        print(f"error: {e}", file=sys.stderr)
        _json_error(args, e, [])
        return EXIT_BAD_INPUT
    parser.error(f"unknown command {args.command}")
    return EXIT_BAD_INPUT


def _json_error(args, error: Exception, problems: list[dict]) -> None:
    """``run --json`` / ``check --json``: bad input still ends in one JSON object."""
    if not getattr(args, "json", False):
        return
    if args.command == "check":
        doc = {"mission_file": str(args.mission), "valid": False, "flyable": False}
        _print_json({**doc, "mission": None, "problems": problems, "warnings": []})
    elif args.command == "run":
        _print_json(
            {"event": "error", "exit_code": EXIT_BAD_INPUT, "message": str(error)}
            | {"problems": problems}
        )


def _print_json(doc: dict) -> None:
    print(json.dumps(doc), flush=True)


def _problems_of(error: MissionError, path: Path) -> list[dict]:
    """A malformed mission's problems as dicts: file, line, field, message."""
    items = getattr(error, "problems", None)
    if items:
        return [
            {"file": p.file, "line": p.line, "field": p.path or None, "message": p.message}
            for p in items
        ]
    m = re.match(r"^(.*?):(\d+): (.*)$", str(error), re.S)  # a YAML error: file:line: text
    if m:
        return [{"file": m[1], "line": int(m[2]), "field": None, "message": m[3]}]
    return [{"file": str(path), "line": None, "field": None, "message": str(error)}]


def _report_json(path: Path, mission, report) -> dict:
    """The preflight report of a loaded mission as one JSON object (docs/cli.md)."""
    specs: list = []

    def walk(steps):
        for spec in steps:
            specs.append(spec)
            walk(spec.children)

    walk(mission.steps)
    problems, warnings = [], []
    verdicts = report.steps
    # the first verdict is the start pose and the plan; then one per step, depth first
    located = zip(verdicts[1:], specs, strict=False) if len(verdicts) == len(specs) + 1 else ()
    where = {id(v): s for v, s in located if (v.name, v.kind) == (s.name, s.kind)}
    for v in verdicts:
        spec = where.get(id(v))
        base = {
            "file": str(path),
            "line": spec.line if spec is not None else None,
            "field": spec.path if spec is not None else None,
            "step": None if v.index < 0 else v.name,
            "kind": v.kind,
        }
        problems += [{**base, "message": p} for p in v.problems]
        warnings += [{**base, "message": n} for n in v.notes]
    return {
        "mission_file": str(path),
        "valid": True,
        "flyable": report.flyable,
        "mission": mission.name,
        "steps": len(mission.steps),
        "wires": len(mission.wires),
        "backend": mission.backend,
        "problems": problems,
        "warnings": warnings,
    }


def _check(args) -> int:
    from cubix_mission.mission.schema import load_mission
    from cubix_mission.preflight import check_mission

    mission = load_mission(args.mission)
    if args.json:
        report = check_mission(mission)
        _print_json(_report_json(args.mission, mission, report))
        return EXIT_OK if report.flyable else EXIT_FAILED
    print(
        f"{args.mission}: valid ({mission.name}: {len(mission.steps)} steps, "
        f"{len(mission.wires)} wires, backend {mission.backend})"
    )
    report = check_mission(mission)
    print(report.format())
    return EXIT_OK if report.flyable else EXIT_FAILED


def _install_stop_handlers(handler) -> None:
    for s in STOP_SIGNALS:
        signal.signal(s, handler)


def _run(args, argv) -> int:
    # Until the executor owns the robot, a stop signal simply ends the command.
    previous = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    _install_stop_handlers(startup_signal)
    try:
        return _run_mission(args, argv)
    except StartupInterrupted as e:
        print(f"stopped by {e} before the run started (nothing moved)", file=sys.stderr)
        return EXIT_STOPPED
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


#: the plant of a simulated ``run`` when neither ``--reality`` nor the mission's
#: ``reality:`` names one
DEFAULT_REALITY = "nominal"


def default_plant(mission, backend_name: str = "sim"):
    """The plant ``run`` simulates without ``--reality`` (also what the benchmarks time):
    the mission's ``reality:``, else :data:`DEFAULT_REALITY` on the simulator (issue 16:
    a run tests the controller against a CubiX it does not know exactly). Another
    backend gets no default (it is the plant)."""
    from cubix_mission.mission.reality_schema import reality_from_argument

    if mission.reality is not None or backend_name != "sim":
        return mission.reality
    return reality_from_argument(DEFAULT_REALITY)


def _reality(args, mission, backend_name: str = "sim"):
    """The plant of a simulated run: ``--reality`` (``ideal`` for exact answers), else
    :func:`default_plant`."""
    from cubix_mission.mission.reality_schema import reality_from_argument

    if args.reality is None:
        return default_plant(mission, backend_name)
    try:
        return reality_from_argument(args.reality)
    except MissionError as e:  # the flag is bad, not the mission file
        raise CubixError(f"--reality {args.reality}: {e}") from e


def _reality_record(spec) -> dict | None:
    """The plant for the log's metadata (None: the backend's own): the same command line
    runs another plant when ``run``'s default changes, so the log says which."""
    if spec is None:
        return None
    overrides = {name: vars(draw) for name, draw in spec.overrides}
    return {"preset": spec.preset, "source": spec.source, "seed": spec.seed} | {
        "overrides": overrides
    }


def _run_mission(args, argv) -> int:
    from dataclasses import replace

    from cubix_mission.backends import backend_for_mission
    from cubix_mission.log import RunLogger, default_log_path, run_metadata
    from cubix_mission.mission.executor import RunOutcome
    from cubix_mission.mission.schema import load_mission
    from cubix_mission.preflight import check_mission

    mission = load_mission(args.mission)
    from cubix_mission.compile_cache import compile_notice, kernels_cached

    if not kernels_cached():
        print(compile_notice(), file=sys.stderr, flush=True)
    report = check_mission(mission)
    # with --json, stdout carries the events only
    human = sys.stderr if args.json else sys.stdout
    if not report.flyable:
        stream = sys.stderr if not args.force else human
        print(report.format(), file=stream)
        if not args.force:
            refusal = "refusing to run an unflyable mission (use --force to run it anyway)"
            print(refusal, file=sys.stderr)
            if args.json:
                preflight = _report_json(args.mission, mission, report)
                _print_json(
                    {"event": "error", "exit_code": EXIT_FAILED, "message": refusal}
                    | {"problems": preflight["problems"], "preflight": preflight}
                )
            return EXIT_FAILED
        print(
            "--force: running a mission the preflight check found unflyable",
            file=human,
            flush=True,
        )
    if args.seed is not None:
        if args.seed < 0:
            raise CubixError(f"--seed must be >= 0, got {args.seed}")
        mission = replace(mission, seed=args.seed)
    from cubix_mission.faults import parse_inject

    wire_names = [w.name for w in mission.wires]
    injected = [parse_inject(text, wire_names, _drone_names(mission)) for text in args.inject]
    faults = [*mission.faults, *injected]
    backend_name = args.backend or mission.backend
    reality = _reality(args, mission, backend_name)
    backend, world = backend_for_mission(mission, name=backend_name, faults=faults, reality=reality)
    path = args.log or default_log_path(mission.name, args.log_dir)
    if path.exists():
        raise LogError(f"log file {path} exists; logs are never overwritten (choose another --log)")
    metadata = run_metadata(
        mission_file=str(args.mission),
        mission_text=mission.text,
        robot=mission.robot,
        environment=mission.environment,
        seed=mission.seed,
        command_line=["cubix-mission", *(argv if argv is not None else sys.argv[1:])],
        backend=backend_name,
        mission_name=mission.name,
        reality=_reality_record(reality),
    )
    raise_if_stopped()  # a signal during the imports so far: no log, nothing moved
    inputs = OperatorInputs(args, human)  # --mavlink: a port that cannot be served is exit 2
    logger = with_live_view(RunLogger(path, metadata=metadata), args.live, human, mission)
    try:
        logger.open()  # with --live, the server first: one that cannot start is exit 2
    except BaseException:
        inputs.close()
        raise
    observer = _observer(args, mission)
    result = None
    try:
        run = (args, mission, backend, world, logger, path, backend_name, observer, inputs)
        result = _execute(*run)
    except KeyboardInterrupt:
        message = "stopped at once (second interrupt): winches braked; log closed"
        print(message, file=sys.stderr)
        if args.json:
            _print_json(
                {"event": "run_finished", "outcome": "stopped", "message": message}
                | {"exit_code": EXIT_STOPPED, "log": str(path)}
            )
        return EXIT_STOPPED
    finally:
        # nothing may interrupt closing the log
        _install_stop_handlers(signal.SIG_IGN)
        inputs.close(None if result is None else result.outcome.value)
        try:
            logger.close()
        except OSError as e:
            print(f"error: the log {path} could not be closed: {e}", file=sys.stderr)
    code = {
        RunOutcome.SUCCEEDED: EXIT_OK,
        RunOutcome.FAILED: EXIT_FAILED,
        RunOutcome.STOPPED: EXIT_STOPPED,
    }[result.outcome]
    if observer is not None:
        for f in result.faults[observer.faults_seen :]:  # after the last mission tick
            observer.on_fault(f)
        if hasattr(observer, "close"):
            observer.close()
    if args.json:
        observer.emit("run_finished", **finished_event(result, code, path))
    if not (args.json and args.quiet):
        print_summary(result, path, stream=human)
    return code


def _observer(args, mission):
    """What the run shows as it happens: NDJSON events, step lines, or nothing."""
    from cubix_mission.progress import JsonEvents, TerminalProgress

    if args.json:
        return JsonEvents(sys.stdout)
    return None if args.quiet else TerminalProgress(mission, sys.stdout)


def _execute(args, mission, backend, world, logger, path, backend_name, observer, inputs):
    """Build the executor, hand it the stop signals, run."""
    from cubix_mission.mission.drones import create_drone_links
    from cubix_mission.mission.executor import Executor
    from cubix_mission.mission.telemetry import Telemetry

    executor = Executor(
        mission,
        backend,
        world,
        site=world,
        telemetry=Telemetry.of_world(logger, mission, world),
        drones=create_drone_links(mission, world),
        observer=inputs.observer(observer),
    )
    inputs.attach(executor, logger)  # keyboard, live /cubix/command, --mavlink
    pace_real_time(world, args.realtime)  # after the drone links, which may pace it too
    interrupts = {"n": 0}

    def on_signal(signum, frame):
        interrupts["n"] += 1
        if interrupts["n"] > 1:
            # a second signal: no more holding; brake at once, close the log, leave
            executor.emergency_brake(f"second signal {signal.Signals(signum).name}")
            raise KeyboardInterrupt
        executor.request_stop(signal.Signals(signum).name)

    _install_stop_handlers(on_signal)
    kept = pending_stop()  # a signal during an import since the log was opened
    if kept is not None:
        executor.request_stop(kept)
    if args.json:
        observer.emit(
            "run_started",
            mission=mission.name,
            mission_file=str(args.mission),
            seed=mission.seed,
            backend=backend_name,
            log=str(path),
            steps=len(mission.steps),
            **live_fields(logger),  # with --live: its URL
            **inputs.fields(),  # with --mavlink: where it serves
        )
    elif not args.quiet:
        line = started_line(mission.name, len(mission.steps), backend_name, mission.seed, path)
        print(line, flush=True)
    return executor.run()


def _drone_names(mission) -> list[str]:
    return [d.name for d in getattr(mission, "drones", ())]


if __name__ == "__main__":
    sys.exit(main())
