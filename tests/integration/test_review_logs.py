"""`cubix-mission review` on the logs of the shipped missions, and on a run killed with SIGKILL.

The summary's numbers are recomputed here from the raw topics (LogReader and the
mission file, not the review's own loader), and the figures of each mission type
are checked to exist and hold a drawing.
"""

from __future__ import annotations

import json
import mmap
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cubix_mission.cli import main
from cubix_mission.log import LogReader
from cubix_mission.mission.schema import load_mission

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"
KILL_SEED = 20250307


def _review(capsys, path: Path, *extra: str) -> dict:
    capsys.readouterr()  # drop what the mission run printed (the fixture runs it lazily)
    assert main(["review", str(path), "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def _windows(reader: LogReader) -> dict[str, tuple[float, float, str]]:
    """Step name -> (start, end, final status) from the raw step events."""
    starts, out = {}, {}
    for t, m in reader.read_topic("/mission/step"):
        if m["status"] == "started":
            starts[m["name"]] = t
        elif m["status"] != "retrying":
            out[m["name"]] = (starts[m["name"]], t, m["status"])
    return out


def _raw_tracking(reader: LogReader, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis RMS and max |error| of state against reference at the same log time."""
    state = {round(t * 1e9): m for t, m in reader.read_topic("/cubix/state")}
    errors = []
    for t, ref in reader.read_topic("/cubix/reference"):
        if t0 <= t < t1:
            s = state[round(t * 1e9)]
            d_rpy = np.subtract(s["rpy"], ref["rpy"])
            e_rpy = (d_rpy + np.pi) % (2 * np.pi) - np.pi
            errors.append([*(np.subtract(s["position"], ref["position"])), *e_rpy])
    e = np.asarray(errors)
    return np.sqrt(np.mean(e**2, axis=0)), np.max(np.abs(e), axis=0)


@pytest.mark.parametrize("name", ["frame_8wire", "outdoor_trees"])
def test_summary_agrees_with_the_raw_topics(capsys, mission_log, name):
    code, reader = mission_log(name)
    assert code == 0
    assert not reader.truncated  # a run that ends normally leaves an indexed file
    doc = _review(capsys, reader.path)
    assert doc["outcome"] == "succeeded"
    assert doc["duration"] == pytest.approx(reader.last_time)
    windows = _windows(reader)
    assert [(s["name"], s["status"]) for s in doc["steps"]] == [
        (n, w[2]) for n, w in sorted(windows.items(), key=lambda kv: kv[1][0])
    ]
    axes = ("x", "y", "z", "roll", "pitch", "yaw")
    mission = load_mission(MISSIONS / f"{name}.yaml")
    moves = [s for s in doc["steps"] if s["kind"] == "move"]
    assert len(moves) == sum(spec.kind == "move" for spec in mission.steps)
    for step in moves:
        rms, peak = _raw_tracking(reader, step["start"], step["end"])
        assert [step["tracking"]["rms"][a] for a in axes] == pytest.approx(rms, rel=1e-9)
        assert [step["tracking"]["max"][a] for a in axes] == pytest.approx(peak, rel=1e-9)
    # tensions: extremes per wire, true tensions through the mission's wire -> winch map
    tension = reader.read_topic("/cubix/tension")
    final = np.array([m["final"] for _, m in tension])
    high = np.array([m["saturated_high"] for _, m in tension])
    low = np.array([m["saturated_low"] for _, m in tension])
    true = np.array([m["tensions"] for _, m in reader.read_topic("/sim/truth")])
    winch = {w.name: w.winch for w in mission.wires}
    period = 1.0 / 100.0  # log.state_rate_hz of the shipped missions
    for i, row in enumerate(doc["tensions"]["per_wire"]):
        assert row["wire"] == tension[0][1]["wires"][i]
        assert row["winch"] == winch[row["wire"]]
        assert row["final_min"] == pytest.approx(final[:, i].min())
        assert row["final_max"] == pytest.approx(final[:, i].max())
        assert row["true_max"] == pytest.approx(true[:, winch[row["wire"]]].max())
        # flagged time = flagged samples x logging period (within a few samples at pauses)
        assert row["time_on_f_max"] == pytest.approx(high[:, i].sum() * period, abs=3 * period)
        assert row["time_on_f_min"] == pytest.approx(low[:, i].sum() * period, abs=3 * period)
    on_max = sum(s["duration"] for s in doc["saturation"] if s["bound"] == "f_max")
    assert on_max >= high.sum() * period - 3 * period  # merged intervals cover every flag
    solved = [m["solve_time_us"] for _, m in tension if m["status"] != "direct"]
    if solved:
        assert doc["timing"]["solve_time_us"]["median"] == pytest.approx(np.median(solved))
        assert doc["timing"]["solve_time_us"]["p99"] == pytest.approx(np.percentile(solved, 99))
        residual = np.array([m["residual"] for _, m in reader.read_topic("/cubix/wrench")])
        max_force = np.linalg.norm(residual[:, :3], axis=1).max()
        assert doc["unrealised_wrench"]["max_residual_force"] == pytest.approx(max_force)
    else:
        assert doc["timing"]["solve_time_us"] is None and doc["unrealised_wrench"] is None


FIGURE_CASES = [
    (
        "frame_8wire",
        ["pose.png", "residual.png", "tensions.png", "tracking_error.png", "winches.png"],
    ),
    ("outdoor_trees", ["position.png", "tensions.png", "winches.png"]),
]


@pytest.mark.parametrize(("name", "expected"), FIGURE_CASES)
def test_figures_for_each_mission_type(capsys, tmp_path, mission_log, name, expected):
    from matplotlib.image import imread

    from tests.integration.test_doc_samples import review_sample_differences, review_samples

    _, reader = mission_log(name)
    capsys.readouterr()
    assert main(["review", str(reader.path), "--plots", str(tmp_path), "--dpi", "50"]) == 0
    printed = capsys.readouterr().out
    assert f"{name}: SUCCEEDED" in printed
    for sample in review_samples(name):  # the docs' review of this mission's run
        assert not review_sample_differences(sample, printed, str(reader.path)), sample.where
    assert sorted(p.name for p in tmp_path.iterdir()) == expected
    for png in tmp_path.iterdir():
        image = imread(png)
        assert image.shape[0] > 150 and float(np.std(image[..., :3])) > 0.05  # at 50 dpi


def test_console_script_prints_json_only(mission_log):
    _, reader = mission_log("outdoor_trees")
    done = subprocess.run(
        ["cubix-mission", "review", str(reader.path), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["mission"]["name"] == "outdoor_trees"


# -- kill test -------------------------------------------------------------------------------

# The child runs the real CLI; its RunLogger.write also records the highest run time handed to
# the logger in a shared memory map, which survives SIGKILL (the page belongs to the file).
_CHILD = r"""
import mmap, os, struct, sys
from cubix_mission import log as L
fd = os.open(sys.argv[1], os.O_RDWR)
mem = mmap.mmap(fd, 8)
highest = [0.0]
original = L.RunLogger.write
def write(self, topic, t, message):
    original(self, topic, t, message)
    if t > highest[0]:
        highest[0] = t
        mem[0:8] = struct.pack("<d", t)
L.RunLogger.write = write
from cubix_mission.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _highest_written(side: Path) -> float:
    with open(side, "rb") as f, mmap.mmap(f.fileno(), 8, access=mmap.ACCESS_READ) as mem:
        return struct.unpack("<d", mem[0:8])[0]


def test_review_reads_a_run_killed_with_sigkill(capsys, tmp_path):
    rng = np.random.default_rng(KILL_SEED)
    delay = float(rng.uniform(0.1, 0.6))  # wall time after logging started [s]
    log, side = tmp_path / "killed.mcap", tmp_path / "highest_t"
    side.write_bytes(b"\0" * 8)
    mission = MISSIONS / "outdoor_trees.yaml"
    args = [sys.executable, "-c", _CHILD, str(side), "run", str(mission), "--log", str(log)]
    args += ["--reality", "ideal"]
    child = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    try:
        deadline = time.monotonic() + 60.0
        while _highest_written(side) <= 0.0:  # logging has started
            assert child.poll() is None, child.stderr.read().decode()
            assert time.monotonic() < deadline, "the run did not start logging within 60 s"
            time.sleep(0.02)
        time.sleep(delay)
        assert child.poll() is None, "the run ended before the kill; shorten the delay"
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(timeout=30) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stderr.close()
    written = _highest_written(side)
    doc = _review(capsys, log)
    recovered = doc["log"]["last_time"]
    truth = LogReader(log).read_topic("/sim/truth")
    with capsys.disabled():
        print(
            f"killed after {delay:.2f} s wall: highest run time written {written:.3f} s, "
            f"recovered up to {recovered:.3f} s (last /sim/truth {truth[-1][0]:.3f} s)"
        )
    assert doc["log"]["truncated"] is True
    assert doc["outcome"] == "truncated"
    assert 0.0 < recovered <= written + 1e-9
    assert written - recovered <= 0.5  # at most flush_period of run time is lost
    assert written - truth[-1][0] <= 0.5 + 0.01  # truth is logged every 10 ms
    assert [s["status"] for s in doc["steps"]].count("running") in (0, 1)
    assert main(["review", str(log)]) == 0
    text = capsys.readouterr().out
    assert f"TRUNCATED - no whole footer; recovered {recovered:.3f} s of run time" in text
