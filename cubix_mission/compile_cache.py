"""Where the compiled 1 kHz core is cached, whether it is (and so, what a first run
costs), and that no cached kernel is older than a kernel it calls.

The kernels are compiled with ``cache=True``: the first run compiles them (tens of
seconds on 2 cores, docs/performance.md) and stores the machine code; later runs
load it in well under a second. :func:`kernels_cached` looks for the cache index of
the main kernels without compiling anything, so the CLI can say what the wait is for.

numba keys a function's cache entry by its own file only: a kernel that calls a
kernel of another module keeps the callee's machine code from when it was
compiled (edit ``winch.py`` alone and ``control_kernels`` and ``sim.control_cycle``
would run the old winch law with no error). So the kernels are cached by the
*fingerprint* of every installed source file that holds a kernel
(:func:`kernel_fingerprint`; a test kernel also by the tests' kernel sources),
in a user-wide directory (:func:`kernel_cache_root`: ``$CUBIX_KERNEL_CACHE``, else
``$XDG_CACHE_HOME/cubix-mission/kernels``, else ``~/.cache/cubix-mission/kernels``),
one subdirectory per fingerprint and numba version (:func:`kernel_cache_key`).
:func:`use_kernel_cache`, called when the package
is imported, points numba there:

- an edit to any installed kernel source is a new fingerprint: every kernel compiles
  afresh, none runs stale code (an edit to a test kernel's: the test kernels do);
- the same sources, wherever they are (a fresh clone, ``pip install .`` and the
  source tree it came from, a reinstall, another virtual environment of the same
  Python and numba), load the kernels compiled before;
- the :data:`KEEP` most recently used fingerprints stay (about 7 MB each), older
  ones are removed.

When that directory cannot be written (or ``CUBIX_KERNEL_CACHE=in-tree``, or the
user set numba's own ``NUMBA_CACHE_DIR``), numba caches next to the modules
(``__pycache__``) and :func:`drop_stale_kernels` removes every kernel cache file
there when the fingerprint changed since they were written.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.util
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

__all__ = [
    "KEEP",
    "CACHE_ENV",
    "kernels_cached",
    "compile_notice",
    "dispatcher_cached",
    "drop_stale_kernels",
    "kernel_cache_key",
    "kernel_cache_location",
    "kernel_cache_root",
    "kernel_fingerprint",
    "kernel_sources",
    "use_kernel_cache",
]

#: the packages whose modules hold numba kernels (tests: kernels that call them)
_PACKAGES = ("cubix_mission", "sim", "drone", "tests")
#: the installed ones (the cache directory's fingerprint: an installed copy and its
#: source tree share it; ``tests`` kernels are stamped with their own sources too)
_PRODUCT = _PACKAGES[:3]
_STAMP = "compiled-kernels.sha256"
#: environment variable: the kernel cache's directory, or ``in-tree`` for numba's own
#: cache next to the modules
CACHE_ENV = "CUBIX_KERNEL_CACHE"
#: fingerprints kept in the kernel cache directory, the one in use included
KEEP = 4
#: a fingerprint's directory used this recently [s] is never removed (another process
#: may be running those sources)
_IN_USE_S = 600.0
_ROOT = Path(__file__).resolve().parents[1]
#: the fingerprint locator class, once it is in numba's list
_LOCATOR: type | None = None
#: the first failed save of a kernel (it is said once per process)
_SAVE_FAILED: list[OSError] = []
#: (source root, cache directory, fingerprint, fingerprint with the tests' kernels)
#: while the user-wide cache is in use
_ACTIVE: tuple[Path, Path, str, str] | None = None


def dispatcher_cached(dispatcher) -> bool:
    """True when a numba dispatcher has a cache index (it was compiled before)."""
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return bool(index) and os.path.exists(index)


def kernels_cached() -> bool:
    """True when the kernels a run calls first (controllers, trajectory, odometry) have
    a cache index: they were compiled on this machine before."""
    from cubix_mission import control_kernels, odometry_kernels, trajectory_kernel

    return all(
        dispatcher_cached(d)
        for d in (
            control_kernels.pose_control_kernel,
            control_kernels.direct_tension_kernel,
            trajectory_kernel.sample_trajectory,
            odometry_kernels.odometry_filter_update,
        )
    )


def compile_notice() -> str:
    """One line for the console: cached, or what the first run will do."""
    if kernels_cached():
        return "compiled core: cached"
    return (
        "compiled core: not cached yet; this first run compiles it (about 30-60 s on "
        "2 cores) and caches it for later runs"
    )


def kernel_cache_location() -> str:
    """One line for the console: where the kernels are cached."""
    active = _ACTIVE
    if active is not None:
        return f"kernel cache: {active[1]} (shared by every copy of these sources)"
    if os.environ.get("NUMBA_CACHE_DIR"):
        return f"kernel cache: numba's, in NUMBA_CACHE_DIR ({os.environ['NUMBA_CACHE_DIR']})"
    return "kernel cache: numba's, next to the modules (__pycache__)"


def _kernel_files(root: Path | None, packages: tuple) -> list[tuple[Path, bytes]]:
    """``(path, contents)`` of the source files of ``packages`` that define numba
    kernels, package by package, sorted (each file read once; unreadable ones skipped)."""
    root = _ROOT if root is None else root
    out = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            try:
                text = path.read_bytes()
            except OSError:
                continue
            if b"njit" in text:
                out.append((path, text))
    return out


def _digest(files: list[tuple[Path, bytes]]) -> str:
    digest = hashlib.sha256()
    for path, text in files:
        digest.update(path.name.encode())
        digest.update(text)
    return digest.hexdigest()


def kernel_sources(root: Path | None = None, packages: tuple = _PACKAGES) -> list[Path]:
    """The source files of the kernel packages that define numba kernels, sorted."""
    return [path for path, _ in _kernel_files(root, packages)]


def kernel_fingerprint(root: Path | None = None, packages: tuple = _PRODUCT) -> str:
    """sha256 of the names and contents of :func:`kernel_sources` of ``packages`` (hex)."""
    return _digest(_kernel_files(root, packages))


def kernel_cache_key(fingerprint: str | None = None) -> str:
    """The name of the kernel cache's directory for ``fingerprint`` (default: of the
    installed sources) and this numba: two virtual environments with different numba
    versions keep their own (numba would reject the other's entries and overwrite
    them, so each switch would compile afresh)."""
    import importlib.metadata

    fingerprint = kernel_fingerprint() if fingerprint is None else fingerprint
    try:
        numba_version = importlib.metadata.version("numba")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - numba is required
        numba_version = "unknown"
    key = hashlib.sha256(f"{fingerprint} numba {numba_version}".encode()).hexdigest()
    return key[:24]


def kernel_cache_root() -> Path | None:
    """The user-wide kernel cache directory (module docstring), or None for numba's
    in-tree cache (``CUBIX_KERNEL_CACHE=in-tree`` or empty, or ``NUMBA_CACHE_DIR`` set)."""
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        value = value.strip()
        return None if value in ("", "in-tree") else Path(value).expanduser()
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None  # numba's own setting: its cache, where the user put it
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "cubix-mission" / "kernels"


def use_kernel_cache(root: Path | None = None, cache_root: Path | None = None) -> Path | None:
    """Cache the kernels of the sources under ``root`` (the installed packages) by their
    fingerprint in ``cache_root`` (default :func:`kernel_cache_root`): the directory
    used, or None when numba caches in-tree (then :func:`drop_stale_kernels` has run).
    Call it before any kernel module is imported. Never raises."""
    global _ACTIVE
    root = _ROOT if root is None else Path(root).resolve()
    cache_root = kernel_cache_root() if cache_root is None else Path(cache_root)
    _ACTIVE = None
    try:
        files = _kernel_files(root, _PACKAGES)
    except OSError:
        return None
    with_tests = _digest(files)
    if cache_root is not None:
        fingerprint = _digest([f for f in files if f[0].relative_to(root).parts[0] in _PRODUCT])
        directory = cache_root / kernel_cache_key(fingerprint)
        try:
            directory.mkdir(parents=True, exist_ok=True)
            tempfile.TemporaryFile(dir=directory).close()  # writable (and not full)
            os.utime(directory)  # most recently used
        except OSError:
            pass
        else:
            _ACTIVE = (root, directory, fingerprint, with_tests)
            if _locator_hook():
                _prune(cache_root, directory)
                return directory
            _ACTIVE = None
    drop_stale_kernels(root, with_tests)
    return None


def _locator_hook() -> bool:
    """Have numba look up our kernels' caches with the fingerprint locator: at once when
    numba is loaded, else right after its caching module loads (``import cubix_mission``
    stays free of numba: the light commands do not pay its 0.4 s). False when this numba
    has no locator list to join (then the in-tree cache is used)."""
    caching = sys.modules.get("numba.core.caching")
    if caching is not None:
        return _install_locator(caching)
    if not any(isinstance(f, _AfterNumbaCaching) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterNumbaCaching())
    return True


def _in_tree() -> None:
    """Fall back to numba's in-tree cache, its stale kernels dropped."""
    global _ACTIVE
    if _ACTIVE is not None:
        root, *_, with_tests = _ACTIVE
        _ACTIVE = None
        drop_stale_kernels(root, with_tests)


def _install_locator(caching) -> bool:
    """Put the fingerprint locator first in numba's cache locators (once); False when this
    numba has no locator list to join."""
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    locators = getattr(impl, "_locator_classes", None)
    if not isinstance(locators, list) or not hasattr(caching, "_CacheLocator"):
        return False  # pragma: no cover - depends on numba's internals
    global _LOCATOR
    if _LOCATOR is None:
        _LOCATOR = _fingerprint_locator_class(caching._CacheLocator)
        locators.insert(0, _LOCATOR)
        _tolerate_failed_saves(getattr(caching, "Cache", None))
    return True


def _tolerate_failed_saves(cache_class) -> None:
    """A kernel the fingerprint cache cannot store (a full disk, a quota) still runs, as
    compiled in memory, and the console says so once; numba itself would raise out of
    the kernel's first call (before a run starts: a traceback, not a mission)."""
    save = getattr(cache_class, "save_overload", None)
    if save is None or getattr(save, "tolerates_failed_saves", False):
        return  # pragma: no cover - depends on numba's internals

    def save_overload(self, sig, data):
        try:
            save(self, sig, data)
        except OSError as e:
            locator = getattr(getattr(self, "_impl", None), "locator", None)
            if _LOCATOR is None or not isinstance(locator, _LOCATOR):
                raise
            if not _SAVE_FAILED:
                _SAVE_FAILED.append(e)
                print(
                    f"kernel cache: cannot store the compiled core in "
                    f"{locator.get_cache_path()} ({e.strerror or e}); it runs uncached",
                    file=sys.stderr,
                    flush=True,
                )

    save_overload.tolerates_failed_saves = True
    cache_class.save_overload = save_overload


class _AfterNumbaCaching(importlib.abc.MetaPathFinder):
    """Finds ``numba.core.caching`` as the other finders do and, once the module has
    run, installs the fingerprint locator (before any kernel is decorated: numba picks
    a kernel's locator then). Removes itself."""

    def find_spec(self, name, path=None, target=None):
        if name != "numba.core.caching":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:  # pragma: no cover - a broken numba
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_install(module) -> None:
            exec_module(module)
            if _ACTIVE is not None and not _install_locator(module):
                _in_tree()  # pragma: no cover - depends on numba's internals

        spec.loader.exec_module = exec_and_install
        return spec


def _fingerprint_locator_class(base: type) -> type:
    """numba's cache locator (a subclass of numba's ``_CacheLocator``, ``base``) for the
    kernels of :data:`_PACKAGES` under the active root: the fingerprint's directory, the
    fingerprint as every installed source's stamp (a test kernel's: the fingerprint
    with the tests' kernel sources)."""

    class _FingerprintLocator(base):
        def __init__(self, py_func, path: str, stamp: str):
            self._lineno = py_func.__code__.co_firstlineno
            self._path, self._stamp = path, stamp

        def get_cache_path(self) -> str:
            return self._path

        def get_source_stamp(self) -> str:
            return self._stamp

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            active = _ACTIVE
            if active is None:
                return None
            root, directory, product, with_tests = active
            try:
                relative = Path(py_file).resolve().relative_to(root)
            except (ValueError, OSError):
                return None  # not one of ours: numba's own locators decide
            if len(relative.parts) < 2 or relative.parts[0] not in _PACKAGES:
                return None
            stamp = with_tests if relative.parts[0] not in _PRODUCT else product
            self = cls(py_func, str(directory.joinpath(*relative.parts[:-1])), stamp)
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    return _FingerprintLocator


def _prune(cache_root: Path, current: Path) -> None:
    """Remove the fingerprint directories beyond the :data:`KEEP` most recently used
    (never ``current`` nor one used in the last :data:`_IN_USE_S`)."""
    try:
        entries = [(p.stat().st_mtime, p) for p in cache_root.iterdir() if p.is_dir()]
    except OSError:
        return
    entries.sort(reverse=True)
    now = time.time()
    for mtime, path in entries[KEEP:]:
        if path != current and now - mtime > _IN_USE_S:
            shutil.rmtree(path, ignore_errors=True)


def drop_stale_kernels(root: Path | None = None, fingerprint: str | None = None) -> bool:
    """Remove every in-tree kernel cache file when a kernel source changed since the
    caches were stamped (module docstring); True when it removed anything. Never
    raises: a read-only install keeps its caches as they are."""
    root = _ROOT if root is None else root
    try:
        files = _kernel_files(root, _PACKAGES)
        fingerprint = _digest(files) if fingerprint is None else fingerprint
        stamp = root / "cubix_mission" / "__pycache__" / _STAMP
        if stamp.is_file() and stamp.read_text().strip() == fingerprint:
            return False
        removed = False
        for path, _ in files:
            cache = path.parent / "__pycache__"
            for entry in cache.glob(f"{path.stem}.*.nb[ic]") if cache.is_dir() else ():
                entry.unlink(missing_ok=True)
                removed = True
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(fingerprint + "\n")
        return removed
    except OSError:
        return False
