"""`cubix-mission run` shows each step as it happens; `run --json` / `check --json`.

The missions are synthetic and short: a hold, a ``parallel`` group of two holds (the
preflight refuses two driving steps in one group, so they run with ``--force``), a
hold. Each test takes a few seconds.
"""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cubix_mission.cli import main
from cubix_mission.log import LogReader
from cubix_mission.progress import StepEvent, TerminalProgress

# one xdist worker runs the whole module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("progress")

ROOT = Path(__file__).resolve().parents[2]
HEAD = (ROOT / "missions" / "outdoor_trees.yaml").read_text().split("steps:\n")[0]
STEPS = """steps:
  - hold: {name: settle, duration: SETTLE}
  - parallel:
      name: both
      steps:
        - hold: {name: short_wait, duration: 1}
        - hold: {name: long_wait, duration: 3}
  - hold: {name: tail, duration: 2TAIL}
"""
STEP_LINE = re.compile(r"^t=\s*([\d.]+) s( *)\[\s*(\w+)\] +(\S+) (\S+)")


def write_mission(tmp_path: Path, settle: float = 2.0, tail: str = "") -> Path:
    path = tmp_path / "par.yaml"
    text = HEAD.replace("name: outdoor_trees", "name: par") + STEPS
    path.write_text(text.replace("SETTLE", str(settle)).replace("TAIL", tail))
    return path


def run_cli(*args: str) -> subprocess.Popen:
    # stdout is a pipe, block-buffered: lines arrive early only if the run flushes them
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    return subprocess.Popen(
        [sys.executable, "-m", "cubix_mission.cli", "run", "--reality", "ideal", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=env,
    )


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A run in a subprocess, its stdout read line by line: (arrival wall time, line),
    the process's exit wall time, its exit code and its log."""
    tmp = tmp_path_factory.mktemp("live")
    # a long first hold: about a second of wall time between its start and the exit
    mission, log = write_mission(tmp, settle=60.0), tmp / "live.mcap"
    proc = run_cli(str(mission), "--log", str(log), "--force")
    lines = [(time.monotonic(), line.rstrip("\n")) for line in proc.stdout]
    code = proc.wait(timeout=60)
    return lines, time.monotonic(), code, log


def step_lines(lines):
    return [(w, STEP_LINE.match(text), text) for w, text in lines if STEP_LINE.match(text)]


def test_step_lines_arrive_while_the_run_is_in_progress(live_run):
    lines, exited, code, _ = live_run
    assert code == 0
    steps = step_lines(lines)
    arrived, first, text = steps[0]
    assert first.group(3, 5) == ("started", "settle")
    assert "eta 65.0 s sim" in text  # 60 + 3 + 2 s of planned holds
    # printed when the step started, not when the run ended: 60 s of run time later
    assert exited - arrived > 0.5, lines
    later = [t for t in steps if t[1].group(5) == "settle" and t[1].group(3) == "succeeded"][0]
    assert "rtf" in later[2] and "x" in later[2].split("rtf")[1]
    assert later[0] - arrived > 0.5  # the end line came a run later, not with the start
    assert lines[-1][1].startswith("log: ")


def test_nested_steps_are_indented_under_their_group(live_run):
    lines, _, _, _ = live_run
    got = [(m.group(3), m.group(4), m.group(5), len(m.group(2))) for _, m, _ in step_lines(lines)]
    group = [i for i, g in enumerate(got) if g[2] == "both"]
    assert [got[i][0] for i in group] == ["started", "succeeded"]
    inside = got[group[0] + 1 : group[1]]
    top_indent = got[group[0]][3]
    assert [(s, index, name) for s, index, name, _ in inside] == [
        ("started", "1.0", "short_wait"),
        ("started", "1.1", "long_wait"),
        ("succeeded", "1.0", "short_wait"),
        ("succeeded", "1.1", "long_wait"),
    ]
    assert all(indent >= top_indent + 4 for *_, indent in inside)


def test_the_review_of_a_run_with_nested_steps_lists_the_top_level_steps(live_run, capsys):
    _, _, _, log = live_run
    capsys.readouterr()
    assert main(["review", str(log), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["outcome"] == "succeeded"
    assert [(s["name"], s["status"]) for s in doc["steps"]] == [
        ("settle", "succeeded"),
        ("both", "succeeded"),
        ("tail", "succeeded"),
    ]


def test_json_events_are_ndjson_and_match_the_log(tmp_path):
    # the last hold times out (continue): faults to report
    mission = write_mission(tmp_path, tail=", timeout: 1, on_failure: continue")
    log = tmp_path / "json.mcap"
    proc = run_cli(str(mission), "--log", str(log), "--force", "--json", "--seed", "3")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    events = [json.loads(line) for line in out.splitlines()]  # every line is one object
    assert out.endswith("\n") and len(events) == len(out.splitlines())
    first, last = events[0], events[-1]
    assert first == {
        "event": "run_started",
        "mission": "par",
        "mission_file": str(mission),
        "seed": 3,
        "backend": "sim",
        "log": str(log),
        "steps": 3,
    }
    assert last["event"] == "run_finished" and last["exit_code"] == proc.returncode
    assert last["outcome"] == "succeeded" and last["log"] == str(log)
    assert last["real_time_factor"] == pytest.approx(last["duration"] / last["wall_time"])
    reader = LogReader(log)
    assert last["duration"] == pytest.approx(reader.last_time, abs=0.02)
    records = [m for _, m in reader.read_topic("/mission/step")]
    steps = [{k: v for k, v in e.items() if k != "event"} for e in events if e["event"] == "step"]
    assert steps == records
    assert [r["parent"] for r in records if "parent" in r] == [1, 1, 1, 1]
    faults = [m for _, m in reader.read_topic("/mission/fault")]
    got = [{k: v for k, v in e.items() if k != "event"} for e in events if e["event"] == "fault"]
    assert [f["kind"] for f in got] == ["step_timeout"]
    assert got == faults
    assert "succeeded:" in err  # the human summary went to stderr


def test_quiet_prints_only_the_summary(tmp_path, capsys):
    mission = write_mission(tmp_path, settle=0.5)
    args = ["run", str(mission), "--log", str(tmp_path / "q.mcap"), "--force", "--quiet"]
    assert main([*args, "--reality", "ideal"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert not [line for line in out if STEP_LINE.match(line)]
    assert out[-3].startswith("succeeded: ") and out[-1].startswith("log: ")


def test_check_json_on_a_broken_an_unflyable_and_a_flyable_mission(tmp_path, capsys):
    broken = tmp_path / "broken.yaml"
    broken.write_text(
        write_mission(tmp_path).read_text().replace("duration: 1}", "duration: -1}")
        + "colour: red\n"
    )
    capsys.readouterr()
    assert main(["check", str(broken), "--json"]) == 2
    doc = json.loads(capsys.readouterr().out)
    assert doc["valid"] is False and doc["flyable"] is False
    where = {(p["field"], p["line"]) for p in doc["problems"]}
    lines = broken.read_text().splitlines()
    bad = 1 + next(i for i, line in enumerate(lines) if "duration: -1}" in line)
    assert ("steps[1].parallel.steps[0].hold.duration", bad) in where
    assert ("colour", lines.index("colour: red") + 1) in where
    assert all(p["file"] == str(broken) for p in doc["problems"])

    unflyable = write_mission(tmp_path)
    assert main(["check", str(unflyable), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["valid"] is True and doc["flyable"] is False and doc["mission"] == "par"
    (problem,) = doc["problems"]
    parallel = 1 + unflyable.read_text().splitlines().index("  - parallel:")
    assert problem["field"] == "steps[1]" and problem["line"] == parallel
    assert problem["step"] == "both" and "would drive the body" in problem["message"]

    assert main(["check", str(ROOT / "missions" / "outdoor_trees.yaml"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["flyable"] is True and doc["problems"] == []


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_progress_bar_is_redrawn_at_most_ten_times_a_second(tmp_path):
    from cubix_mission.mission.schema import load_mission

    mission = load_mission(write_mission(tmp_path))
    out = _Terminal()
    progress = TerminalProgress(mission, out)
    progress.on_step(StepEvent(0.0, 0, "settle", "hold", "started", "", 1))
    t0 = time.perf_counter()
    n = 0
    while time.perf_counter() - t0 < 0.25:
        n += 1
        progress.on_tick(n * 0.01)
    draws = out.getvalue().count("\r\x1b[K[")
    assert n > 1000 and 1 <= draws <= 4, (n, draws)
    assert "eta" in out.getvalue().rsplit("\r", 1)[-1]
