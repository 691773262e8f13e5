"""Operator commands for a running mission: a thread-safe queue the executor drains.

The keyboard (:mod:`cubix_mission.keyboard`), the live view's ``/cubix/command``
channel (:mod:`cubix_mission.live_commands`) and the MAVLink component
(:mod:`cubix_mission.mavlink_component`) each run on threads of their own; they
:meth:`CommandQueue.put` a :class:`Command`, and the executor takes them at the
mission rate (100 Hz) on its own thread (:mod:`cubix_mission.mission.pause`), where
each is accepted or refused, logged on ``/mission/command`` and answered through its
``reply`` callback. ``put`` never blocks: a full queue refuses the command at once.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["COMMANDS", "SOURCES", "Command", "CommandQueue", "MAX_PENDING"]

#: what an operator can ask of a running mission
COMMANDS = ("pause", "resume", "abort", "safe_stop")
#: where a command came from (logged with it)
SOURCES = ("keyboard", "live", "mavlink", "test")
#: commands waiting at most; more are refused at once (a flood cannot grow memory)
MAX_PENDING = 64

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Command:
    """One operator command.

    Attributes:
        name: one of :data:`COMMANDS` (anything else is refused, and logged, by the
            executor).
        source: one of :data:`SOURCES`.
        reply: called once, on the executor's thread, with ``(accepted, message)``;
            it must not block (the MAVLink component queues its ``COMMAND_ACK``).
    """

    name: str
    source: str
    reply: Callable[[bool, str], None] | None = None

    def answer(self, accepted: bool, message: str) -> None:
        """Call ``reply`` (its exceptions are swallowed: a client's problem)."""
        if self.reply is not None:
            try:
                self.reply(accepted, message)
            except Exception as e:  # noqa: BLE001 - never take the run down
                log.debug("reply to %s from %s raised: %r", self.name, self.source, e)


class CommandQueue:
    """A bounded, thread-safe FIFO of :class:`Command`."""

    def __init__(self, maxlen: int = MAX_PENDING) -> None:
        self._items: deque[Command] = deque()
        self._lock = threading.Lock()
        self.maxlen = int(maxlen)
        self.closed_reason: str | None = None

    def put(self, command: Command) -> bool:
        """Queue ``command``; False (and ``reply(False, ...)``) when the queue is full or
        closed. Never blocks."""
        with self._lock:
            refusal = self.closed_reason
            if refusal is None and len(self._items) >= self.maxlen:
                refusal = f"too many pending commands ({self.maxlen})"
            if refusal is None:
                self._items.append(command)
                return True
        command.answer(False, refusal)
        return False

    def submit(self, name: str, source: str, reply=None) -> bool:
        """``put(Command(name, source, reply))``."""
        return self.put(Command(str(name), str(source), reply))

    def drain(self) -> list[Command]:
        """Every queued command, oldest first (the queue is emptied)."""
        with self._lock:
            items = list(self._items)
            self._items.clear()
        return items

    def close(self, reason: str) -> list[Command]:
        """Refuse every later command with ``reason``; returns those still queued."""
        with self._lock:
            self.closed_reason = reason
        return self.drain()
