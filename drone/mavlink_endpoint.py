"""A served MAVLink socket: UDP on 127.0.0.1, with a peer policy.

pymavlink's ``udpin:`` connection sends to every address that ever sent it a
datagram (any bytes at all), and its ``udpout:`` socket is bound to
0.0.0.0 on first send, so it answers other interfaces too. The CubiX MAVLink
component (:mod:`cubix_mission.mavlink_component`) uses
:class:`LoopbackMavlinkEndpoint` instead, as does the simulated
vehicle (:mod:`sim.mavlink_vehicle`):

- the socket is bound to ``127.0.0.1`` (:mod:`drone.loopback`; a URL naming
  another host is refused), and datagrams from a non-loopback source are
  dropped (``foreign_datagrams``);
- ``udpin:127.0.0.1:PORT``: telemetry goes to the *peers*, the addresses that
  sent a valid packet (with a signing key: a correctly signed one) in the last
  ``peer_timeout`` seconds (at most :data:`MAX_PEERS`; the newest one is kept
  however long it is silent). A stranger that sends garbage, an unsigned or a
  wrongly signed packet gets nothing;
- ``udpout:127.0.0.1:PORT``: only packets from that address are read; with a
  signing key, until it has sent a correctly signed packet, only ``HEARTBEAT``
  goes there (so the ground station can find us and answer);
- each datagram is parsed on its own (no bytes carried over to the next), and
  a parser exception is counted (``parse_errors``), never raised.
"""

from __future__ import annotations

import logging
import select
import socket
import time

from drone.loopback import LOOPBACK, is_loopback_source, parse_udp_url
from drone.mavlink_protocol import mavlink2
from drone.mavlink_signing import VEHICLE_UNSIGNED_OK, SigningKey, install_signing
from drone.mavlink_signing_state import SigningState

__all__ = ["LoopbackMavlinkEndpoint", "MAX_PEERS"]

log = logging.getLogger(__name__)
MAX_PEERS = 8
_MAX_DATAGRAMS = 1000  #: per receive call, so a flood cannot starve the loop
_MAX_MESSAGES = 64  #: per datagram


class LoopbackMavlinkEndpoint:
    """A MAVLink 2 UDP endpoint on 127.0.0.1 (module docstring).

    Args:
        url: ``udpin:127.0.0.1:PORT`` (port 0: any free one) or ``udpout:127.0.0.1:PORT``.
        source_system, source_component: our ids.
        signing_key: sign everything and accept correctly signed packets only.
        signing_state: stream timestamps (persisted when it has a path).
        peer_timeout: a ``udpin`` peer silent this long stops getting telemetry [s].
        what: what the url is for, in error messages.
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int,
        source_component: int,
        signing_key: SigningKey | None = None,
        signing_state: SigningState | None = None,
        peer_timeout: float = 10.0,
        what: str = "MAVLink url",
    ) -> None:
        self.mode, _, port = parse_udp_url(url, what)
        self.signing_key = signing_key
        self.signing_state = signing_state or SigningState()
        self.peer_timeout = float(peer_timeout)
        self.peers: dict[tuple[str, int], float] = {}
        self.destination = (LOOPBACK, port) if self.mode == "udpout" else None
        self.destination_verified = signing_key is None
        self.datagrams = 0  #: datagrams received (all of them)
        self.foreign_datagrams = 0  #: datagrams from off loopback or from a stranger (udpout)
        self.bad_packets = 0  #: unparsable, bad CRC, unsigned or wrongly signed packets
        self.parse_errors = 0  #: exceptions from the parser (counted, not raised)
        self.send_errors = 0
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((LOOPBACK, port if self.mode == "udpin" else 0))
        except OSError:
            sock.close()
            raise
        sock.setblocking(False)
        self.sock = sock
        self.mav = mavlink2.MAVLink(self, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        if signing_key is not None:
            install_signing(
                self.mav, signing_key, self.signing_state, unsigned_ok=VEHICLE_UNSIGNED_OK
            )

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def close(self) -> None:
        if self.signing_key is not None:
            self.signing_state.save(self.mav.signing.timestamp)
        self.sock.close()

    # -- sending (pymavlink calls write with each packed message) -----------
    def write(self, buf: bytes) -> None:
        if self.destination is not None:
            if not self.destination_verified and _msg_id(buf) != 0:
                return  # signing on, peer not proven: heartbeat only
            targets = [self.destination]
        else:
            targets = self._live_peers()
        for addr in targets:
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                self.send_errors += 1

    def _live_peers(self) -> list[tuple[str, int]]:
        if not self.peers:
            return []
        now = time.monotonic()
        newest = max(self.peers, key=self.peers.__getitem__)
        for addr in [a for a, t in self.peers.items() if now - t > self.peer_timeout]:
            if addr != newest:
                del self.peers[addr]
        return list(self.peers)

    def _admit(self, addr: tuple[str, int]) -> None:
        if self.destination is not None:
            self.destination_verified = True
            return
        self.peers[addr] = time.monotonic()
        while len(self.peers) > MAX_PEERS:
            del self.peers[min(self.peers, key=self.peers.__getitem__)]

    # -- receiving -------------------------------------------------------
    def receive(self, timeout: float) -> list:
        """Messages that arrived within ``timeout`` [s] (valid ones only, bounded)."""
        try:
            ready, _, _ = select.select([self.sock], [], [], timeout)
        except (OSError, ValueError):
            return []
        if not ready:
            return []
        out = []
        for _ in range(_MAX_DATAGRAMS):
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            except OSError:
                self.send_errors += 1  # e.g. ICMP port unreachable reported on receive
                break
            self.datagrams += 1
            if not self.accepts_source(addr):
                self.foreign_datagrams += 1
                continue
            msgs = self._parse(data)
            if msgs:
                self._admit(addr)
                out.extend(msgs)
        return out

    def accepts_source(self, addr) -> bool:
        """A datagram from ``addr`` is read: loopback, and the destination for ``udpout``."""
        if not is_loopback_source(addr):
            return False
        return self.destination is None or tuple(addr[:2]) == self.destination

    def _parse(self, data: bytes) -> list:
        mav, msgs = self.mav, []
        mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, 8
        try:
            msg = mav.parse_char(data)
            for _ in range(_MAX_MESSAGES):
                if msg is None:
                    break
                if msg.get_type() == "BAD_DATA":
                    self.bad_packets += 1
                elif self.signing_key is None or msg.get_signed():
                    msgs.append(msg)
                else:
                    self.bad_packets += 1
                msg = mav.parse_char(b"")
        except Exception as e:  # noqa: BLE001 (hostile bytes must not reach the loop)
            self.parse_errors += 1
            log.debug("MAVLink parser raised on a datagram: %r", e)
        finally:
            mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, 8
        return msgs


def _msg_id(buf: bytes) -> int:
    if len(buf) >= 10 and buf[0] == 0xFD:
        return buf[7] | (buf[8] << 8) | (buf[9] << 16)
    if len(buf) >= 6 and buf[0] == 0xFE:
        return buf[5]
    return -1
