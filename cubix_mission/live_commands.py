"""Operator commands from the live view: a client-published ``/cubix/command`` channel.

The live view (:mod:`cubix_mission.live`) lets clients publish (the Foxglove
WebSocket protocol's ``clientPublish`` capability, JSON encoding only). A client
advertises a channel on topic :data:`COMMAND_TOPIC` with encoding ``json`` and sends
messages such as ``{"command": "pause"}`` (``pause``, ``resume``, ``abort``,
``safe_stop``; Foxglove's Publish panel does this). Each is queued for the
executor (:mod:`cubix_mission.mission.commands_queue`), which answers it on
``/mission/command`` (logged, and so sent live to every subscriber).

Hostile input: messages on other topics or encodings, from channels never
advertised, longer than :data:`MAX_MESSAGE` bytes, not JSON, nested deeper than
the log's JSON bound, or without a string ``command`` are dropped and counted
(:attr:`LiveCommands.refused`); more than :data:`MAX_CHANNELS` advertised channels
are ignored. Nothing a client sends reaches the run but a queued command name.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

__all__ = ["COMMAND_TOPIC", "MAX_MESSAGE", "MAX_CHANNELS", "LiveCommands"]

log = logging.getLogger(__name__)

#: the topic clients publish commands on
COMMAND_TOPIC = "/cubix/command"
#: longest command message [bytes]
MAX_MESSAGE = 1024
#: client channels on the command topic at most (all clients together)
MAX_CHANNELS = 64


class LiveCommands:
    """Client messages on :data:`COMMAND_TOPIC` to a command sink (module docstring).

    Attributes:
        sink: ``submit(name, source, reply)`` of the executor's command queue, set
            when the run starts (commands before that are refused).
        accepted, refused: messages queued / dropped so far.
    """

    def __init__(self, sink: Callable[..., bool] | None = None) -> None:
        self.sink = sink
        self.accepted = 0
        self.refused = 0
        self._channels: set[tuple[int, int]] = set()
        self._lock = threading.Lock()

    # the server's callbacks (they run on the server's threads) ----------------------------
    def on_client_advertise(self, client: Any, channel: Any) -> None:
        if channel.topic != COMMAND_TOPIC:
            return
        if channel.encoding != "json":
            self._refuse(f"{COMMAND_TOPIC} channel with encoding {channel.encoding!r}, not json")
            return
        with self._lock:
            if len(self._channels) >= MAX_CHANNELS:
                self._refuse(f"more than {MAX_CHANNELS} {COMMAND_TOPIC} channels")
                return
            self._channels.add((int(client.id), int(channel.id)))

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        with self._lock:
            self._channels.discard((int(client.id), int(client_channel_id)))

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        with self._lock:
            known = (int(client.id), int(client_channel_id)) in self._channels
        if not known:
            return  # another client topic: not ours
        name = self._command_of(data)
        if name is None:
            return
        sink = self.sink
        if sink is None:
            self._refuse("no run to command yet")
            return
        self.accepted += 1
        sink(name, "live", None)

    def _command_of(self, data: bytes) -> str | None:
        from cubix_mission.errors import LogError
        from cubix_mission.schemas.validation import loads_json

        if len(data) > MAX_MESSAGE:
            self._refuse(f"a {COMMAND_TOPIC} message of {len(data)} bytes (at most {MAX_MESSAGE})")
            return None
        try:
            doc = loads_json(bytes(data), COMMAND_TOPIC)
        except (LogError, ValueError, RecursionError):
            self._refuse(f"a {COMMAND_TOPIC} message that is not JSON")
            return None
        name = doc.get("command") if isinstance(doc, dict) else None
        if not isinstance(name, str) or not name:
            self._refuse(f'a {COMMAND_TOPIC} message without a "command" string')
            return None
        return name[:32]  # the executor refuses unknown names, and logs them

    def _refuse(self, why: str) -> None:
        self.refused += 1
        log.warning("live view: refused %s", why)
