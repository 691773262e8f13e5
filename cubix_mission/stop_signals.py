"""The signals that stop a run, and what they do before the run has started.

Shared by the console script (:mod:`cubix_mission.launcher`, which installs
:func:`startup_signal` first thing) and the CLI (:mod:`cubix_mission.cli`, which
takes the signals over for the run); a module of its own so that neither
imports the other's module back. Imports nothing heavy.
"""

from __future__ import annotations

import os
import signal

__all__ = [
    "STOP_SIGNALS",
    "EXIT_STOPPED",
    "StartupInterrupted",
    "pending_stop",
    "raise_if_stopped",
    "startup_signal",
]

#: the signals that stop a run safely (Ctrl-C, kill, a closed terminal)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

EXIT_STOPPED = 130


class StartupInterrupted(BaseException):
    """A stop signal before the run began: nothing moved. A ``BaseException``, like
    ``KeyboardInterrupt``, so the ``except Exception`` of a library doing start-up work
    (a cache load, a plugin import) cannot swallow it and let the run start anyway."""


#: stop signals that arrived during an import, for :func:`raise_if_stopped`
_pending: list[str] = []


#: code a stop must not be raised in: imports (extension modules initialising) and
#: numba/llvmlite, whose compile and cache load call back into Python from C (an
#: exception there is printed and swallowed, and the run would start anyway)
_DEFER_IN = ("<frozen importlib", f"{os.sep}numba{os.sep}", f"{os.sep}llvmlite{os.sep}")


def _must_defer(frame) -> bool:
    """Whether ``frame`` runs inside an import or numba's machinery (:data:`_DEFER_IN`)."""
    while frame is not None:
        name = frame.f_code.co_filename
        if name.startswith(_DEFER_IN[0]) or _DEFER_IN[1] in name or _DEFER_IN[2] in name:
            return True
        frame = frame.f_back
    return False


def startup_signal(signum, frame):
    """Before the run: end the command at once, except inside an import or numba's
    compile machinery, where the signal is kept for :func:`raise_if_stopped` (raising
    in the middle of an extension module's initialisation can crash the interpreter:
    a SIGINT 0.3 s into the start-up ended in a segmentation fault, no message; raised
    in llvmlite's cache callback it was printed and swallowed, and the run went on)."""
    name = signal.Signals(signum).name
    if _must_defer(frame):
        _pending.append(name)
        return
    raise StartupInterrupted(name)


def raise_if_stopped() -> None:
    """Raise :class:`StartupInterrupted` for a stop signal kept during an import."""
    if _pending:
        name = _pending[0]
        _pending.clear()
        raise StartupInterrupted(name)


def pending_stop() -> str | None:
    """The first stop signal kept during an import (its name; taken, so it is handed on
    once), if any: once the run's own handler is in place, the CLI hands it to the
    executor as if it had arrived then."""
    name = _pending[0] if _pending else None
    _pending.clear()
    return name
