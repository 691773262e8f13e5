"""The CLI says whether the compiled core is cached (the first run after an install
compiles it for tens of seconds)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from cubix_mission.compile_cache import compile_notice, kernels_cached
from cubix_mission.control import DirectTensionController, PoseController
from cubix_mission.kinematics import WireLayout
from cubix_mission.odometry import OdometryFilter, OdometrySample
from cubix_mission.robot import load_robot
from cubix_mission.trajectory import Pose, Trajectory


def _version(env: dict) -> str:
    """What ``cubix-mission --version`` prints in a fresh process with ``env``."""
    return subprocess.run(
        [sys.executable, "-m", "cubix_mission.launcher", "--version"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    ).stdout


def test_an_empty_cache_is_reported_as_a_compile_to_come(tmp_path):
    from cubix_mission.compile_cache import CACHE_ENV

    env = {k: v for k, v in os.environ.items() if k != CACHE_ENV}  # numba's own cache:
    env["NUMBA_CACHE_DIR"] = str(tmp_path)  # an empty one
    out = _version(env)
    assert out.splitlines()[0].startswith("cubix-mission ")
    assert "not cached yet" in out
    assert f"kernel cache: numba's, in NUMBA_CACHE_DIR ({tmp_path})" in out
    assert not list(tmp_path.rglob("*.nbc"))  # asking compiles nothing


def test_version_names_the_fingerprint_directory_of_a_new_kernel_cache(tmp_path):
    from cubix_mission.compile_cache import CACHE_ENV, kernel_cache_key

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env[CACHE_ENV] = str(tmp_path)
    out = _version(env)
    assert "not cached yet" in out
    directory = tmp_path / kernel_cache_key()
    assert f"kernel cache: {directory} (shared by every copy of these sources)" in out
    assert [p.name for p in tmp_path.iterdir()] == [directory.name]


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


# -- the user-wide cache, keyed by the fingerprint of every kernel source -----------------

_PROBE = """
import json, sys
if sys.argv[2] == "numba first":
    import numba  # noqa: F401  (the locator then goes in at once, not on numba's import)
from cubix_mission.compile_cache import use_kernel_cache
used = use_kernel_cache(root=".", cache_root=sys.argv[1])
import sim.kern
kernels = [sim.kern.f]
try:
    import tests.tk
    kernels.append(tests.tk.h)
except ImportError:  # an installed copy: no tests
    pass
print(json.dumps({
    "dir": None if used is None else str(used),
    "values": [k(1.0) for k in kernels],
    "hits": [sum(k.stats.cache_hits.values()) for k in kernels],
    "path": sim.kern.f._cache._cache_path,
}))
"""


def _clone(directory, tests: bool = True) -> None:
    """A source tree: ``sim.kern.f``, a kernel ``sim.other.g`` it does not call, and (with
    ``tests``) a test kernel ``tests.tk.h``."""
    files = {
        "sim/kern.py": "@njit(cache=True)\ndef f(x):\n    return x + 1\n",
        "sim/other.py": "@njit(cache=True)\ndef g(x):\n    return 2 * x\n",
        "tests/tk.py": "@njit(cache=True)\ndef h(x):\n    return 3 * x\n",
    }
    for name, text in files.items():
        if tests or not name.startswith("tests"):
            path = directory / name
            path.parent.mkdir(parents=True, exist_ok=True)
            (path.parent / "__init__.py").write_text("")
            path.write_text("from numba import njit\n\n\n" + text)


def _probe(clone, cache, order: str = "cubix first") -> dict:
    import json

    done = subprocess.run(
        [sys.executable, "-c", _PROBE, str(cache), order],
        cwd=clone,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def _edit(path, old: str, new: str) -> None:
    path.write_text(path.read_text().replace(old, new))


def test_clones_of_the_same_sources_share_kernels_and_any_kernel_edit_compiles_afresh(tmp_path):
    cache = tmp_path / "cache"
    a, b, installed = tmp_path / "a", tmp_path / "b", tmp_path / "site"
    _clone(a)
    _clone(b)
    _clone(installed, tests=False)
    first = _probe(a, cache)
    assert (first["values"], first["hits"]) == ([2.0, 3.0], [0, 0])
    assert first["path"] == str(Path(first["dir"]) / "sim")  # in the fingerprint's dir
    again = _probe(b, cache)  # another clone of the same sources
    assert (again["dir"], again["values"], again["hits"]) == (first["dir"], [2.0, 3.0], [1, 1])
    # an installed copy (no tests) shares the kernels of the tree it came from (and with
    # numba loaded before the package, the locator goes in at once, not on its import)
    assert _probe(installed, cache, "numba first")["hits"] == [1]
    # an edit to a kernel file f does not call: numba alone would load f from its cache
    # (its own file did not change); the fingerprint compiles every kernel afresh
    _edit(b / "sim" / "other.py", "2 * x", "4 * x")
    edited = _probe(b, cache)
    assert edited["dir"] != first["dir"] and edited["hits"] == [0, 0]
    # a test kernel's edit: the test kernels compile afresh, the installed ones load
    _edit(b / "tests" / "tk.py", "3 * x", "5 * x")
    tested = _probe(b, cache)
    assert (tested["dir"], tested["values"], tested["hits"]) == (edited["dir"], [2.0, 5.0], [1, 0])


def test_an_unwritable_cache_directory_falls_back_to_the_in_tree_cache(tmp_path):
    a = tmp_path / "a"
    _clone(a)
    not_a_directory = tmp_path / "file"
    not_a_directory.write_text("")
    got = _probe(a, not_a_directory)
    assert got["dir"] is None and got["values"] == [2.0, 3.0]
    assert got["path"] == str(a / "sim" / "__pycache__")


def test_only_the_most_recently_used_fingerprints_are_kept(tmp_path):
    import time

    from cubix_mission.compile_cache import KEEP, use_kernel_cache

    a, cache = tmp_path / "a", tmp_path / "cache"
    _clone(a)
    now = time.time()
    # used in the last minutes (another process may be running those sources): kept,
    # even beyond the KEEP most recent; used hours ago and beyond them: removed
    recent = [cache / f"recent{i}" for i in range(KEEP)]
    old = [cache / f"old{i}" for i in range(3)]
    for path, age in [
        *((p, 10.0 * (i + 1)) for i, p in enumerate(recent)),
        *((p, 3600.0 * (i + 1)) for i, p in enumerate(old)),
    ]:
        path.mkdir(parents=True)
        os.utime(path, (now - age,) * 2)
    try:
        used = use_kernel_cache(root=a, cache_root=cache)
    finally:
        use_kernel_cache()  # this session's sources again
    assert used is not None and used.parent == cache
    kept = sorted(p.name for p in cache.iterdir())
    assert kept == sorted([used.name, *(p.name for p in recent)])


def test_where_the_kernel_cache_is(monkeypatch, tmp_path):
    from cubix_mission.compile_cache import CACHE_ENV, kernel_cache_root

    for name in (CACHE_ENV, "NUMBA_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert kernel_cache_root() == tmp_path / ".cache" / "cubix-mission" / "kernels"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert kernel_cache_root() == tmp_path / "xdg" / "cubix-mission" / "kernels"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))  # numba's own choice
    assert kernel_cache_root() is None
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "mine"))
    assert kernel_cache_root() == tmp_path / "mine"
    monkeypatch.setenv(CACHE_ENV, "in-tree")
    assert kernel_cache_root() is None


def test_each_numba_version_keeps_its_own_kernel_cache(monkeypatch):
    """numba rejects another version's cache entries and overwrites them: two virtual
    environments with different numba would compile afresh at each switch."""
    import importlib.metadata

    from cubix_mission.compile_cache import kernel_cache_key

    here = kernel_cache_key("f" * 64)
    assert kernel_cache_key("f" * 64) == here != kernel_cache_key("e" * 64)
    real = importlib.metadata.version
    monkeypatch.setattr(
        importlib.metadata, "version", lambda name: "0.1" if name == "numba" else real(name)
    )
    assert kernel_cache_key("f" * 64) != here


_FULL_DISK = """
import errno, sys
import numba.core.caching as caching

def full(self, name, data):
    raise OSError(errno.ENOSPC, "No space left on device")

caching.IndexDataCacheFile._save_data = full
from cubix_mission.compile_cache import use_kernel_cache
use_kernel_cache(root=".", cache_root=sys.argv[1])
import sim.kern, sim.other
print(sim.kern.f(1.0), sim.other.g(1.0))
"""


def test_a_full_disk_leaves_the_kernels_running_uncached_and_says_so_once(tmp_path):
    a = tmp_path / "a"
    _clone(a)
    done = subprocess.run(
        [sys.executable, "-c", _FULL_DISK, str(tmp_path / "cache")],
        cwd=a,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["2.0", "2.0"]
    said = [line for line in done.stderr.splitlines() if line.startswith("kernel cache:")]
    assert len(said) == 1 and "No space left on device" in said[0] and "uncached" in said[0]
