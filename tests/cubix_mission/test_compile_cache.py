"""The CLI says whether the compiled core is cached (the first run after an install
compiles it for tens of seconds)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from cubix_mission.compile_cache import compile_notice, kernels_cached
from cubix_mission.control import DirectTensionController, PoseController
from cubix_mission.kinematics import WireLayout
from cubix_mission.odometry import OdometryFilter, OdometrySample
from cubix_mission.robot import load_robot
from cubix_mission.trajectory import Pose, Trajectory


def test_an_empty_cache_is_reported_as_a_compile_to_come(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run(
        [sys.executable, "-m", "cubix_mission.launcher", "--version"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    ).stdout
    assert out.splitlines()[0].startswith("cubix-mission ")
    assert "not cached yet" in out
    assert not list(tmp_path.rglob("*.nbc"))  # asking compiles nothing


def test_once_the_kernels_ran_they_are_reported_cached():
    robot = load_robot()
    anchors = np.array([[1.0, 0, 2], [-1.0, 0, 2], [0, 1.0, 2], [0, -1.0, 2]])
    layout = WireLayout((0, 1, 2, 3), anchors, ("a", "b", "c", "d"))
    PoseController(robot, layout)  # compiles or loads its kernels at construction
    DirectTensionController(robot, layout)
    pose = Pose(np.zeros(3), np.eye(3))
    Trajectory.between(pose, pose, 1.0).sample(0.5)
    f = OdometryFilter(robot.transform_camera_to_body, np.eye(4))
    f.update(OdometrySample(0.0, np.eye(4), np.zeros(3), np.zeros(3)))
    assert kernels_cached()
    assert compile_notice() == "compiled core: cached"


def test_a_changed_kernel_source_drops_every_kernel_cache(tmp_path):
    """A cached kernel keeps the machine code of the kernels it calls from other files:
    when any kernel source changes, every kernel cache goes (and only kernel caches)."""
    from cubix_mission.compile_cache import drop_stale_kernels, kernel_sources

    caller, callee, plain = (
        tmp_path / "cubix_mission" / "control.py",
        tmp_path / "sim" / "winch.py",
        tmp_path / "sim" / "notes.py",
    )
    for path, text in [(caller, "@njit\ndef f(): pass\n"), (callee, "@njit\ndef g(): pass\n")]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    plain.write_text("x = 1\n")
    assert kernel_sources(tmp_path) == [caller, callee]

    def caches():
        names = ["control.f-1.py311.nbi", "control.f-1.py311.1.nbc"]
        made = [caller.parent / "__pycache__" / n for n in names]
        made += [callee.parent / "__pycache__" / "winch.g-1.py311.nbi"]
        made += [plain.parent / "__pycache__" / "notes.py311.nbi"]  # not a kernel file's
        for path in made:
            path.parent.mkdir(exist_ok=True)
            path.write_text("cached")
        return made

    made = caches()
    assert drop_stale_kernels(tmp_path)  # no stamp yet: nothing known to be current
    assert [p.exists() for p in made] == [False, False, False, True]
    made = caches()
    assert not drop_stale_kernels(tmp_path)  # unchanged sources: the caches stay
    assert all(p.exists() for p in made)
    callee.write_text("@njit\ndef g(): return 1\n")  # only the callee's file changes
    assert drop_stale_kernels(tmp_path)
    assert [p.exists() for p in made] == [False, False, False, True]
