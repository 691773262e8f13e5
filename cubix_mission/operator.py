"""The operator's ways into a running mission, put together for ``cubix-mission run``.

Three sources queue commands (pause, resume, abort, safe stop) for the executor
(:mod:`cubix_mission.mission.pause`), which answers each and logs it on
``/mission/command``:

- the keyboard, when stdin is a terminal (:mod:`cubix_mission.keyboard`);
- the live view's client-published ``/cubix/command`` channel, with ``--live``
  (:mod:`cubix_mission.live_commands`);
- MAVLink ground stations, with ``--mavlink URL`` (:mod:`cubix_mission.mavlink_component`),
  which also sees the run's state, steps, faults and tensions.

``--pause-limit SECONDS`` bounds a pause: past it the run safe-stops.
"""

from __future__ import annotations

import argparse
import logging
import math
from typing import IO, Any

__all__ = ["add_operator_arguments", "Observers", "OperatorInputs"]

log = logging.getLogger(__name__)


def _pause_limit(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(
            f"--pause-limit must be a number of seconds > 0, got {text!r}"
        )
    return value


def _system_id(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 255:
        raise argparse.ArgumentTypeError(
            f"--mavlink-sysid must be an integer in 1..255, got {text!r}"
        )
    return int(text)


def add_operator_arguments(parser: argparse.ArgumentParser) -> None:
    """``--mavlink URL``, ``--mavlink-sysid N``, ``--mavlink-key FILE``, ``--pause-limit S``."""
    parser.add_argument(
        "--mavlink",
        metavar="URL",
        help="serve the run to MAVLink ground stations: udpin:127.0.0.1:PORT (0: any free "
        "port) or udpout:127.0.0.1:PORT (e.g. QGroundControl's 14550); see docs/drones.md",
    )
    parser.add_argument(
        "--mavlink-sysid", type=_system_id, default=1, metavar="N", help="MAVLink system id (1)"
    )
    parser.add_argument(
        "--mavlink-key", metavar="FILE", help="MAVLink 2 signing key (32 bytes or 64 hex digits)"
    )
    parser.add_argument(
        "--pause-limit",
        type=_pause_limit,
        metavar="SECONDS",
        # the default is the executor's (mission.pause.DEFAULT_PAUSE_LIMIT): the parser
        # must not load the mission package
        help="a pause longer than this safe-stops the run (default 60 s)",
    )


class Observers:
    """Several :class:`~cubix_mission.progress.RunObserver` as one; one that raises is
    logged and dropped (the run goes on)."""

    def __init__(self, *observers: Any) -> None:
        self.observers = [o for o in observers if o is not None]

    def _each(self, method: str, arg: Any) -> None:
        for o in list(self.observers):
            try:
                getattr(o, method)(arg)
            except Exception as e:  # noqa: BLE001 - an observer never stops the run
                log.error("observer %s.%s raised %r; dropped", type(o).__name__, method, e)
                self.observers.remove(o)

    def on_step(self, event: Any) -> None:
        self._each("on_step", event)

    def on_tick(self, t: float) -> None:
        self._each("on_tick", t)

    def on_fault(self, fault: Any) -> None:
        self._each("on_fault", fault)


class OperatorInputs:
    """The run's command sources (module docstring).

    Made before the log is opened, so a MAVLink URL that cannot be served is a bad input
    (exit 2) before anything moves; :meth:`attach` starts them once the executor exists;
    :meth:`close` stops them (the CLI calls it in a ``finally``).

    Raises:
        ConfigError: ``--mavlink`` off loopback, a port in use, a bad key file.
    """

    def __init__(self, args: argparse.Namespace, out: IO[str] | None = None) -> None:
        from cubix_mission.errors import ConfigError

        self.args, self.out = args, out
        self.component = self.keyboard = None
        url = getattr(args, "mavlink", None)
        if url is not None:
            from cubix_mission.mavlink_component import MavlinkComponent

            try:
                self.component = MavlinkComponent(
                    url, system_id=args.mavlink_sysid, signing_key_file=args.mavlink_key
                )
            except OSError as e:
                raise ConfigError(f"--mavlink {url}: cannot serve: {e.strerror or e}") from e

    def fields(self) -> dict[str, Any]:
        """The ``run --json`` ``run_started`` fields: ``{"mavlink": URL}`` with the real port."""
        if self.component is None:
            return {}
        c = self.component
        where = f"udpin:127.0.0.1:{c.port}" if c.endpoint.mode == "udpin" else c.url
        return {"mavlink": where, "mavlink_sysid": c.system_id}

    def observer(self, primary: Any) -> Any:
        """What the executor tells of the run: ``primary`` and the MAVLink component."""
        if self.component is None:
            return primary
        return Observers(primary, self.component)

    def attach(self, executor: Any, logger: Any) -> None:
        """Start the sources for ``executor`` (``logger``: the run's, maybe a live view)."""
        if getattr(self.args, "pause_limit", None) is not None:
            executor.commands.pause_limit = float(self.args.pause_limit)
        queue = executor.commands.queue
        commands = getattr(getattr(logger, "live", None), "commands", None)
        if commands is not None:
            commands.sink = queue.submit
        if self.component is not None:
            self.component.attach(executor).start()
            if self.out is not None:
                key = ", signed" if self.args.mavlink_key else ""
                where = self.fields()["mavlink"]
                print(
                    f"mavlink: {where} (system {self.component.system_id}, component 1{key})",
                    file=self.out,
                    flush=True,
                )
        from cubix_mission.keyboard import KeyboardCommands

        self.keyboard = KeyboardCommands(queue, out=self.out).start()

    def close(self, outcome: str | None = None) -> None:
        """Stop every source (the MAVLink component says the outcome first)."""
        if self.keyboard is not None:
            self.keyboard.close()
        if self.component is not None:
            if outcome is not None and self.component.queue is not None:
                self.component.finish(outcome)
            try:
                self.component.close()
            except OSError as e:
                log.warning("closing the MAVLink component: %s", e)
