"""A MAVLink link over UDP, as PX4 SITL runs one: bound locally, sending to a remote port.

PX4 SITL sends from a local port to the client's port (offboard 14580 -> 14540, ground station
18570 -> 14550) and then answers whoever last sent to it. Each datagram is parsed on its own, so
garbage cannot corrupt the frames after it. With a signing key, unsigned (including every MAVLink 1
frame), wrongly signed and replayed frames are dropped and counted.
"""

from __future__ import annotations

import hashlib
import socket
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.vehicle import COMP_ID

SIGNING_EPOCH_S = 1420070400  # 2015-01-01, MAVLink 2 signing timestamps count 10 us from here
MAX_DATAGRAM = 65535


def signing_key(text: str) -> bytes:
    """A 32-byte signing key from 64 hex digits, or the SHA-256 of a passphrase (as MAVProxy does)."""
    text = text.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode()).digest()


@dataclass
class LinkStats:
    datagrams: int = 0
    messages: int = 0
    bad_frames: int = 0
    unsigned_rejected: int = 0
    bad_signature_rejected: int = 0
    replay_rejected: int = 0
    sent: int = 0
    send_errors: int = 0


class _Parser(mavlink.MAVLink):
    """pymavlink's parser, counting replayed frames apart from wrongly signed ones."""

    def __init__(self, *args, stats: LinkStats, **kwargs):
        super().__init__(*args, **kwargs)
        self._stats = stats

    def check_signature(self, msgbuf, srcSystem, srcComponent):
        link_id = msgbuf[-13]
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        last = self.signing.stream_timestamps.get((link_id, srcSystem, srcComponent))
        ok = super().check_signature(msgbuf, srcSystem, srcComponent)
        if not ok:
            if last is not None and tlow + (thigh << 32) <= last:
                self._stats.replay_rejected += 1
            else:
                self._stats.bad_signature_rejected += 1
        return ok


@dataclass
class Stream:
    interval_us: int  # <= 0: off
    next_us: int = 0


class UdpLink:
    """One MAVLink endpoint of a vehicle: socket, parser/encoder, peer, message streams and counters."""

    def __init__(self, name: str, sysid: int, bind: tuple[str, int], remote: tuple[str, int],
                 rates_hz: dict[int, float], key: bytes | None = None, link_id: int = 0):
        self.name = name
        self.stats = LinkStats()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.peer = remote
        self.mav = _Parser(None, srcSystem=sysid, srcComponent=COMP_ID, stats=self.stats)
        self.mav.robust_parsing = True
        self.rx = _Parser(None, srcSystem=sysid, srcComponent=COMP_ID, stats=self.stats)
        self.rx.robust_parsing = True
        if key is not None:
            for m in (self.mav, self.rx):
                m.signing.secret_key = key
                m.signing.link_id = link_id
                m.signing.timestamp = int((time.time() - SIGNING_EPOCH_S) * 1e5)
                m.signing.allow_unsigned_callback = self._reject_unsigned
            self.mav.signing.sign_outgoing = True
        self.default_rates = dict(rates_hz)
        self.streams: dict[int, Stream] = {}
        for msg_id, hz in rates_hz.items():
            self.set_interval(msg_id, 0)

    def _reject_unsigned(self, mav, msg_id) -> bool:
        self.stats.unsigned_rejected += 1
        return False

    def fileno(self) -> int:
        return self.sock.fileno()

    def set_interval(self, msg_id: int, interval_us: float, now_us: int = 0) -> int:
        """SET_MESSAGE_INTERVAL: -1 off, 0 the default rate, else microseconds. Returns a MAV_RESULT."""
        if interval_us != interval_us:  # NaN
            return mavlink.MAV_RESULT_DENIED
        if interval_us == 0:
            hz = self.default_rates.get(msg_id, 0.0)
            interval = int(round(1e6 / hz)) if hz > 0 else -1
        elif interval_us < 0:
            interval = -1
        else:
            interval = int(min(interval_us, 3600e6))
        old = self.streams.get(msg_id)
        self.streams[msg_id] = Stream(interval, old.next_us if old else now_us)
        return mavlink.MAV_RESULT_ACCEPTED

    def due(self, now_us: int) -> list[int]:
        """Message ids whose stream is due at ``now_us``; advances their schedules."""
        out = []
        for msg_id, s in self.streams.items():
            if s.interval_us > 0 and now_us >= s.next_us:
                out.append(msg_id)
                s.next_us = (now_us // s.interval_us + 1) * s.interval_us  # on the grid of the interval
        return out

    def receive(self) -> list:
        """All messages waiting on the socket (non-blocking); the peer becomes the last sender."""
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                self.stats.bad_frames += 1
                return out
            self.stats.datagrams += 1
            msgs = self._parse(data)
            if msgs:
                self.peer = addr
            out.extend(msgs)

    def _parse(self, data: bytes) -> list:
        rx = self.rx
        rx.buf, rx.buf_index, rx.expected_length, rx.have_prefix_error = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2, False
        try:
            msgs = rx.parse_buffer(data) or []
        except Exception:  # a parser bug must not stop the server; the datagram is dropped
            self.stats.bad_frames += 1
            return []
        good = []
        for m in msgs:
            if m.get_type() in ("BAD_DATA", "UNKNOWN") or m.get_srcSystem() == self.mav.srcSystem and \
                    m.get_srcComponent() == COMP_ID:
                self.stats.bad_frames += m.get_type() == "BAD_DATA"
                continue
            good.append(m)
        self.stats.messages += len(good)
        return good

    def send(self, message) -> None:
        """Send ``message`` to the peer (None: nothing, a stream with nothing to say now)."""
        if message is None:
            return
        try:
            self.sock.sendto(message.pack(self.mav), self.peer)
            self.stats.sent += 1
        except OSError:
            self.stats.send_errors += 1

    def close(self) -> None:
        self.sock.close()
