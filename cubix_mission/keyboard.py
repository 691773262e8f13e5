"""Operator keys while a mission runs on a terminal: pause, resume, abort, safe stop.

``cubix-mission run`` on a terminal (stdin a TTY, and not ``--json``) reads single
keys without Enter (:data:`KEYS`): ``p`` pause, ``r`` resume, ``a`` abort (the
operator's stop, as Ctrl-C), ``s`` safe stop (the run fails). Each key is queued
for the executor (:mod:`cubix_mission.mission.commands_queue`), which answers it;
the answer is printed. Other keys are ignored.

The terminal is put in cbreak mode (keys arrive one by one, no echo; Ctrl-C still
signals) and restored on :meth:`KeyboardCommands.close`, also when the run fails.
A thread reads at most :data:`_READ_BYTES` bytes per wake-up, waiting at most
:data:`_POLL` s in ``select`` so it stops promptly; stdin that is not a TTY (a
pipe, a file, a test runner) is never read.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import sys
import threading
from typing import IO, Any

__all__ = ["KEYS", "KeyboardCommands", "HINT"]

log = logging.getLogger(__name__)

#: key -> command
KEYS = {"p": "pause", "r": "resume", "a": "abort", "s": "safe_stop"}
#: printed when the keys are live
HINT = "keys: p pause, r resume, a abort, s safe stop"
_POLL = 0.1  #: longest wait for a key [s]
_READ_BYTES = 64  #: bytes read per wake-up at most


class KeyboardCommands:
    """Keys from a TTY to a command queue (module docstring).

    Args:
        queue: the executor's :class:`~cubix_mission.mission.commands_queue.CommandQueue`.
        stdin: the terminal (default ``sys.stdin``); nothing happens unless it is a TTY.
        out: where answers are printed (None: not printed).
    """

    def __init__(self, queue: Any, stdin: IO[str] | None = None, out: IO[str] | None = None):
        self.queue = queue
        self.stdin = sys.stdin if stdin is None else stdin
        self.out = out
        self.keys_read = 0
        self._fd: int | None = None
        self._saved: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def active(self) -> bool:
        return self._thread is not None

    def start(self) -> KeyboardCommands:
        """Start reading if stdin is a TTY (else do nothing)."""
        try:
            fd = self.stdin.fileno()
            if not os.isatty(fd):
                return self
        except (AttributeError, OSError, ValueError):
            return self
        try:
            import termios
            import tty

            self._saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)
        except (ImportError, OSError) as e:  # not a POSIX terminal: no keys
            log.debug("keyboard commands off: %s", e)
            return self
        self._fd = fd
        self._thread = threading.Thread(target=self._loop, name="keyboard", daemon=True)
        self._thread.start()
        if self.out is not None:
            print(HINT, file=self.out, flush=True)
        return self

    def close(self) -> None:
        """Stop reading and restore the terminal."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._fd is not None and self._saved is not None:
            import termios

            try:
                termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            except OSError as e:
                log.warning("could not restore the terminal: %s", e)
        self._fd = self._saved = None

    def _loop(self) -> None:
        fd = self._fd
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([fd], [], [], _POLL)
                data = os.read(fd, _READ_BYTES) if ready else b""
            except OSError:
                return  # the terminal went away
            if ready and not data:
                return  # end of input
            for char in data.decode("ascii", "ignore").lower():
                name = KEYS.get(char)
                if name is not None:
                    self.keys_read += 1
                    self.queue.submit(name, "keyboard", self._answer)

    def _answer(self, accepted: bool, message: str) -> None:
        if self.out is not None:
            word = "" if accepted else "refused: "
            with contextlib.suppress(OSError, ValueError):
                print(f"\n{word}{message}", file=self.out, flush=True)
