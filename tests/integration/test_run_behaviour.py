"""Run-level behaviour: determinism, Ctrl-C safe stop, logs never overwritten."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cubix_mission.cli import main
from cubix_mission.log import LogReader

ROOT = Path(__file__).resolve().parents[2]
SHORT = (
    (ROOT / "missions" / "outdoor_trees.yaml")
    .read_text()
    .split("  - tension:\n      name: traverse_to_right_tree")[0]
)


def short_mission(tmp_path: Path) -> Path:
    p = tmp_path / "short.yaml"
    p.write_text(SHORT.replace("name: outdoor_trees", "name: short"))
    return p


#: wall-clock measurements of this machine: the only fields that differ between runs
WALL_CLOCK_FIELDS = ("solve_time_us", "control_step_us")


def contents(path: Path):
    """Every message of the log (the /log text included), wall-clock fields masked."""
    out = []
    for topic, t, m in LogReader(path).messages():
        for key in WALL_CLOCK_FIELDS:
            m.pop(key, None)
        out.append((topic, t, json.dumps(m, sort_keys=True)))
    return out


@pytest.mark.slow
def test_same_seed_gives_the_same_log(tmp_path):
    mission = short_mission(tmp_path)
    logs = [tmp_path / f"run{i}.mcap" for i in range(3)]
    assert main(["run", str(mission), "--log", str(logs[0]), "--quiet"]) == 0
    assert main(["run", str(mission), "--log", str(logs[1]), "--quiet"]) == 0
    assert main(["run", str(mission), "--log", str(logs[2]), "--quiet", "--seed", "7"]) == 0
    a, b, c = (contents(p) for p in logs)
    assert len(a) > 1000
    assert a == b
    state = [m for topic, _, m in a if topic == "/cubix/state"]
    state_c = [m for topic, _, m in c if topic == "/cubix/state"]
    assert state != state_c  # another seed: other sensor noise


def test_existing_log_is_never_overwritten(tmp_path, capsys):
    log = tmp_path / "taken.mcap"
    log.write_bytes(b"precious")
    assert main(["run", str(short_mission(tmp_path)), "--log", str(log)]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert log.read_bytes() == b"precious"


@pytest.mark.slow
def test_sigint_stops_safely_and_leaves_a_complete_log(tmp_path):
    log = tmp_path / "interrupted.mcap"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "cubix_mission.cli",
            "run",
            str(ROOT / "missions" / "outdoor_trees.yaml"),
            "--log",
            str(log),
            "--reality",
            "ideal",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 200_000):
            time.sleep(0.1)
        assert log.exists(), "the run did not start logging"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err
    assert "stopped: SIGINT" in out
    reader = LogReader(log)
    assert not reader.truncated  # finalised and indexed
    faults = [m for _, m in reader.read_topic("/mission/fault")]
    assert any(f["kind"] == "safe_stop" and "SIGINT" in f["message"] for f in faults)
    steps = [m for _, m in reader.read_topic("/mission/step")]
    assert steps[-1]["status"] == "aborted"
    _, last = reader.read_topic("/cubix/current")[-1]
    assert set(last["modes"]) == {"brake"}  # safe state: every drum held
    _, truth = reader.read_topic("/sim/truth")[-1]
    assert max(abs(v) for v in truth["linear_velocity"]) < 0.5


def test_an_internal_error_still_ends_in_the_safe_state(tmp_path, monkeypatch, capsys):
    """A bug in a step (here: an exception injected into the hold step) is recorded as a
    fatal fault, the robot is braked, the run exits 1 and the log is complete."""
    from cubix_mission.mission.steps.tension import TensionStep

    def broken_update(self, ctx):
        raise RuntimeError("injected bug")

    monkeypatch.setattr(TensionStep, "update", broken_update)
    log = tmp_path / "bug.mcap"
    args = ["run", str(short_mission(tmp_path)), "--log", str(log), "--quiet"]
    assert main([*args, "--reality", "ideal"]) == 1
    reader = LogReader(log)
    assert not reader.truncated
    faults = [m for _, m in reader.read_topic("/mission/fault")]
    assert faults[0]["kind"] == "internal_error" and "injected bug" in faults[0]["message"]
    assert faults[0]["severity"] == "fatal"
    assert any(f["kind"] == "safe_stop" for f in faults)
    _, last = reader.read_topic("/cubix/current")[-1]
    assert set(last["modes"]) == {"brake"}
    # the step's end is on /mission/step too, with the error
    (_, end), *_ = [
        (t, m) for t, m in reader.read_topic("/mission/step") if m["status"] == "failed"
    ]
    assert end["kind"] == "tension" and "RuntimeError: injected bug" in end["message"]


@pytest.mark.slow
def test_pose_control_run_is_deterministic_too(tmp_path):
    text = (ROOT / "missions" / "frame_8wire.yaml").read_text()
    text = text.split("  - move:\n      name: over_the_box")[0].replace(
        "name: frame_8wire", "name: frame_lift"
    )
    mission = tmp_path / "frame_lift.yaml"
    mission.write_text(text)
    logs = [tmp_path / f"lift{i}.mcap" for i in range(2)]
    for log in logs:
        assert main(["run", str(mission), "--log", str(log), "--quiet"]) == 0
    a, b = (contents(p) for p in logs)
    assert any(topic == "/cubix/wrench" for topic, _, _ in a)
    assert a == b
