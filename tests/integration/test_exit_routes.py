"""Every exit route ends with the winches braked and the reason in the log
(docs/safety.md, "Exit routes"): a huge gust that makes the state non-finite inside
the safe stop, a log that cannot be written (disk full), stop signals at start-up
and mid-run (SIGINT, SIGHUP), and the carried wires of flying anchors."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cubix_mission.backends import backend_for_mission
from cubix_mission.cli import main
from cubix_mission.interfaces import WinchMode
from cubix_mission.log import LogReader
from cubix_mission.mission.context import ControlMode, RunContext
from cubix_mission.mission.executor import Executor, RunOutcome
from cubix_mission.mission.schema import load_mission

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"


def hover_mission(tmp_path: Path, hold: float = 3.0) -> Path:
    text = (MISSIONS / "frame_8wire.yaml").read_text()
    text = text.split("  - move:\n      name: over_the_box")[0]
    path = tmp_path / "frame_hover.yaml"
    path.write_text(text + f"  - hold: {{name: hover, duration: {hold}}}\n")
    return path


def test_a_gust_that_breaks_the_state_inside_the_safe_stop_still_ends_braked(tmp_path):
    # 1e308 N makes the body's state non-finite within a step: the tension solver and
    # then the backend's read refuse it, the step fails, and the safe stop's own hold
    # meets the same error. The drums must be braked all the same.
    log = tmp_path / "gust.mcap"
    code = main(
        ["run", str(hover_mission(tmp_path)), "--log", str(log), "--quiet"]
        + ["--inject", "gust@1.5:force=1e308/0/0", "--reality", "ideal"]
    )
    assert code == 1
    reader = LogReader(log)
    assert not reader.truncated
    faults = [m for _, m in reader.read_topic("/mission/fault")]
    assert any(f["kind"] == "safe_stop" for f in faults), faults
    _, last = reader.read_topic("/cubix/current")[-1]
    assert set(last["modes"]) == {"brake"}
    assert any(f["kind"] == "safe_stop_error" for f in faults), faults


class FailingTelemetry:
    """Telemetry whose log fills the disk after ``after`` mission ticks."""

    def __init__(self, after: int) -> None:
        self.after = after
        self.ticks = 0

    def tick(self, ctx, cmd) -> None:
        self.ticks += 1
        if self.ticks > self.after:
            raise OSError(errno.ENOSPC, "No space left on device")

    def step_event(self, *args) -> None:
        if self.ticks > self.after:
            raise OSError(errno.ENOSPC, "No space left on device")


def test_a_full_disk_stops_the_robot_first_and_reports_it(tmp_path):
    mission = load_mission(hover_mission(tmp_path))
    backend, world = backend_for_mission(mission, name="sim", seed=0)
    telemetry = FailingTelemetry(after=200)  # 2 s: during the lift-off move
    result = Executor(mission, backend, world, site=world, telemetry=telemetry).run()
    assert result.outcome is RunOutcome.FAILED
    assert "log write failed" in result.message and "No space left" in result.message
    kinds = [f.kind for f in result.faults]
    assert "log_write_failed" in kinds and "safe_stop" in kinds
    # the robot was stopped: every drum braked, the body at rest on its wires
    assert np.all(world.winches.modes == int(WinchMode.BRAKE))
    assert np.max(np.abs(world.twist_in_world[:3])) < 0.05
    # stopped within a mission tick of the failure, not at the end of the mission
    assert result.duration < 2.0 + 0.5 + 0.1


def test_a_log_that_cannot_be_closed_is_reported_without_a_traceback(tmp_path, monkeypatch, capsys):
    from cubix_mission.log import RunLogger

    closed = RunLogger.close

    def close_full(self):
        closed(self)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(RunLogger, "close", close_full)
    log = tmp_path / "full.mcap"
    args = ["run", str(hover_mission(tmp_path, hold=0.5)), "--log", str(log), "--quiet"]
    code = main([*args, "--reality", "ideal"])
    err = capsys.readouterr().err
    assert code == 0  # the run itself succeeded and the robot is braked
    assert "could not be closed" in err and "No space left" in err


def test_safe_stop_brakes_the_winches_of_carried_wires_too():
    mission = load_mission(MISSIONS / "flying_anchors.yaml")
    ctx = RunContext(mission, backend=None, clock=None, site=None)
    carried = [mission.wire(w).winch for w in ctx.carried]
    assert carried
    assert ctx.mode is ControlMode.BRAKE
    cmd = ctx.command(None)
    # while a drone carries a wire, its winch pays out so the drone can fly
    assert all(cmd.modes[w] == int(WinchMode.PAYOUT) for w in carried)
    ctx.safe_stopped = True
    cmd = ctx.command(None)
    assert set(cmd.modes.tolist()) == {int(WinchMode.BRAKE)}


def _spawn(log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cubix_mission.launcher", "run"]
        + [str(MISSIONS / "outdoor_trees.yaml"), "--log", str(log), "--reality", "ideal"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def _catches(pid: int, sig: signal.Signals) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (its SigCgt mask)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (int(sig) - 1) & 1)
    return False


@pytest.mark.parametrize("delay", [0.0, 0.3, 1.0])
def test_sigint_during_start_up_ends_cleanly(tmp_path, delay):
    # From the moment the launcher installs its handlers (the first lines of the
    # console script; before that the interpreter itself is starting) a signal ends
    # the command cleanly: during the imports, the mission load, the compile-cache
    # load, or the first ticks.
    log = tmp_path / "early.mcap"
    proc = _spawn(log)
    try:
        deadline = time.monotonic() + 30
        while not _catches(proc.pid, signal.SIGHUP) and time.monotonic() < deadline:
            time.sleep(0.002)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err, err
    if log.exists():  # the run had begun: its log is complete and says why it stopped
        reader = LogReader(log)
        assert not reader.truncated
        faults = [m for _, m in reader.read_topic("/mission/fault")]
        assert faults and faults[-1]["kind"] == "safe_stop"


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGTERM])
def test_sighup_and_sigterm_stop_a_run_safely(tmp_path, sig):
    log = tmp_path / "stopped.mcap"
    proc = _spawn(log)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 100_000):
            time.sleep(0.05)
        assert log.exists(), "the run did not start logging"
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err
    assert f"stopped: {sig.name}" in out
    reader = LogReader(log)
    assert not reader.truncated
    faults = [m for _, m in reader.read_topic("/mission/fault")]
    assert any(f["kind"] == "safe_stop" and sig.name in f["message"] for f in faults)
    _, last = reader.read_topic("/cubix/current")[-1]
    assert set(last["modes"]) == {"brake"}
