"""The ``cubix-mission`` console script: stop signals are handled from the first moment.

Importing the stack (numpy, pinocchio, OpenCV, the compiled kernels) takes a
second or more. This module imports nothing heavy: it installs the stop-signal
handlers first, so Ctrl-C, SIGTERM or SIGHUP at any moment of the start-up ends
the command with exit 130 and one line, never a traceback (nothing has moved
yet). :func:`cubix_mission.cli.main` then takes over the signals for the run.
"""

from __future__ import annotations

import signal
import sys

from cubix_mission.stop_signals import (
    EXIT_STOPPED,
    STOP_SIGNALS,
    StartupInterrupted,
    raise_if_stopped,
    startup_signal,
)

__all__ = ["StartupInterrupted", "main"]


def main(argv: list[str] | None = None) -> int:
    for s in STOP_SIGNALS:
        signal.signal(s, startup_signal)
    try:
        from cubix_mission.cli import main as cli_main

        raise_if_stopped()  # a signal during the imports
        return cli_main(argv)
    except StartupInterrupted as e:
        print(f"stopped by {e} before the run started (nothing moved)", file=sys.stderr)
        return EXIT_STOPPED


if __name__ == "__main__":
    sys.exit(main())
