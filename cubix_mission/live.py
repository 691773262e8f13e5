"""Live view: a run's topics served over the Foxglove WebSocket protocol as they are logged.

``cubix-mission run MISSION --live [PORT]`` wraps the run's :class:`~cubix_mission.log.RunLogger`
in a :class:`LiveLogger`: every message is encoded once, written to the MCAP log and
then handed to a :class:`LiveView`, a foxglove-sdk WebSocket server with a context of
its own and one channel per topic (the project's fixed topics and the mission's drone
topics from the start, see :meth:`LiveView._known_topics`; others when first written). The
topics and schemas are the log's (:mod:`cubix_mission.schemas`, ``docs/log-topics.md``),
so Foxglove shows a live run with the layout it uses for a log
(``docs/foxglove-layout.json``).

Safety of the run comes first:

- the server listens on loopback only (:data:`LOOPBACK`); any other address is refused
  (the protocol has no authentication);
- a server that cannot start is a :class:`~cubix_mission.errors.ConfigError` raised by
  :meth:`LiveLogger.open`, before the run starts;
- publishing never raises: a send error is counted and logged (rate-limited), a slow
  client loses its oldest messages (the SDK's per-client backlog), a client that goes
  away changes nothing for the run;
- :meth:`LiveLogger.close` closes the log, then stops the server (on success, on a
  fault and on Ctrl-C alike: the CLI closes its logger in a ``finally``).

Topics written once per run (:data:`LATCHED_TOPICS`, the static scene) are sent again
when a client subscribes to them, so a viewer that connects late still draws the trees
and anchors.
"""

from __future__ import annotations

import argparse
import json
import logging
import socket
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from cubix_mission.errors import ConfigError

# The CLI builds its parser from this module: numpy, the schemas and foxglove are
# imported when a live view is made, not here.

__all__ = [
    "LOOPBACK",
    "DEFAULT_PORT",
    "LATCHED_TOPICS",
    "SUBPROTOCOL",
    "LiveView",
    "LiveLogger",
    "add_live_arguments",
    "parse_live_port",
    "with_live_view",
    "live_fields",
    "pace_real_time",
]

log = logging.getLogger(__name__)

#: the only address the live view listens on
LOOPBACK = "127.0.0.1"
#: ``--live`` without a port (Foxglove's default WebSocket port)
DEFAULT_PORT = 8765
#: topics written once per run, sent again to a client that subscribes later
#: (``cubix_mission.schemas.topics.SCENE_STATIC``)
LATCHED_TOPICS = frozenset({"/scene/static"})
#: the WebSocket subprotocol foxglove-sdk 0.30 accepts (the Foxglove WebSocket protocol
#: under its current name; clients that offer only ``foxglove.websocket.v1`` are refused)
SUBPROTOCOL = "foxglove.sdk.v1"
#: longest wall time [s] between two warnings about failed sends
_WARN_PERIOD = 10.0
#: longest wall time [s] ``close()`` waits for the port to close
_CLOSE_TIMEOUT = 1.0
_LOOPBACK_NAMES = (LOOPBACK, "localhost")


def _check_port(port: int) -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ConfigError(
            f"live view port must be an integer in 0..65535 (0: any free port), got {port!r}"
        )
    return port


def _refuse_host(host: str) -> ConfigError:
    return ConfigError(
        f"the live view listens on {LOOPBACK} only, not {host!r}: the Foxglove WebSocket "
        "protocol has no authentication; to watch from another machine, forward the port "
        f"(e.g. ssh -L 8765:{LOOPBACK}:8765 HOST)"
    )


def parse_live_port(text: str) -> int:
    """The port of ``--live PORT`` (``PORT``, or ``127.0.0.1:PORT`` / ``localhost:PORT``).

    Raises:
        argparse.ArgumentTypeError: not a port, or another host than loopback.
    """
    host, sep, port = text.rpartition(":")
    try:
        if sep and host.strip("[]") not in _LOOPBACK_NAMES:
            raise _refuse_host(host)
        try:
            value = int(port)
        except ValueError:
            raise ConfigError(
                f"live view port must be an integer in 0..65535 (0: any free port), got {port!r}"
            ) from None
        return _check_port(value)
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from e


def add_live_arguments(parser: argparse.ArgumentParser) -> None:
    """``--live [PORT]`` and ``--realtime`` of ``cubix-mission run``."""
    parser.add_argument(
        "--live",
        nargs="?",
        const=DEFAULT_PORT,
        type=parse_live_port,
        metavar="PORT",
        help=f"serve the run to Foxglove on ws://{LOOPBACK}:PORT (default {DEFAULT_PORT}; "
        "0: any free port); see docs/cli.md",
    )
    parser.add_argument("--realtime", action="store_true", help="pace the simulation at real time")


def pace_real_time(world: Any, realtime: bool) -> None:
    """``--realtime``: hold a simulated world to at most one simulated second per wall
    second (a slower pacing already set stays). A world that is not a
    :class:`~cubix_mission.interfaces.PacedClock` (hardware) runs in real time anyway."""
    from cubix_mission.interfaces import PacedClock

    if realtime and isinstance(world, PacedClock):
        current = world.real_time_pacing
        world.real_time_pacing = 1.0 if current <= 0.0 else min(current, 1.0)


class LiveView:
    """A foxglove-sdk WebSocket server on loopback with one channel per topic.

    Args:
        port: TCP port; 0 picks a free one (read it back from :attr:`port`).
        host: must be loopback (``127.0.0.1`` or ``localhost``); bound as ``127.0.0.1``.
        name: the server name the client shows.
        drones: the mission's drone names (their topics are served from the start).
        message_backlog: messages queued per client before the oldest are dropped.
        commands: clients may publish operator commands on ``/cubix/command``
            (:class:`cubix_mission.live_commands.LiveCommands`); None: clients cannot
            publish.

    Raises:
        ConfigError: a bad port or a host other than loopback.
    """

    def __init__(
        self,
        port: int = DEFAULT_PORT,
        *,
        host: str = LOOPBACK,
        name: str = "cubix-mission",
        drones: Sequence[str] = (),
        message_backlog: int = 1024,
        commands: Any = None,
    ):
        if host not in _LOOPBACK_NAMES:
            raise _refuse_host(host)
        self.requested_port = _check_port(port)
        self.name = name
        self.drones = tuple(drones)
        self.message_backlog = int(message_backlog)
        self.commands = commands
        self.errors = 0  # failed sends
        self._extra: dict[str, Any] = {}  # topic -> TopicDefinition
        self._channels: dict[str, Any] = {}
        self._schemas: dict[str, Any] = {}
        self._latched: dict[str, tuple[bytes, int]] = {}
        self._resend: set[str] = set()
        self._lock = threading.Lock()
        self._server = None
        self._context = None
        self._warned_at = -float("inf")

    def start(self) -> LiveView:
        """Start the server.

        Raises:
            ConfigError: the server cannot start (port in use, foxglove-sdk missing).
        """
        try:
            import foxglove
        except ImportError as e:  # pragma: no cover - a declared dependency
            raise ConfigError("the live view needs the foxglove-sdk package") from e
        from cubix_mission.schemas import topic_definition

        self._foxglove, self._topic_definition = foxglove, topic_definition
        self._context = foxglove.Context()
        publish = {}
        if self.commands is not None:  # clients publish /cubix/command (JSON only)
            from foxglove.websocket import Capability

            publish = {"capabilities": [Capability.ClientPublish], "supported_encodings": ["json"]}
        try:
            self._server = foxglove.start_server(
                name=self.name,
                host=LOOPBACK,
                port=self.requested_port,
                context=self._context,
                server_listener=_Listener(self),
                message_backlog_size=self.message_backlog,
                **publish,
            )
        except Exception as e:  # the SDK raises RuntimeError("FoxgloveError: ...")
            raise ConfigError(
                f"live view: cannot serve on {LOOPBACK}:{self.requested_port}: {e}; "
                "choose another port (--live PORT), or --live 0 for any free port"
            ) from e
        try:
            for topic in self._known_topics():
                self._channel(topic)
        except BaseException:
            self.close()
            raise
        return self

    def _known_topics(self) -> list[str]:
        """The project's fixed topics and the drones' topics: their channels are made at
        start, before any client connects. foxglove-sdk 0.30 sends a new channel's
        ``advertise`` to the connected clients before it records the channel for them, so a
        client that subscribes at once can be refused (``Unknown channel ID``) and never
        see the topic; channels that exist when a client connects are advertised safely."""
        from cubix_mission.schemas import project_topics, topics

        fixed = [t for t in project_topics() if "<" not in t]
        return fixed + [topics.drone_topic(d, k) for d in self.drones for k in topics.DRONE_KINDS]

    @property
    def port(self) -> int:
        """The port the server listens on (after :meth:`start`)."""
        if self._server is None:
            raise ConfigError("the live view is not started")
        return int(self._server.port)

    @property
    def url(self) -> str:
        """``ws://127.0.0.1:PORT``, what Foxglove connects to."""
        return f"ws://{LOOPBACK}:{self.port}"

    def register_topic(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> None:
        """Serve a topic that is not a project topic (see ``RunLogger.register_topic``)."""
        from cubix_mission.schemas import TopicDefinition

        self._extra[topic] = TopicDefinition(topic, schema_name, dict(schema))

    def publish(self, topic: str, t: float, data: bytes) -> None:
        """Send one message encoded by :func:`encode_message` at run time ``t`` [s].

        Never raises: a failure is counted in :attr:`errors` and logged, at most once
        per 10 s of wall time.
        """
        if self._server is None:
            return
        try:
            ns = int(t * 1e9 + 0.5)  # log_time_ns(t): the log has checked t
            if topic in LATCHED_TOPICS:
                self._latched[topic] = (data, ns)
            if self._resend:
                self._send_latched()
            channel = self._channels.get(topic) or self._channel(topic)
            if channel is not None:
                channel.log(data, log_time=ns)
        except Exception as e:  # the run goes on whatever the viewer does
            self._failed(topic, e)

    def close(self) -> None:
        """Stop the server: clients are disconnected and the port is closed when this
        returns (``stop()`` of foxglove-sdk 0.30 may return a few milliseconds before
        the listening socket closes; waited for, at most :data:`_CLOSE_TIMEOUT`). Safe to
        call twice."""
        server, self._server = self._server, None
        if server is None:
            return
        port = int(server.port)
        try:
            server.stop()
        except Exception as e:  # nothing left to serve: say so and go on
            log.warning("live view: stopping the server failed: %s", e)
            return
        end = time.monotonic() + _CLOSE_TIMEOUT
        while time.monotonic() < end:
            try:
                socket.create_connection((LOOPBACK, port), timeout=0.1).close()
            except OSError:
                return  # refused: nothing listens any more
            time.sleep(0.01)
        log.warning("live view: port %d still open %.1f s after stopping", port, _CLOSE_TIMEOUT)

    def __enter__(self) -> LiveView:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _channel(self, topic: str) -> Any:
        """The topic's channel, created on first use (None for a topic with no schema)."""
        with self._lock:
            channel = self._channels.get(topic)
            if channel is not None:
                return channel
            definition = self._extra.get(topic) or self._topic_definition(topic)
            if definition is None:  # the log refuses such topics before we see them
                return None
            fg = self._foxglove
            schema = self._schemas.get(definition.schema_name)
            if schema is None:
                data = json.dumps(definition.schema, separators=(",", ":")).encode()
                schema = fg.Schema(name=definition.schema_name, encoding="jsonschema", data=data)
                self._schemas[definition.schema_name] = schema
            channel = fg.Channel(
                topic, schema=schema, message_encoding="json", context=self._context
            )
            self._channels[topic] = channel
            return channel

    def _send_latched(self) -> None:
        while self._resend:
            topic = self._resend.pop()
            last, channel = self._latched.get(topic), self._channels.get(topic)
            if last is not None and channel is not None:
                channel.log(last[0], log_time=last[1])

    def _failed(self, topic: str, error: Exception) -> None:
        self.errors += 1
        now = time.monotonic()
        if now - self._warned_at >= _WARN_PERIOD:
            self._warned_at = now
            log.warning(
                "live view: sending %s failed (%d failed sends so far; the run goes on): %s",
                topic,
                self.errors,
                error,
            )


class _Listener:
    """The server's callbacks (they run on the server's threads): note subscriptions to
    latched topics, which the run's next write sends again."""

    def __init__(self, view: LiveView):
        self.view = view

    def on_subscribe(self, client: Any, channel: Any) -> None:
        topic = channel.topic
        if topic in LATCHED_TOPICS:
            self.view._resend.add(topic)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None

    # a client's channels: operator commands (cubix_mission.live_commands)
    def on_client_advertise(self, client: Any, channel: Any) -> None:
        if self.view.commands is not None:
            self.view.commands.on_client_advertise(client, channel)

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        if self.view.commands is not None:
            self.view.commands.on_client_unadvertise(client, client_channel_id)

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        if self.view.commands is not None:
            self.view.commands.on_message_data(client, client_channel_id, data)


class LiveLogger:
    """A run logger that also serves every message live: the ``RunLogger`` surface
    (``open``, ``write``, ``register_topic``, ``flush``, ``close``) over both.

    Each message is encoded once (:func:`encode_message`), written to the log (whose
    errors propagate, as without the live view), then published (which never raises).

    Args:
        logger: the run's :class:`~cubix_mission.log.RunLogger`, not yet open.
        live: the live view, not yet started.
        on_start: called with the URL once the server listens (the CLI prints it).
    """

    def __init__(self, logger: Any, live: LiveView, on_start: Callable[[str], None] = None):
        from cubix_mission.schemas.encoding import encode_message

        self._encode = encode_message
        self.logger = logger
        self.live = live
        self.on_start = on_start

    def open(self) -> LiveLogger:
        """Start the server, then open the log (a server that cannot start leaves no log).

        Raises:
            ConfigError: the server cannot start.
            LogError: the log cannot be created (the server is stopped again).
        """
        self.live.start()
        try:
            self.logger.open()
        except BaseException:
            self.live.close()
            raise
        if self.on_start is not None:
            self.on_start(self.live.url)
        return self

    def write(self, topic: str, t: float, message: Mapping[str, Any]) -> None:
        """As ``RunLogger.write``, and the same bytes to the live view."""
        data = self._encode(message)
        self.logger.write_encoded(topic, t, data)
        self.live.publish(topic, t, data)

    def register_topic(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> None:
        self.logger.register_topic(topic, schema_name, schema)
        self.live.register_topic(topic, schema_name, schema)

    def flush(self) -> None:
        self.logger.flush()

    def close(self) -> None:
        """Close the log, then stop the server (also when closing the log fails)."""
        try:
            self.logger.close()
        finally:
            self.live.close()

    @property
    def url(self) -> str:
        return self.live.url

    def __getattr__(self, name: str) -> Any:  # path, metadata, ... of the run logger
        return getattr(self.logger, name)

    def __enter__(self) -> LiveLogger:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


def with_live_view(logger: Any, port: int | None, stream: Any = None, mission: Any = None) -> Any:
    """The run's logger, wrapped in a :class:`LiveLogger` when ``port`` is not None
    (``--live``); the URL is printed on ``stream`` once the server listens; the topics of
    the ``mission``'s drones are served from the start."""
    if port is None:
        return logger
    drones = [d.name for d in getattr(mission, "drones", ())]
    name = f"cubix-mission {logger.metadata.get('mission_name', '')}".strip()

    def announce(url: str) -> None:
        if stream is not None:
            print(f"live view: {url} (open it in Foxglove; docs/cli.md)", file=stream, flush=True)

    from cubix_mission.live_commands import LiveCommands

    view = LiveView(port, name=name, drones=drones, commands=LiveCommands())
    return LiveLogger(logger, view, on_start=announce)


def live_fields(logger: Any) -> dict[str, str]:
    """The ``run --json`` ``run_started`` fields of the live view: ``{"live": URL}`` for a
    :class:`LiveLogger`, none otherwise."""
    return {"live": logger.url} if isinstance(logger, LiveLogger) else {}
