"""MAVLink 2 message signing: the secret key and which unsigned messages pass.

A signed MAVLink 2 packet carries a 13-byte trailer: link id, a 48-bit
timestamp (10 us since 2015-01-01, strictly increasing per
``(link id, system, component)`` stream) and the first 6 bytes of
``SHA-256(key || header || payload || crc || link id || timestamp)``. Both
ends share one 32-byte secret; pymavlink checks signatures and timestamps
once :meth:`mavfile.setup_signing` was called, and asks an
``allow_unsigned_callback(mav, msg_id)`` about packets that are unsigned or
fail the check. A rejected packet reaches the application as ``BAD_DATA``.

Key file: exactly 32 raw bytes, or 64 hexadecimal digits (whitespace around
them ignored), e.g. ``head -c 32 /dev/urandom > drone.key; chmod 600 drone.key``.
The key is never logged, printed or put in an error message; a file readable
by group or others is accepted with a warning.
"""

from __future__ import annotations

import logging
import os
import stat
from collections.abc import Callable, Iterable
from pathlib import Path

from cubix_mission.errors import ConfigError

__all__ = [
    "KEY_LENGTH",
    "SigningKey",
    "load_signing_key",
    "allow_unsigned",
    "LINK_UNSIGNED_OK",
    "VEHICLE_UNSIGNED_OK",
]

log = logging.getLogger(__name__)

KEY_LENGTH = 32  #: bytes of a MAVLink 2 signing secret

#: Unsigned messages a link with a key still accepts (MAVLink's advice: radio status only).
LINK_UNSIGNED_OK = frozenset({109})  # RADIO_STATUS
#: Unsigned messages a vehicle with a key accepts: none of them changes its state.
VEHICLE_UNSIGNED_OK = frozenset({0, 109})  # HEARTBEAT, RADIO_STATUS


class SigningKey:
    """A 32-byte MAVLink 2 signing secret whose text form hides it.

    Args:
        secret: the 32 key bytes.
    """

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes) -> None:
        if not isinstance(secret, bytes | bytearray) or len(secret) != KEY_LENGTH:
            n = len(secret) if isinstance(secret, bytes | bytearray) else type(secret).__name__
            raise ConfigError(f"a MAVLink signing key is {KEY_LENGTH} bytes, got {n}")
        self._secret = bytes(secret)

    @property
    def secret(self) -> bytes:
        """The key bytes (hand them to pymavlink only)."""
        return self._secret

    def __repr__(self) -> str:
        return "SigningKey(<32 bytes, hidden>)"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKey) and other._secret == self._secret

    def __hash__(self) -> int:
        return hash(self._secret)


def load_signing_key(path: str | os.PathLike) -> SigningKey:
    """Read a signing key file (raw 32 bytes or 64 hex digits).

    Raises:
        ConfigError: the file is missing or does not hold a key; the message
            names the file and its size, never its content.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
        mode = p.stat().st_mode
    except OSError as e:
        raise ConfigError(f"cannot read MAVLink signing key file {p}: {e.strerror}") from e
    if mode & (stat.S_IRGRP | stat.S_IROTH):
        log.warning("signing key file %s is readable by others; chmod 600 it", p)
    if len(data) == KEY_LENGTH:
        return SigningKey(data)
    text = data.strip()
    if len(text) == 2 * KEY_LENGTH:
        try:
            return SigningKey(bytes.fromhex(text.decode("ascii")))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ConfigError(
        f"MAVLink signing key file {p} ({len(data)} bytes) holds neither {KEY_LENGTH} raw "
        f"bytes nor {2 * KEY_LENGTH} hex digits; make one with "
        f"'head -c 32 /dev/urandom > {p.name}'"
    )


def allow_unsigned(message_ids: Iterable[int]) -> Callable[[object, int], bool]:
    """A pymavlink ``allow_unsigned_callback`` passing only ``message_ids``."""
    allowed = frozenset(int(i) for i in message_ids)

    def callback(_mav: object, msg_id: int) -> bool:
        return msg_id in allowed

    return callback
