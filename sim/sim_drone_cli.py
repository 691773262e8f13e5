"""``cubix-mission sim-drone``: one simulated drone on loopback, for ground stations.

Examples::

    cubix-mission sim-drone --link mavlink --url udpout:127.0.0.1:14540
    cubix-mission sim-drone --link mavlink --url udpin:127.0.0.1:14560 --signing-key drone.key
    cubix-mission sim-drone --link tello --host 127.0.0.1 --port 8889 --state-port 8890

The drone is the missions' model (:class:`sim.drones.SimDrone`, Tello-EDU-like,
its gusts and odometry drift seeded by ``--seed``). The MAVLink vehicle
(:mod:`sim.mavlink_vehicle`) is a PX4-flavoured quadrotor, system 1 / component
1; with ``udpout:`` it sends to a ground station listening there (MAVSDK
``udpin://0.0.0.0:14540``, QGroundControl on 14550), with ``udpin:`` it waits
for one (port 0: any free port, printed).
The Tello endpoint (:mod:`sim.tello_server`) listens on ``--host:--port`` and
sends its state to ``--state-port`` of whoever sent ``command``.

Loopback only: every socket is bound to 127.0.0.1, and a URL or ``--host``
naming another address (``0.0.0.0`` included) is refused, like a port out of
1..65535, a bad system id or an unreadable signing key or state file: the
message goes to stderr and the exit code is 2. With ``--signing-key`` the
vehicle keeps its signing timestamps in ``--signing-state`` (default:
``<key>.vehicle-timestamps.json`` next to the key), so a replayed packet is
refused after a restart too.

The first line printed says where it serves. Ctrl-C (SIGINT) or SIGTERM stops
it cleanly (exit code 0); ``--duration`` stops it after that many seconds.

The CLI finds the subcommand through the ``cubix_mission.commands`` entry point
``sim-drone`` (:data:`COMMAND`, :mod:`cubix_mission.commands`), so
:mod:`cubix_mission` never imports :mod:`sim`; the simulator's modules are
imported only when the command runs.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from cubix_mission.commands import Subcommand
from cubix_mission.errors import ConfigError

__all__ = ["COMMAND", "add_sim_drone_parser", "run_sim_drone"]


def add_sim_drone_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``sim-drone`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "sim-drone",
        help="serve one simulated drone over MAVLink or the Tello SDK (loopback)",
        description="Run a simulated drone so a ground station or a link can connect to it.",
    )
    p.add_argument("--link", choices=("mavlink", "tello"), required=True, help="protocol")
    p.add_argument(
        "--url",
        default="udpout:127.0.0.1:14540",
        help="MAVLink: udpout:HOST:PORT (send to a GCS) or udpin:HOST:PORT (wait for one)",
    )
    p.add_argument("--signing-key", type=Path, help="MAVLink: enforce signing with this key file")
    p.add_argument(
        "--signing-state",
        type=Path,
        help="MAVLink: signing timestamps file (default: KEY.vehicle-timestamps.json)",
    )
    p.add_argument("--system-id", type=int, default=1, help="MAVLink system id (default 1)")
    p.add_argument("--host", default="127.0.0.1", help="Tello: address to listen on (loopback)")
    p.add_argument("--port", type=int, default=8889, help="Tello: command port (0: any free)")
    p.add_argument("--state-port", type=int, default=8890, help="Tello: client's state port")
    p.add_argument("--seed", type=int, default=0, help="seed of the odometry drift")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    return p


def _endpoint(args):
    import numpy as np

    from drone.loopback import check_port
    from drone.mavlink_signing import load_signing_key
    from drone.mavlink_signing_state import default_state_path
    from sim.drones import SimDrone

    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    if args.link == "mavlink":
        from sim.mavlink_vehicle import SimMavlinkVehicle

        key, state_file = None, None
        if args.signing_key:
            key = load_signing_key(args.signing_key)
            state_file = args.signing_state or default_state_path(args.signing_key, "vehicle")
        elif args.signing_state:
            raise ConfigError("--signing-state needs --signing-key")
        vehicle = SimMavlinkVehicle(
            SimDrone(rng=np.random.default_rng(args.seed)),
            args.url,
            signing_key=key,
            signing_state_file=state_file,
            system_id=args.system_id,
        )
        vehicle.start()
        url = args.url
        if url.startswith("udpin:"):
            url = f"udpin:127.0.0.1:{vehicle.port}"
        signing = f", signing enforced (timestamps in {state_file})" if key is not None else ""
        where = f"MAVLink vehicle {args.system_id}/1 (PX4) on {url}{signing}"
        return vehicle, where
    from sim.tello_server import SimTelloServer

    state_port = check_port(args.state_port, "--state-port", allow_zero=False)
    check_port(args.port, "--port", allow_zero=True)
    server = SimTelloServer(
        SimDrone(rng=np.random.default_rng(args.seed)), args.host, args.port, state_port
    )
    server.start()
    where = f"Tello SDK on 127.0.0.1:{server.port}, state to port {state_port}"
    return server, where


def run_sim_drone(args: argparse.Namespace) -> int:
    """Serve until Ctrl-C, SIGTERM or ``--duration``; 0 on a clean stop.

    Raises:
        ConfigError: bad options (the CLI maps it to exit code 2).
    """
    if args.duration is not None and not args.duration > 0.0:
        raise ConfigError(f"--duration must be > 0 s, got {args.duration}")
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        endpoint, where = _endpoint(args)
        try:
            print(f"sim-drone: {where}; Ctrl-C stops", flush=True)
            deadline = None if args.duration is None else time.monotonic() + args.duration
            while not stop.wait(0.2):
                if deadline is not None and time.monotonic() > deadline:
                    break
        finally:
            endpoint.stop()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    print("sim-drone: stopped", file=sys.stderr, flush=True)
    return 0


#: the ``sim-drone`` entry point of the ``cubix_mission.commands`` group
COMMAND = Subcommand(add_parser=add_sim_drone_parser, run=run_sim_drone)
