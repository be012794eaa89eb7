"""A MAVLink link over UDP, as PX4 SITL runs one: bound locally, sending to a remote port.

PX4 SITL sends from a local port to the client's port (offboard 14580 -> 14540, ground station
18570 -> 14550) and then answers whoever last sent to it. Each datagram is parsed on its own, so
garbage cannot corrupt the frames after it. With a signing key, unsigned (including every MAVLink 1
frame), wrongly signed and replayed frames are dropped and counted.

A link cannot be silenced or flooded: HEARTBEAT's interval does not change (PX4's receiver refuses
it), no stream runs faster than the bridge's tick (the interval is clamped to it, and
GET_MESSAGE_INTERVAL reports the clamped value), and a link is read a few datagrams at a time
(``receive``'s budget; the server takes the links in turns, ``Bridge._poll``), so a sender flooding one link cannot
starve the other.
"""

from __future__ import annotations

import hashlib
import socket
import struct
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.vehicle import COMP_ID

SIGNING_EPOCH_S = 1420070400  # 2015-01-01, MAVLink 2 signing timestamps count 10 us from here
MAX_DATAGRAM = 65535
FIXED_STREAMS = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT})
"""Streams whose interval no client may change (PX4 ``MavlinkReceiver::set_message_interval``: FAILED)."""
MAX_INTERVAL_US = 2**31 - 1
"""The longest stream interval, us (36 min): the most MESSAGE_INTERVAL's int32 can report."""


def signing_timestamp(now_s: float | None = None) -> int:
    """MAVLink 2 signing's timestamp for wall time ``now_s`` (now if None): 10 us units since 2015. pymavlink only
    adds 1 per frame it signs, so a link sending fewer than 100,000 frames a second falls behind the clock, and
    after a minute a client that connects afresh takes its frames for a stale stream and drops them all (its
    new-stream window is one minute): the link moves its timestamp up to the clock before each frame."""
    return int(((time.time() if now_s is None else now_s) - SIGNING_EPOCH_S) * 1e5)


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
    forwarded: int = 0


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
                 rates_hz: dict[int, float], key: bytes | None = None, link_id: int = 0,
                 min_interval_us: int = 0):
        self.name = name
        self.min_interval_us = min_interval_us
        self.stats = LinkStats()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.peer = remote
        self.peer_set = False
        """PX4's partner rule (``mavlink_receiver.cpp``, ``set_client_source_initialized``): the first sender of a
        valid frame becomes the link's partner for good; a stranger after it is heard and obeyed, not answered."""
        self.mav = _Parser(None, srcSystem=sysid, srcComponent=COMP_ID, stats=self.stats)
        self.mav.robust_parsing = True
        self.rx = _Parser(None, srcSystem=sysid, srcComponent=COMP_ID, stats=self.stats)
        self.rx.robust_parsing = True
        if key is not None:
            for m in (self.mav, self.rx):
                m.signing.secret_key = key
                m.signing.link_id = link_id
                m.signing.timestamp = signing_timestamp()
                m.signing.allow_unsigned_callback = self._reject_unsigned
            self.mav.signing.sign_outgoing = True
        self.default_rates = dict(rates_hz)
        self.streams: dict[int, Stream] = {}
        for msg_id in rates_hz:
            self._schedule(msg_id, 0)

    def _reject_unsigned(self, mav, msg_id) -> bool:
        self.stats.unsigned_rejected += 1
        return False

    def fileno(self) -> int:
        return self.sock.fileno()

    def set_interval(self, msg_id: int, interval_us: float, now_us: int = 0) -> int:
        """SET_MESSAGE_INTERVAL: -1 off, 0 the default rate, else microseconds, clamped to
        [``min_interval_us``, ``MAX_INTERVAL_US``]. Returns a MAV_RESULT: FAILED for a fixed stream (HEARTBEAT),
        DENIED for NaN."""
        if msg_id in FIXED_STREAMS:
            return mavlink.MAV_RESULT_FAILED
        if interval_us != interval_us:  # NaN
            return mavlink.MAV_RESULT_DENIED
        self._schedule(msg_id, interval_us, now_us)
        return mavlink.MAV_RESULT_ACCEPTED

    def _schedule(self, msg_id: int, interval_us: float, now_us: int = 0) -> None:
        if interval_us == 0:
            hz = self.default_rates.get(msg_id, 0.0)
            interval = int(round(1e6 / hz)) if hz > 0 else -1
        elif interval_us < 0:
            interval = -1
        else:
            interval = int(min(interval_us, MAX_INTERVAL_US))
        if interval > 0:
            interval = max(interval, self.min_interval_us)
        old = self.streams.get(msg_id)
        self.streams[msg_id] = Stream(interval, old.next_us if old else now_us)

    def interval_us(self, msg_id: int) -> int:
        """The interval ``msg_id`` streams at now, us (-1: not streamed), as MESSAGE_INTERVAL reports it."""
        s = self.streams.get(msg_id)
        return s.interval_us if s is not None and s.interval_us > 0 else -1

    def due(self, now_us: int) -> list[int]:
        """Message ids whose stream is due at ``now_us``; advances their schedules."""
        out = []
        for msg_id, s in self.streams.items():
            if s.interval_us > 0 and now_us >= s.next_us:
                out.append(msg_id)
                s.next_us = (now_us // s.interval_us + 1) * s.interval_us  # on the grid of the interval
        return out

    def receive(self, budget: int | None = None) -> list:
        """The messages of the datagrams waiting on the socket, at most ``budget`` of them (None: all),
        non-blocking; the first sender of a valid frame becomes the peer (``peer_set``)."""
        out = []
        n = 0
        while budget is None or n < budget:
            n += 1
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                self.stats.bad_frames += 1
                return out
            self.stats.datagrams += 1
            msgs = self._parse(data)
            if msgs and not self.peer_set:
                self.peer, self.peer_set = addr, True
            out.extend(msgs)
        return out

    def _parse(self, data: bytes) -> list:
        rx = self.rx
        rx.buf, rx.buf_index, rx.expected_length, rx.have_prefix_error = (bytearray(), 0,
                                                                          mavlink.HEADER_LEN_V1 + 2, False)
        try:
            msgs = rx.parse_buffer(data) or []
        except Exception:  # a parser bug must not stop the server; the datagram is dropped
            self.stats.bad_frames += 1
            return []
        good = []
        for m in msgs:
            # pymavlink names a message of an unknown id UNKNOWN_<id> and checks no signature on it: not ours to
            # handle, and (on a signed link) not authenticated, so it neither counts nor takes the peer
            if m.get_type() == "BAD_DATA" or m.get_type().startswith("UNKNOWN") or \
                    m.get_srcSystem() == self.mav.srcSystem and \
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
        signing = self.mav.signing
        if signing.sign_outgoing:  # the clock, not a count: see signing_timestamp
            signing.timestamp = max(signing.timestamp, signing_timestamp())
        try:
            self.sock.sendto(message.pack(self.mav), self.peer)
            self.stats.sent += 1
        except (OSError, struct.error):  # struct.error: a field out of its type's range, never sent
            self.stats.send_errors += 1

    def forward(self, frame: bytes) -> None:
        """Send another sender's frame to the peer as it came (its header, sequence and signature)."""
        try:
            self.sock.sendto(bytes(frame), self.peer)
            self.stats.forwarded += 1
        except OSError:
            self.stats.send_errors += 1

    def close(self) -> None:
        self.sock.close()
