"""Reading a configuration file safely: a regular file of bounded size, or an error.

Missions, robot descriptions and MAVLink signing keys are named by users; a name
may point at a FIFO (reading blocks for ever), a device such as ``/dev/zero``
(reading fills memory), a directory or a socket. :func:`read_regular_file`
refuses all of them before reading a byte.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from cubix_mission.errors import MissionError

__all__ = ["read_regular_file"]

_FILE_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a named pipe (FIFO)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _not_regular(mode: int) -> str | None:
    if stat.S_ISREG(mode):
        return None
    return next((what for test, what in _FILE_KINDS if test(mode)), "not a regular file")


def read_regular_file(
    path: str | Path, max_bytes: int, exc_type: type[Exception] = MissionError, what: str = "file"
) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``.

    The file type is checked with ``stat`` before the file is opened, and again on
    the open descriptor (opened non-blocking, so a FIFO swapped in between cannot
    block), and at most ``max_bytes + 1`` bytes are read: a FIFO, ``/dev/zero``,
    a directory or a file that grows is refused at once.

    Raises:
        exc_type: ``<path>: ...`` naming what the path is and what was expected.
    """
    name = str(path)
    try:
        mode = os.stat(path).st_mode
    except OSError as e:
        raise exc_type(f"{name}: cannot read {what}: {e.strerror or e}") from e
    kind = _not_regular(mode)
    if kind is not None:
        raise exc_type(f"{name}: cannot read {what}: it is {kind}, not a regular file")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as f:
            kind = _not_regular(os.fstat(f.fileno()).st_mode)
            if kind is not None:
                raise exc_type(f"{name}: cannot read {what}: it is {kind}, not a regular file")
            data = f.read(max_bytes + 1)
    except OSError as e:
        raise exc_type(f"{name}: cannot read {what}: {e.strerror or e}") from e
    if len(data) > max_bytes:
        raise exc_type(f"{name}: {what} is larger than {max_bytes} bytes")
    return data
