"""Loopback-only addresses of the endpoints that serve on this machine.

The CubiX MAVLink component (:mod:`cubix_mission.mavlink_component`) serves a
running mission to ground stations, the simulated MAVLink vehicle and Tello
server (:mod:`sim`) serve simulated drones: nothing off this machine may drive
any of them. Every socket is bound to ``127.0.0.1``, whatever host a URL or
option names; a host other than ``127.0.0.1`` / ``localhost`` is refused with :class:`ConfigError`
(``0.0.0.0`` too: it would listen on every interface), and a datagram whose
source is not a loopback address (``127.0.0.0/8``) is dropped before it is
parsed (:func:`is_loopback_source`; a socket bound to 127.0.0.1 should never
see one, the check is the second wall).
"""

from __future__ import annotations

import ipaddress

from drone.errors import ConfigError

__all__ = ["LOOPBACK", "is_loopback_source", "loopback_host", "check_port", "parse_udp_url"]

LOOPBACK = "127.0.0.1"
_LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost"})


def is_loopback_source(addr) -> bool:
    """True when a ``recvfrom`` address tuple comes from this machine (127.0.0.0/8)."""
    try:
        ip = ipaddress.ip_address(addr[0])
    except (TypeError, ValueError, IndexError):
        return False
    return ip.version == 4 and ip.is_loopback


def loopback_host(host: str, what: str) -> str:
    """``127.0.0.1`` for ``127.0.0.1`` or ``localhost``; anything else is refused.

    Raises:
        ConfigError: ``host`` is not the loopback address.
    """
    if not isinstance(host, str) or host.strip().lower() not in _LOOPBACK_NAMES:
        raise ConfigError(
            f"{what}: host {host!r} is not loopback; endpoints here serve on "
            f"{LOOPBACK} only (nothing off this machine may drive them)"
        )
    return LOOPBACK


def check_port(port, what: str, *, allow_zero: bool) -> int:
    """A UDP port as int: 1..65535, or 0 (the OS picks) when ``allow_zero``.

    Raises:
        ConfigError: not an integer or out of range.
    """
    lo = 0 if allow_zero else 1
    try:
        value = int(port)
        ok = value == port or (isinstance(port, str) and port.strip().isdigit())
    except (TypeError, ValueError):
        ok = False
    if not ok or not lo <= value <= 65535:
        hint = " (0: any free port)" if allow_zero else ""
        raise ConfigError(f"{what} must be an integer in {lo}..65535{hint}, got {port!r}")
    return value


def parse_udp_url(url: str, what: str) -> tuple[str, str, int]:
    """``(mode, host, port)`` of ``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` on loopback.

    ``udp:`` is pymavlink's spelling of ``udpin:``. ``udpin`` may use port 0
    (any free port); ``udpout`` needs the peer's real port.

    Raises:
        ConfigError: another form, a non-loopback host or a bad port.
    """
    parts = url.split(":") if isinstance(url, str) else []
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout", "udp"):
        raise ConfigError(
            f"{what}: {url!r} is not udpin:127.0.0.1:PORT or udpout:127.0.0.1:PORT "
            f"(UDP on loopback only)"
        )
    mode = "udpin" if parts[0] == "udp" else parts[0]
    host = loopback_host(parts[1], f"{what} {url!r}")
    port = check_port(parts[2], f"{what} {url!r}: port", allow_zero=mode == "udpin")
    return mode, host, port
