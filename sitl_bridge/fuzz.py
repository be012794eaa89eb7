"""Fuzz the MAVLink bridge: hostile datagrams on both links, then check that it still flies.

The datagrams (seeded, generated as they are sent, so a long fuzz is never all in memory; sender
system id 77, so the checker's 245 and the mission flyer's 246 are strangers to the fuzz):

- ``random``     random bytes, 0..600 long (a fifth start with a MAVLink magic byte);
- ``truncated``  a valid frame cut short;
- ``bitflip``    a valid frame with 1..8 bits flipped (the CRC catches almost all);
- ``lenlie``     a valid frame whose length byte lies;
- ``payload``    a frame of a random known message id whose payload is random bytes with a correct CRC:
                 every message of the dialect decoded with arbitrary field values (NaN, inf, huge
                 counts, out-of-range enums) and trailing-zero truncation;
- ``unknown``    well-formed MAVLink 2 frames with message ids the dialect does not have;
- ``signed``     valid frames flagged as signed with a random signature (the bridge has no key);
- ``absurd``     frames encoded by pymavlink with nasty values for every message the autopilot handles:
                 COMMAND_LONG/COMMAND_INT (known and unknown commands, NaN/inf/1e38 parameters, wrong
                 targets), SET_POSITION_TARGET_LOCAL_NED (every frame, odd masks), SET_ATTITUDE_TARGET
                 (NaN, zero, unnormalised and upside-down quaternions, thrust out of range),
                 MANUAL_CONTROL (sticks beyond +-1000), FOLLOW_TARGET, PARAM_SET/REQUEST_READ (real and
                 garbage names, bytewise integers), MISSION_* (huge counts, bad types and sequence
                 numbers, MISSION_SET_CURRENT), LOG_REQUEST_LIST, a GCS HEARTBEAT of any type and mode,
                 and what it ignores (SETUP_SIGNING with a random key, SET_POSITION_TARGET_GLOBAL_INT), as
                 MAVLink 2 and (ids < 256) MAVLink 1;
- ``fence``      fence uploads, blind (items follow MISSION_COUNT without waiting for requests):
                 broken polygons (vertex count mismatch, < 3 or NaN counts, bad latitudes, wrong
                 frames and commands, gaps, repeats), degenerate but well-formed polygons, abandoned
                 uploads and valid uploads;
- ``plan``       mission uploads the same way, interleaved with everything else: take-offs, waypoints,
                 loiters, landings, returns, speed changes and jumps with absurd parameters, coordinates
                 and frames, gaps, repeats, items past the count, abandoned half way;
- ``burst``      several of the above glued into one datagram, with garbage between.

The fuzz never sends a *valid* arm command (param1 exactly 1), nor a forced disarm (param2 21196, the
kill switch: in the air the vehicle falls and is wrecked, as the bridge's tests check), nor a flight
termination (DO_FLIGHTTERMINATION param1 > 0.5: the same), nor a home by coordinates (DO_SET_HOME: it
outlives arming and would move the check flight's take-off), and never changes the ATTITUDE stream interval: the vehicle stays on the ground unless a phase flies it, and can
fly after the fuzz, so the checks after it stay meaningful. It does try to change HEARTBEAT's (off,
absurd rates), which the bridge must refuse.
Most datagrams come from sockets bound to the ports the bridge sends to (its peers stay there); a few
from a stranger socket, after which a valid frame from the right socket restores the peer.

Afterwards (``check_bridge``): the bridge thread is alive, no exception escaped it, heartbeats arrive on
both links 1 s apart in sim time (a HEARTBEAT carries no time, so each one is dated by the
``time_boot_ms`` of the first time-stamped message after it, sent in the same tick), the telemetry is
finite (ATTITUDE, and a GLOBAL_POSITION_INT asked for with REQUEST_MESSAGE), and a fresh pymavlink
client (system id 245) sets HOLD, uploads the mission's fence and arms the vehicle. The checker
retries commands as the command protocol does and drops telemetry that piled up unread: the fuzz may
have raised every stream to the tick rate.

Three phases (``PHASES``), each on a fresh bridge: ``ground`` (the vehicle on the ground, as above),
``hover`` (armed and hovering at 5 m when the fuzz starts; it may end crashed, landed or disarmed in
the air, so arming is only required to be answered) and ``mission`` (``PatrolFlyer`` flies an offboard
mission through the fuzz, over the fuzz's own offboard socket, and takes the vehicle back whenever the
fuzz's valid commands take it; afterwards a fresh client lands it if it is still up and flies it,
``fly_after``). During the fuzz the process's resident memory is sampled.

The bench's CLI is ``bench/bridge_fuzz.py`` (a long fuzz, a million datagrams by default);
``tests/test_bridge_fuzz.py`` runs short ones. ``run`` returns the figures of one phase.
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
import socket
import struct
import threading
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.generator.mavcrc import x25crc

from sitl_bridge.fence import (CIRCLE_EXCLUSION, CIRCLE_INCLUSION, POLYGON_EXCLUSION, POLYGON_INCLUSION,
                               RETURN_POINT, box_items)
from sitl_bridge.mavlink import common as mavlink
from sitl_bridge.link import signing_key, signing_timestamp
from sitl_bridge.mavlink import mavutil
from sitl_bridge.params import SPECS
from sitl_bridge.px4 import FORCE_MAGIC, FlightMode, TypeMask, decode_custom_mode
from sitl_bridge.server import Bridge, BridgeConfig

M = mavlink
FUZZ_SYSID = 77
FUZZ_COMPID = 190
CHECK_SYSID = 245
FLOAT_MAX = 3.4028234663852886e38
NASTY_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 3.0, 4.0, 1e38, -1e38,
                FLOAT_MAX, -FLOAT_MAX, 1e-45, -1e-45, 1.17e-38, 2.0**31, -2.0**31, 2.0**32, 65535.0, 65536.0, 1e7,
                float(FORCE_MAGIC), 123456.789, -999.0, 90.0, 180.0, 1e-7, 4294967295.0)
KNOWN_COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
                  M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_DO_SET_MODE,
                  M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
                  M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_MISSION_START,
                  M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, M.MAV_CMD_DO_FLIGHTTERMINATION)
PROTECTED_STREAMS = (M.MAVLINK_MSG_ID_ATTITUDE,)
"""Streams the fuzz leaves alone: the checker dates heartbeats with ATTITUDE. (HEARTBEAT's own interval
is fuzzed: the bridge must refuse every change to it.)"""
MESSAGE_IDS = sorted(M.mavlink_map)
PARAM_NAMES = [s.name for s in SPECS]
MODES = [int(m) for m in FlightMode]
FENCE_COMMANDS = (POLYGON_INCLUSION, POLYGON_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION, RETURN_POINT)
MISSION_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY,
                 M.MAV_MISSION_TYPE_ALL, 4, 200, 255)


def frame_v2(msg_id: int, payload: bytes, seq: int, sysid: int = FUZZ_SYSID, compid: int = FUZZ_COMPID,
             crc_extra: int | None = None, incompat: int = 0, signature: bytes = b"") -> bytes:
    """A MAVLink 2 frame built by hand (CRC right when ``crc_extra`` is given, random otherwise)."""
    header = struct.pack("<BBBBBBBHB", M.PROTOCOL_MARKER_V2, len(payload), incompat, 0, seq & 0xFF, sysid, compid,
                         msg_id & 0xFFFF, (msg_id >> 16) & 0xFF)
    if crc_extra is None:
        crc = random.getrandbits(16)
    else:
        c = x25crc(header[1:] + payload)
        c.accumulate(bytes([crc_extra]))
        crc = c.crc
    return header + payload + struct.pack("<H", crc) + signature


@dataclass
class Datagram:
    port: str  # "offboard" or "gcs"
    data: bytes
    kind: str
    stranger: bool = False


def _fence_items(style: str, rng) -> list[tuple]:
    """The fence items of one upload ``style``: (seq, frame, command, param1, x, y, z), around D1's home."""
    lat0, lon0 = 412757012, 19870971  # D1's home, 1e-7 deg
    square = [(lat0 - 2000, lon0 - 2000), (lat0 + 2000, lon0 - 2000), (lat0 + 2000, lon0 + 2000),
              (lat0 - 2000, lon0 + 2000)]
    frame = M.MAV_FRAME_GLOBAL_INT
    if style in ("valid", "gap", "repeat", "abandon", "float_items"):
        return [(k, frame, POLYGON_INCLUSION, 4.0, x, y, 0.0) for k, (x, y) in enumerate(square)]
    if style == "circle":
        return [(0, frame, CIRCLE_INCLUSION, rng.choice((500.0, 1e6, 0.0, -5.0, math.nan, math.inf)), lat0, lon0, 0.0)]
    if style == "count_mismatch":
        return [(k, frame, POLYGON_INCLUSION, rng.choice((5.0, 3.0, 40.0)), x, y, 0.0) for k, (x, y) in enumerate(square)]
    if style == "few_vertices":
        n = rng.choice((1, 2))
        return [(k, frame, POLYGON_INCLUSION, float(n), x, y, 0.0) for k, (x, y) in enumerate(square[:n])]
    if style == "nan_count":
        return [(k, frame, POLYGON_EXCLUSION, rng.choice((math.nan, math.inf, 4.5, -4.0, 1025.0, 1e38)), x, y, 0.0)
                for k, (x, y) in enumerate(square)]
    if style == "bad_lat":
        return [(k, frame, POLYGON_INCLUSION, 4.0, rng.choice((x, 2**31 - 1, -2**31, 900000001)), y, 0.0)
                for k, (x, y) in enumerate(square)]
    if style == "bad_frame":
        return [(k, rng.choice((M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, 255, frame)), POLYGON_INCLUSION,
                 4.0, x, y, 0.0) for k, (x, y) in enumerate(square)]
    if style == "bad_command":
        return [(k, frame, rng.choice((M.MAV_CMD_NAV_WAYPOINT, 0, 65535, POLYGON_EXCLUSION)), 4.0, x, y, 0.0)
                for k, (x, y) in enumerate(square)]
    if style == "degenerate":
        return [(k, frame, POLYGON_INCLUSION, 4.0, *(square[0] if k % 2 == 0 else square[1]), 0.0) for k in range(4)]
    if style == "bowtie":
        return [(k, frame, POLYGON_INCLUSION, 4.0, *square[j], 0.0) for k, j in enumerate((0, 2, 1, 3))]
    if style == "mixed":
        return [(0, frame, POLYGON_INCLUSION, 3.0, *square[0], 0.0), (1, frame, POLYGON_INCLUSION, 3.0, *square[1], 0.0),
                (2, frame, POLYGON_INCLUSION, 3.0, *square[2], 0.0),
                (3, frame, CIRCLE_EXCLUSION, 10.0, lat0 + 5000, lon0 + 5000, 0.0),
                (4, frame, RETURN_POINT, 0.0, lat0, lon0, math.nan)]
    raise ValueError(f"unknown fence style {style!r}")


class Fuzzer:
    """Generates the hostile datagrams (seeded)."""

    def __init__(self, seed: int = 0, target_sysid: int = 1):
        self.rng = random.Random(seed)
        self.target = target_sysid
        self.mav2 = M.MAVLink(None, srcSystem=FUZZ_SYSID, srcComponent=FUZZ_COMPID)
        self.mav1 = mavlink1.MAVLink(None, srcSystem=FUZZ_SYSID, srcComponent=FUZZ_COMPID)
        self.seq = 0

    # --------------------------------------------------------------- values
    def f(self) -> float:
        r = self.rng.random()
        if r < 0.6:
            return self.rng.choice(NASTY_FLOATS)
        if r < 0.8:
            return self.rng.uniform(-1e4, 1e4)
        return struct.unpack("<f", self.rng.getrandbits(32).to_bytes(4, "little"))[0]

    def u(self, bits: int) -> int:
        r = self.rng.random()
        top = (1 << bits) - 1
        if r < 0.3:
            return self.rng.choice((0, 1, top, top - 1, top >> 1, (top >> 1) + 1))
        return self.rng.getrandbits(bits)

    def i(self, bits: int) -> int:
        v = self.u(bits)
        return v - (1 << bits) if v >= 1 << (bits - 1) else v

    def targets(self) -> tuple[int, int]:
        return self.rng.choice(((self.target, 1), (self.target, 1), (self.target, 1), (0, 0), (self.target, 0),
                                (self.target + 1, 1), (self.target, 190), (255, 255)))

    def pname(self) -> bytes:
        r = self.rng.random()
        if r < 0.6:
            return self.rng.choice(PARAM_NAMES).encode()
        if r < 0.8:
            return bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(0, 16)))
        return self.rng.choice((b"", b"\x00" * 16, b"\xff" * 16, b"MIS_TAKEOFF_ALTX", b"mis_takeoff_alt", b"%s%s%n"))

    # --------------------------------------------------------------- valid messages with absurd values
    def command_params(self, cmd: int) -> list[float]:
        p = [self.f() for _ in range(7)]
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM and p[0] == 1.0:
            p[0] = self.rng.choice((0.0, 2.0, math.nan, -1.0, 1.0 + 1e-6))  # never a valid arm
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM and math.isfinite(p[1]) and int(p[1]) == FORCE_MAGIC:
            p[1] = self.rng.choice((0.0, float(FORCE_MAGIC) + 1.0, math.nan))  # nor the kill switch
        if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION and p[0] > 0.5:
            p[0] = self.rng.choice((0.0, 0.5, -1.0, math.nan))  # never a termination: nothing would be left to fly
        if cmd == M.MAV_CMD_DO_SET_HOME and not p[0] > 0.5:
            p[4] = self.rng.choice((math.nan, math.inf, 91.0, -1e38))  # never a home by coordinates (nor in
            p[6] = math.nan  # COMMAND_INT's x, y): it outlives arming, and an absurd one moves the check's take-off
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL and math.isfinite(p[0]) and int(p[0] + 0.5) in PROTECTED_STREAMS:
            p[0] = self.rng.choice((math.nan, 1e9, -1.0, float(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)))
        if cmd == M.MAV_CMD_DO_SET_MODE and self.rng.random() < 0.5:
            mode = self.rng.choice(MODES)
            p[:3] = [self.rng.choice((1.0, 0.0, 157.0, math.nan)), float((mode >> 16) & 0xFF), float((mode >> 24) & 0xFF)]
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL and self.rng.random() < 0.5:
            p[0] = float(self.rng.choice((M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_SYS_STATUS,
                                          M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 99999,
                                          M.MAVLINK_MSG_ID_HEARTBEAT)))
        return p

    def absurd(self, mav) -> object:
        rng = self.rng
        kind = rng.randrange(20)
        if kind >= 12:
            return self.absurd_other(mav, kind)
        ts, tc = self.targets()
        if kind <= 2:
            cmd = rng.choice(KNOWN_COMMANDS) if rng.random() < 0.8 else self.u(16)
            p = self.command_params(cmd)
            return mav.command_long_encode(ts, tc, cmd, self.u(8), *p)
        if kind == 3:
            cmd = rng.choice(KNOWN_COMMANDS) if rng.random() < 0.8 else self.u(16)
            p = self.command_params(cmd)
            return mav.command_int_encode(ts, tc, self.u(8), cmd, self.u(8), self.u(8), *p[:4], self.i(32), self.i(32),
                                          p[6])
        if kind <= 5:
            frame = rng.choice((M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                                M.MAV_FRAME_BODY_OFFSET_NED, self.u(8)))
            mask = rng.choice((self.u(16), 0, 0xFFFF, 0b0000_1111_1100_0111, 0b0000_1101_1111_1000))
            return mav.set_position_target_local_ned_encode(self.u(32), ts, tc, frame, mask,
                                                            *(self.f() for _ in range(11)))
        if kind == 6:
            return mav.param_set_encode(ts, tc, self.pname(), self.f(), self.u(8))
        if kind == 7:
            return mav.param_request_read_encode(ts, tc, self.pname(), self.i(16))
        if kind == 8:
            if rng.random() < 0.1:
                return mav.param_request_list_encode(ts, tc)
            return mav.mission_request_list_encode(ts, tc, *self.mtype(mav))
        if kind == 9:
            return mav.mission_count_encode(ts, tc, self.u(16), *self.mtype(mav))
        if kind == 10:
            which = rng.randrange(4)
            if which == 0:
                return mav.mission_request_int_encode(ts, tc, self.u(16), *self.mtype(mav))
            if which == 1:
                return mav.mission_request_encode(ts, tc, self.u(16), *self.mtype(mav))
            if which == 2:
                return mav.mission_clear_all_encode(ts, tc, *self.mtype(mav, allow_fence=False))
            return mav.mission_ack_encode(ts, tc, self.u(8), *self.mtype(mav))
        # a stray mission item, in or out of an upload
        if rng.random() < 0.5:
            return mav.mission_item_int_encode(ts, tc, self.u(16), self.u(8), self.u(16), self.u(8), self.u(8),
                                               *(self.f() for _ in range(4)), self.i(32), self.i(32), self.f(),
                                               *self.mtype(mav))
        return mav.mission_item_encode(ts, tc, self.u(16), self.u(8), self.u(16), self.u(8), self.u(8),
                                       *(self.f() for _ in range(7)), *self.mtype(mav))

    def quaternion(self) -> list[float]:
        r = self.rng.random()
        if r < 0.3:
            return [self.f() for _ in range(4)]
        if r < 0.45:
            return self.rng.choice(([0.0] * 4, [math.nan] * 4, [2.0, 0.0, 0.0, 0.0], [1e38, 1e38, 1e38, 1e38]))
        q = [self.rng.gauss(0.0, 1.0) for _ in range(4)]  # a real attitude, any at all (upside down too)
        n = math.sqrt(sum(x * x for x in q)) or 1.0
        return [x / n for x in q]

    def absurd_other(self, mav, kind: int) -> object:
        """The other messages the autopilot handles (attitude setpoints, sticks, follow-me, mission current,
        logs, a GCS heartbeat), a signing-key change and global setpoints (ignored, as unhandled)."""
        rng = self.rng
        ts, tc = self.targets()
        if kind <= 13:
            mask = rng.choice((self.u(8), 0, 0x07, 0x80, 0x87, 0xFF, 0x40))
            return mav.set_attitude_target_encode(self.u(32), ts, tc, mask, self.quaternion(), self.f(), self.f(),
                                                  self.f(), rng.choice((self.f(), rng.uniform(-1.0, 2.0))))
        if kind == 14:
            target = rng.choice((ts, 0, self.u(8)))
            return mav.manual_control_encode(target, self.i(16), self.i(16), self.i(16), self.i(16), self.u(16))
        if kind == 15:
            return mav.follow_target_encode(self.u(64), self.u(8), self.i(32), self.i(32), self.f(),
                                            [self.f() for _ in range(3)], [self.f() for _ in range(3)],
                                            self.quaternion(), [self.f() for _ in range(3)],
                                            [self.f() for _ in range(3)], self.u(64))
        if kind == 16:
            if rng.random() < 0.5:
                return mav.mission_set_current_encode(ts, tc, self.u(16))
            return mav.log_request_list_encode(ts, tc, self.u(16), self.u(16))
        if kind == 17 and mav is self.mav2:
            return mav.setup_signing_encode(ts, tc, [rng.getrandbits(8) for _ in range(32)], self.u(64))
        if kind == 18:
            return mav.heartbeat_encode(self.u(8), self.u(8), self.u(8), rng.choice(MODES + [self.u(32)]), self.u(8))
        frame = rng.choice((M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                            M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, self.u(8)))
        return mav.set_position_target_global_int_encode(self.u(32), ts, tc, frame, self.u(16), self.i(32), self.i(32),
                                                         *(self.f() for _ in range(9)))

    def mtype(self, mav, allow_fence: bool = True) -> tuple:
        if mav is self.mav1:
            return ()
        t = self.rng.choice(MISSION_TYPES)
        if not allow_fence and t in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_ALL):
            t = M.MAV_MISSION_TYPE_RALLY  # clearing the fence is legitimate, but leaves nothing to check
        return (t,)

    def pack(self, msg, mav=None) -> bytes:
        mav = mav or self.mav2
        return msg.pack(mav)

    def valid_frame(self) -> bytes:
        """A valid frame (MAVLink 2, sometimes 1) of a message the autopilot handles."""
        if self.rng.random() < 0.15:
            msg = self.absurd(self.mav1)
            if msg.get_msgId() < 256:
                return self.pack(msg, self.mav1)
        return self.pack(self.absurd(self.mav2))

    # --------------------------------------------------------------- fence uploads
    def fence_upload(self, port: str) -> list[tuple[str, bytes, str]]:
        """One blind fence upload: MISSION_COUNT then the items (maybe broken, maybe abandoned)."""
        rng = self.rng
        mav = self.mav2
        style = rng.choice(("valid", "circle", "count_mismatch", "few_vertices", "nan_count", "bad_lat", "bad_frame",
                            "bad_command", "gap", "repeat", "degenerate", "bowtie", "abandon", "huge", "float_items",
                            "mixed"))
        if style == "huge":
            n = rng.choice((1024, 1025, 65535))
            return [(port, self.pack(mav.mission_count_encode(self.target, 1, n, M.MAV_MISSION_TYPE_FENCE)), "fence")]
        items = _fence_items(style, rng)
        count = len(items)
        if style == "gap":
            items = [it for it in items if it[0] != 2]
        elif style == "repeat":
            items = items[:2] + items[1:]
        elif style == "abandon":
            items = items[:rng.randint(0, 3)]
        out = [(port, self.pack(mav.mission_count_encode(self.target, 1, count, M.MAV_MISSION_TYPE_FENCE)), "fence")]
        for seq, fr, cmd, p1, x, y, z in items:
            if style == "float_items":
                msg = mav.mission_item_encode(self.target, 1, seq, fr, cmd, 0, 1, p1, 0, 0, 0, x * 1e-7, y * 1e-7, z,
                                              M.MAV_MISSION_TYPE_FENCE)
            else:
                msg = mav.mission_item_int_encode(self.target, 1, seq, fr, cmd, 0, 1, p1, 0, 0, 0, x, y, z,
                                                  M.MAV_MISSION_TYPE_FENCE)
            out.append((port, self.pack(msg), "fence"))
        return out

    def plan_upload(self, port: str) -> list[tuple[str, bytes, str]]:
        """One blind mission (plan) upload: MISSION_COUNT then the items, with absurd parameters and
        coordinates, wrong frames, gaps, repeats, or abandoned half way."""
        rng, mav = self.rng, self.mav2
        lat0, lon0 = 412757012, 19870971  # D1's home, 1e-7 deg
        n = rng.choice((1, 2, 3, 5, 8))
        items = []
        for seq in range(n):
            cmd = rng.choice((M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_WAYPOINT,
                              M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                              M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_JUMP, self.u(16)))
            frame = rng.choice((M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_MISSION,
                                self.u(8)))
            near = rng.random() < 0.6
            x = lat0 + rng.randint(-3000, 3000) if near else self.i(32)
            y = lon0 + rng.randint(-3000, 3000) if near else self.i(32)
            z = rng.uniform(2.0, 40.0) if near else self.f()
            items.append((seq, frame, cmd, [self.f() if rng.random() < 0.3 else 0.0 for _ in range(4)], x, y, z))
        style = rng.choice(("whole", "whole", "gap", "repeat", "abandon", "overrun"))
        count = n
        if style == "gap" and n > 1:
            del items[rng.randrange(1, n)]
        elif style == "repeat":
            items.insert(rng.randrange(n), items[0])
        elif style == "abandon":
            items = items[:rng.randint(0, n - 1)]
        elif style == "overrun":
            count = max(n - 1, 1)
        out = [(port, self.pack(mav.mission_count_encode(self.target, 1, count, M.MAV_MISSION_TYPE_MISSION)), "plan")]
        for seq, frame, cmd, params, x, y, z in items:
            out.append((port, self.pack(mav.mission_item_int_encode(self.target, 1, seq, frame, cmd, 0, 1, *params, x, y,
                                                                      z, M.MAV_MISSION_TYPE_MISSION)), "plan"))
        return out

    # --------------------------------------------------------------- raw frames
    def random_bytes(self) -> bytes:
        n = self.rng.choice((0, 1, 2, 5, 10, 11, 12, 20, self.rng.randint(0, 300), self.rng.randint(0, 600)))
        data = bytearray(self.rng.getrandbits(8) for _ in range(n))
        if data and self.rng.random() < 0.2:
            data[0] = self.rng.choice((M.PROTOCOL_MARKER_V1, M.PROTOCOL_MARKER_V2))
        return bytes(data)

    def payload_frame(self, signed: bool = False) -> bytes:
        msg_id = self.rng.choice(MESSAGE_IDS)
        cls = M.mavlink_map[msg_id]
        size = cls.unpacker.size
        n = size if self.rng.random() < 0.6 else self.rng.randint(0, size)
        fill = self.rng.random()
        if fill < 0.15:
            payload = bytes([0xFF]) * n
        elif fill < 0.25:
            payload = b"\x7f\xc0\x00\x00" * (n // 4) + b"\x00" * (n % 4)  # NaN floats (little endian 0x7fc00000 swapped)
        else:
            payload = bytes(self.rng.getrandbits(8) for _ in range(n))
        self.seq += 1
        if signed:
            return frame_v2(msg_id, payload, self.seq, crc_extra=cls.crc_extra, incompat=M.MAVLINK_IFLAG_SIGNED,
                            signature=bytes(self.rng.getrandbits(8) for _ in range(13)))
        # sometimes another sender, or a frame claiming to come from the vehicle itself
        sysid, compid = self.rng.choice(((FUZZ_SYSID, FUZZ_COMPID),) * 6 + ((0, 0), (255, 0), (self.target, 1)))
        return frame_v2(msg_id, payload, self.seq, sysid, compid, crc_extra=cls.crc_extra)

    def unknown_frame(self) -> bytes:
        while True:
            msg_id = self.rng.getrandbits(24)
            if msg_id not in M.mavlink_map:
                break
        payload = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(0, 255)))
        self.seq += 1
        return frame_v2(msg_id, payload, self.seq, crc_extra=self.rng.getrandbits(8))

    def mutate(self, frame: bytes, how: str) -> bytes:
        data = bytearray(frame)
        if how == "truncated":
            return bytes(data[:self.rng.randrange(len(data))])
        if how == "bitflip":
            for _ in range(self.rng.randint(1, 8)):
                k = self.rng.randrange(len(data) * 8)
                data[k // 8] ^= 1 << (k % 8)
            return bytes(data)
        if how == "lenlie":
            data[1] = self.rng.getrandbits(8)
            return bytes(data)
        raise ValueError(how)

    # --------------------------------------------------------------- the stream
    def one(self) -> tuple[bytes, str]:
        r = self.rng.random()
        if r < 0.10:
            return self.random_bytes(), "random"
        if r < 0.20:
            return self.mutate(self.valid_frame(), "truncated"), "truncated"
        if r < 0.30:
            return self.mutate(self.valid_frame(), "bitflip"), "bitflip"
        if r < 0.34:
            return self.mutate(self.valid_frame(), "lenlie"), "lenlie"
        if r < 0.54:
            return self.payload_frame(), "payload"
        if r < 0.58:
            return self.unknown_frame(), "unknown"
        if r < 0.61:
            return self.payload_frame(signed=True), "signed"
        if r < 0.91:
            return self.valid_frame(), "absurd"
        parts = []
        for _ in range(self.rng.randint(2, 6)):
            parts.append(self.rng.choice((self.valid_frame, self.payload_frame, self.random_bytes))())
        return b"".join(parts), "burst"

    def stream(self, n: int) -> Iterator[Datagram]:
        """The ``n`` datagrams one at a time (a long fuzz is never all in memory); the uploads under way
        (fence or plan, one per link) are interleaved with everything else."""
        queues: dict[str, list] = {"offboard": [], "gcs": []}
        made = 0
        while made < n:
            port = "offboard" if self.rng.random() < 0.5 else "gcs"
            q = queues[port]
            if q and self.rng.random() < 0.7:  # an upload under way: its next frame
                p, data, kind = q.pop(0)
                made += 1
                yield Datagram(p, data, kind)
                continue
            if not q and self.rng.random() < 0.03:
                q.extend(self.fence_upload(port) if self.rng.random() < 0.65 else self.plan_upload(port))
                continue
            data, kind = self.one()
            made += 1
            yield Datagram(port, data, kind, stranger=self.rng.random() < 0.02)

    def datagrams(self, n: int) -> list[Datagram]:
        return list(self.stream(n))


# ------------------------------------------------------------------------- sending
@dataclass
class FuzzReport:
    sent: int = 0
    kinds: Counter = field(default_factory=Counter)
    wall_s: float = 0.0
    replies: Counter = field(default_factory=Counter)
    acks: Counter = field(default_factory=Counter)
    mission_acks: Counter = field(default_factory=Counter)
    exceptions: list = field(default_factory=list)
    acks_by_command: Counter = field(default_factory=Counter)
    """The fuzz's commands' COMMAND_ACKs by (command, MAV_RESULT)."""
    stranger_replies: Counter = field(default_factory=Counter)
    """What the bridge sent to the stranger socket while it held a link's peer (by message type)."""
    receive_drops: dict = field(default_factory=dict)
    """Datagrams the kernel dropped at each fuzz socket (its receive buffer full), by link."""


def udp_drops(sock: socket.socket) -> int | None:
    """Datagrams the kernel dropped at ``sock`` for want of buffer (Linux /proc/net/udp), None elsewhere."""
    port = sock.getsockname()[1]
    try:
        with open("/proc/net/udp") as f:
            for line in f.readlines()[1:]:
                cols = line.split()
                if int(cols[1].split(":")[1], 16) == port:
                    return int(cols[12])
    except (OSError, ValueError, IndexError):
        return None
    return None


POSITION_ONLY = int(TypeMask.VELOCITY_IGNORE | TypeMask.ACCEL_IGNORE | TypeMask.YAW_IGNORE | TypeMask.YAW_RATE_IGNORE)


def patrol_square(fence, side_m: float = 20.0) -> tuple[list[tuple[float, float]], float]:
    """A square from home (north, east corners) and an altitude for ``PatrolFlyer`` inside the box ``fence``
    (a ``sim.mission.Geofence``), 2 m or more from its faces."""
    north = side_m if fence.north_max_m - 2.0 >= side_m else -side_m
    east = side_m if fence.east_max_m - 2.0 >= side_m else -side_m
    return [(0.0, 0.0), (north, 0.0), (north, east), (0.0, east)], min(8.0, fence.alt_max_m - 3.0)


class PatrolFlyer:
    """A client flying an offboard mission through the fuzz's own offboard socket, as an operator whose radio
    link an attacker shares: arm, take off, then position setpoints around a square at ``alt_m``
    (``patrol_square``), lap after lap. It sees only what the vehicle sends back on that link (HEARTBEAT
    for mode, arming and a crash; LOCAL_POSITION_NED, asked for again when the fuzz has slowed it) and, in
    vehicle time, sends a setpoint every 100 ms and at most one command a second. Whenever the fuzz's
    valid commands land it or take it out of offboard, it takes over again; a crash ends its mission.
    ``key``: it signs (MAVLink 2), as the bridge's own links do (``sitl_bridge.link``)."""

    SYSID = 246
    SETPOINT_MS, COMMAND_MS = 100, 1000

    def __init__(self, home_alt_amsl_m: float, corners_ne: list[tuple[float, float]], alt_m: float,
                 key: bytes | None = None):
        self.mav = M.MAVLink(None, srcSystem=self.SYSID, srcComponent=1)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = signing_timestamp()
            self.mav.signing.sign_outgoing = True
        self.takeoff_alt_amsl_m, self.alt_m = home_alt_amsl_m + alt_m, alt_m
        self.corners = list(corners_ne)
        self.t_ms = 0  # vehicle time: the newest time_boot_ms heard
        self.armed = self.crashed = False
        self.mode = None
        self.pos_ned = None
        self.pos_ms = self.setpoint_ms = self.command_ms = -10**9
        self.offboard_since_ms = None
        self.corner = 0
        self.stats = Counter()
        self.heartbeat_ms: list[int] = []
        """Vehicle times of the heartbeats heard on the link during the fuzz."""
        self._heartbeat_pending = False

    def observe(self, m) -> None:
        if m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
            return
        t = m.get_type()
        if hasattr(m, "time_boot_ms"):
            self.t_ms = max(self.t_ms, int(m.time_boot_ms))
            if self._heartbeat_pending:  # dated by the first time-stamped message after it (same tick)
                self.heartbeat_ms.append(int(m.time_boot_ms))
                self._heartbeat_pending = False
        if t == "HEARTBEAT":
            self._heartbeat_pending = True
            self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = int(m.custom_mode)
            if self.mode == FlightMode.OFFBOARD and mode != FlightMode.OFFBOARD:
                self.stats["taken_out_of_offboard"] += 1
            self.mode = mode
            if m.system_status == M.MAV_STATE_EMERGENCY and not self.crashed:
                self.crashed = True
                self.stats["crashed_at_s"] = round(self.t_ms / 1e3, 1)
        elif t == "LOCAL_POSITION_NED":
            self.pos_ned, self.pos_ms = (m.x, m.y, m.z), self.t_ms

    def act(self, send) -> None:
        """Send what the mission needs now (``send(message)`` puts it on the link)."""
        t = self.t_ms
        if self.crashed or self.mode is None:
            return
        in_offboard = self.mode == FlightMode.OFFBOARD
        if in_offboard:
            self.offboard_since_ms = self.offboard_since_ms if self.offboard_since_ms is not None else t
        elif self.offboard_since_ms is not None:
            self.stats["offboard_ms"] += t - self.offboard_since_ms
            self.offboard_since_ms = None
        may_command = t - self.command_ms >= self.COMMAND_MS
        if may_command and t - self.pos_ms > 1000:  # the fuzz slowed or stopped LOCAL_POSITION_NED: 10 Hz again
            self._command(send, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)
            self.stats["position_stream_restored"] += 1
            return
        if self.pos_ned is None:
            return
        alt = -self.pos_ned[2]
        if not self.armed:
            if may_command:
                self._command(send, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
                self.stats["arm_requests"] += 1
            return
        if self.mode == FlightMode.TAKEOFF:
            return  # climbing
        if alt < 1.0 and not in_offboard:  # on the ground: take off (in the air, the setpoints climb)
            if may_command:
                self._command(send, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), self.takeoff_alt_amsl_m)
                self.stats["takeoff_requests"] += 1
            return
        if t - self.setpoint_ms >= self.SETPOINT_MS:
            k = len(self.corners)
            n, e = self.corners[self.corner % k]
            if math.hypot(self.pos_ned[0] - n, self.pos_ned[1] - e) < 1.5 and in_offboard:
                self.corner += 1
                self.stats["corners_reached"] += 1
                n, e = self.corners[self.corner % k]
            send(self.mav.set_position_target_local_ned_encode(t, 1, 1, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY, n, e,
                                                               -self.alt_m, 0, 0, 0, 0, 0, 0, 0, 0))
            self.setpoint_ms = t
            self.stats["setpoints"] += 1
        if not in_offboard and may_command:
            main, sub = decode_custom_mode(FlightMode.OFFBOARD)
            self._command(send, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
            self.stats["offboard_requests"] += 1

    def _command(self, send, cmd: int, *params) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        send(self.mav.command_long_encode(1, 1, cmd, 0, *p))
        self.command_ms = self.t_ms

    def figures(self) -> dict:
        """What the mission did: laps, time in offboard (vehicle s), requests it had to make again, a crash."""
        st = dict(self.stats)
        if self.offboard_since_ms is not None:
            st["offboard_ms"] = st.get("offboard_ms", 0) + self.t_ms - self.offboard_since_ms
        gaps = [b - a for a, b in zip(self.heartbeat_ms, self.heartbeat_ms[1:])]
        out = {"laps": self.corner // len(self.corners), "vehicle_s": round(self.t_ms / 1e3, 1),
               "offboard_s": round(st.pop("offboard_ms", 0) / 1e3, 1), "crashed": self.crashed,
               "heartbeats": len(self.heartbeat_ms), "heartbeat_gap_max_ms": max(gaps, default=None),
               "heartbeat_gaps_over_1500_ms": sum(g > 1500 for g in gaps)}
        out.update(st)
        return out


def fuzz_bridge(bridge: Bridge, datagrams: Iterable[Datagram], rate_hz: float = 4000.0,
                flyer: PatrolFlyer | None = None, every: int = 0, on_progress=None) -> FuzzReport:
    """Send ``datagrams`` to the running ``bridge`` at about ``rate_hz``, from the ports it sends to;
    ``flyer``'s messages go out on the offboard socket between them, and it hears that socket's replies.
    ``on_progress(sent)`` is called every ``every`` datagrams (0: never)."""
    cfg = bridge.config
    host = cfg.host
    socks = {}
    for name, port, bind in (("offboard", cfg.offboard_port, cfg.offboard_bind_port),
                             ("gcs", cfg.gcs_port, cfg.gcs_bind_port)):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)  # replies pile up between drains
        s.bind((host, port))
        s.setblocking(False)
        socks[name] = (s, (host, bind))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    stranger.bind((host, 0))
    stranger.setblocking(False)
    stranger_parser = M.MAVLink(None, srcSystem=CHECK_SYSID, srcComponent=1)
    stranger_parser.robust_parsing = True
    parsers = {name: M.MAVLink(None, srcSystem=CHECK_SYSID, srcComponent=1) for name in socks}
    for parser in parsers.values():
        parser.robust_parsing = True
    off_sock, off_addr = socks["offboard"]

    def fly() -> None:
        if flyer is not None:
            flyer.act(lambda msg: off_sock.sendto(msg.pack(flyer.mav), off_addr))

    report = FuzzReport()
    restore = Fuzzer(seed=12345)
    t0 = time.perf_counter()
    try:
        for k, d in enumerate(datagrams):
            sock, addr = socks[d.port]
            try:
                (stranger if d.stranger else sock).sendto(d.data, addr)
            except OSError:
                pass
            if d.stranger:  # the stranger took the link's peer: give it back with a valid frame
                sock.sendto(restore.pack(restore.mav2.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                                       0, 0, 0)), addr)
            report.sent += 1
            report.kinds[d.kind] += 1
            if k % 32 == 31:
                _drain(socks, parsers, report, flyer)
                _drain({"stranger": (stranger, None)}, {"stranger": stranger_parser}, report, stranger=True)
                fly()
                ahead = (k + 1) / rate_hz - (time.perf_counter() - t0)
                if ahead > 0:
                    time.sleep(ahead)
            if every and report.sent % every == 0 and on_progress is not None:
                on_progress(report.sent)
        # end with a valid frame on each link from its usual port, so the peers are where clients listen
        for sock, addr in socks.values():
            sock.sendto(restore.pack(restore.mav2.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)),
                        addr)
        time.sleep(0.2)
        _drain(socks, parsers, report, flyer)
        _drain({"stranger": (stranger, None)}, {"stranger": stranger_parser}, report, stranger=True)
        report.receive_drops = {name: udp_drops(s) for name, (s, _) in socks.items()}
        report.receive_drops["stranger"] = udp_drops(stranger)
    finally:
        for s, _ in socks.values():
            s.close()
        stranger.close()
    report.wall_s = time.perf_counter() - t0
    return report


def _drain(socks, parsers, report: FuzzReport, flyer: PatrolFlyer | None = None, stranger: bool = False) -> None:
    for name, (sock, _) in socks.items():
        while True:
            try:
                data = sock.recv(65535)
            except (BlockingIOError, InterruptedError, OSError):
                break
            try:
                msgs = parsers[name].parse_buffer(data) or []
            except Exception:
                continue
            for m in msgs:
                t = m.get_type()
                if stranger:
                    report.stranger_replies[t] += 1
                    continue
                report.replies[t] += 1
                if t == "COMMAND_ACK":
                    report.acks[m.result] += 1
                    if m.target_system == FUZZ_SYSID:  # the fuzz's own commands, not the mission client's
                        report.acks_by_command[(m.command, m.result)] += 1
                elif t == "MISSION_ACK":
                    report.mission_acks[m.type] += 1
                if flyer is not None and name == "offboard":
                    flyer.observe(m)


# ------------------------------------------------------------------------- checking
HEARTBEAT_TOL_MS = 25
"""One 20 ms tick of dating slack, plus rounding."""


def heartbeat_times(conn, count: int, timeout_s: float) -> list[int]:
    """Sim times (ms) of ``count`` heartbeats of system 1, each dated by the next time-stamped message."""
    times: list[int] = []
    pending = False
    end = time.monotonic() + timeout_s
    while len(times) < count and time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.5)
        if m is None or m.get_srcSystem() != conn.target_system:
            continue
        if m.get_type() == "HEARTBEAT":
            pending = True
        elif pending and hasattr(m, "time_boot_ms"):
            times.append(int(m.time_boot_ms))
            pending = False
    return times


def wait_msg(conn, msg_type: str, cond=lambda m: True, timeout_s: float = 5.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = conn.recv_match(type=msg_type, blocking=True, timeout=max(0.0, end - time.monotonic()))
        if m is not None and cond(m):
            return m
    return None


def drain(conn) -> int:
    """Drop the datagrams waiting on a pymavlink UDP connection (telemetry that piled up unread)."""
    n = 0
    while True:
        try:
            conn.port.recv(65535)
        except (BlockingIOError, InterruptedError):
            return n
        n += 1


def command(conn, cmd: int, *params, timeout_s: float = 2.0, attempts: int = 3):
    """COMMAND_LONG, retried as the command protocol does (confirmation counts up); the ack's result or None."""
    p = list(params) + [0.0] * (7 - len(params))
    for confirmation in range(attempts):
        drain(conn)
        conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, confirmation, *p)
        ack = wait_msg(conn, "COMMAND_ACK", lambda a: a.command == cmd and a.target_system == CHECK_SYSID, timeout_s)
        if ack is not None:
            return ack.result
    return None


def upload_fence(conn, items, timeout_s: float = 5.0):
    """The mission protocol for the fence (``FenceItem``s), as a ground station runs it; returns the MISSION_ACK
    type or None."""
    return upload_items(conn, M.MAV_MISSION_TYPE_FENCE, [(it.frame, it.command, 1, it.param1, 0.0, 0.0, 0.0, it.x,
                                                          it.y, it.z) for it in items], timeout_s)


def upload_mission(conn, items, timeout_s: float = 5.0):
    """The mission protocol for the mission (``flight_plan.PlanItem``s); returns the MISSION_ACK type or None."""
    return upload_items(conn, M.MAV_MISSION_TYPE_MISSION, [(it.frame, it.command, it.autocontinue, it.param1, it.param2,
                                                            it.param3, it.param4, it.x, it.y, it.z) for it in items],
                        timeout_s)


def upload_items(conn, mission_type: int, rows, timeout_s: float = 5.0):
    """Upload ``rows`` (frame, command, autocontinue, param1-4, x, y, z) as list ``mission_type``: every
    MISSION_REQUEST(_INT) answered until the MISSION_ACK, whose type it returns (None on a timeout)."""
    drain(conn)
    conn.mav.mission_count_send(conn.target_system, conn.target_component, len(rows), mission_type)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=0.5)
        if m is None or getattr(m, "target_system", CHECK_SYSID) != CHECK_SYSID:
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type
        frame, command, auto, p1, p2, p3, p4, x, y, z = rows[m.seq]
        conn.mav.mission_item_int_send(conn.target_system, conn.target_component, m.seq, frame, command, 0, auto,
                                       p1, p2, p3, p4, x, y, z, mission_type)
    return None


def check_bridge(bridge: Bridge, heartbeats: int = 5, phase: str = "ground", out: dict | None = None,
                 key: bytes | None = None) -> dict:
    """The checks after a fuzz of ``phase`` (``PHASES``); returns the figures (raises AssertionError on a failure).

    ``hover``: the fuzz hit a vehicle in the air, which it may have crashed or disarmed in flight (then
    arming is rightly denied): arming is tried and recorded, and the telemetry must be finite instead.
    ``mission``: a fresh client must then fly (``fly_after``). The figures go into ``out`` (if given) as
    they are measured, so that a failed check keeps those before it. ``key``: the links are signed, and the
    checker signs with it."""
    cfg = bridge.config
    assert bridge.is_alive(), "the bridge thread died"
    out = {} if out is None else out
    conns = {}
    try:
        for name, port in (("offboard", cfg.offboard_port), ("gcs", cfg.gcs_port)):
            conns[name] = mavutil.mavlink_connection(f"udpin:{cfg.host}:{port}", source_system=CHECK_SYSID)
            if key is not None:
                conns[name].setup_signing(key, sign_outgoing=True, link_id=0 if name == "offboard" else 1)
            # the fuzz may have raised every stream to the tick rate: room for the backlog of the other link
            conns[name].port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        timeout = 3.0 + (heartbeats + 2) * 1.0 / min(cfg.speed, 100.0) * 1.5
        for name, conn in conns.items():
            out[f"{name}_heartbeat_gaps_ms"] = _check_heartbeats(name, conn, heartbeats, timeout)
        off, gcs = conns["offboard"], conns["gcs"]
        drain(off)
        drain(gcs)
        att = wait_msg(off, "ATTITUDE", timeout_s=5.0)
        # the fuzz may have slowed or stopped the position streams: ask for one
        r = command(off, M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT))
        assert r == M.MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE GLOBAL_POSITION_INT after the fuzz: {r}"
        # it comes just before the ack (pymavlink keeps the last message of each type in .messages)
        gpi = off.messages.get("GLOBAL_POSITION_INT") or wait_msg(off, "GLOBAL_POSITION_INT", timeout_s=2.0)
        assert gpi is not None, "no GLOBAL_POSITION_INT after the fuzz, even on request"
        assert att is not None, "no ATTITUDE after the fuzz"
        values = [att.roll, att.pitch, att.yaw, att.yawspeed, gpi.relative_alt, gpi.lat, gpi.lon]
        assert all(math.isfinite(v) for v in values), f"non-finite telemetry after the fuzz: {att} {gpi}"
        if phase == "mission":
            fly_after(off, gcs, bridge, out=out)
            return out
        if phase == "hover":
            ap = bridge.autopilots[0]
            out["flying_end_state"] = {"armed": ap.armed, "crashed": ap.crashed, "landed": int(ap.landed),
                                       "mode": int(ap.mode), "pos_ned": [round(float(v), 2) for v in ap.pos]}
            r = command(off, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            out["arm_result_after_fuzz"] = r
            assert r is not None, "no COMMAND_ACK to an arm command after the fuzz"
            return out
        _check_still_flyable(bridge, off, gcs)
        out["armed_after_fuzz"] = True
    finally:
        for c in conns.values():
            c.close()
    assert bridge.is_alive(), "the bridge thread died during the checks"
    return out


def _check_heartbeats(name: str, conn, heartbeats: int, timeout_s: float) -> list[int]:
    """``heartbeats`` gaps between dated heartbeats on one link, each 1 s of sim time; returns them, ms."""
    drain(conn)
    hb = conn.wait_heartbeat(timeout=10.0)
    assert hb is not None, f"no heartbeat on the {name} link after the fuzz"
    times = heartbeat_times(conn, heartbeats + 1, timeout_s)
    assert len(times) == heartbeats + 1, f"{name}: only {len(times)} dated heartbeats within {timeout_s:.1f} s"
    gaps = [b - a for a, b in zip(times, times[1:])]
    bad = [g for g in gaps if abs(g - 1000) > HEARTBEAT_TOL_MS]
    assert not bad, f"{name}: heartbeat gaps {gaps} ms (sim time), expected 1000 +- {HEARTBEAT_TOL_MS}"
    return gaps


def _check_still_flyable(bridge: Bridge, off, gcs, disarm: bool = True) -> None:
    """A vehicle on the ground after the fuzz still holds, takes the mission's fence, arms (and disarms)."""
    hold = int(FlightMode.HOLD)
    r = command(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (hold >> 16) & 0xFF,
                (hold >> 24) & 0xFF)
    assert r == M.MAV_RESULT_ACCEPTED, f"DO_SET_MODE HOLD after the fuzz: {r}"
    fence = bridge.mission.geofence
    items = box_items(bridge.projection, fence.north_min_m, fence.north_max_m, fence.east_min_m, fence.east_max_m)
    r = upload_fence(gcs, items)
    assert r == M.MAV_MISSION_ACCEPTED, f"fence upload after the fuzz: MISSION_ACK {r}"
    r = command(off, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert r == M.MAV_RESULT_ACCEPTED, f"arming after the fuzz: {r} (autopilot mode " \
                                       f"{bridge.autopilots[0].mode}, prearm {bridge.autopilots[0].prearm_failure()})"
    if disarm:
        r = command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        assert r == M.MAV_RESULT_ACCEPTED, f"disarming after the fuzz: {r}"


def _vehicle_state(conn, st: dict, until, timeout_s: float, each=None) -> bool:
    """Read ``conn`` into ``st`` (armed, mode, crashed, landed, pos_ned) until ``until(st)`` or the timeout;
    ``each()`` runs between reads (a setpoint stream). Whether ``until`` came true."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if each is not None:
            each()
        m = conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE"], blocking=True,
                            timeout=0.01)
        if m is None or m.get_srcSystem() != 1:
            continue
        t = m.get_type()
        if t == "HEARTBEAT" and m.get_srcComponent() == 1:
            st.update(armed=bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), mode=int(m.custom_mode),
                      crashed=m.system_status == M.MAV_STATE_EMERGENCY)
        elif t == "LOCAL_POSITION_NED":
            st["pos_ned"] = (m.x, m.y, m.z)
        elif t == "EXTENDED_SYS_STATE":
            st["landed"] = int(m.landed_state)
        if {"armed", "pos_ned", "landed"} <= st.keys() and until(st):
            return True
    return False


def fly_after(off, gcs, bridge: Bridge, hop_m: float = 10.0, alt_m: float = 5.0, out: dict | None = None) -> dict:
    """A fresh client flies after the fuzz, over MAVLink alone: it asks for the streams it needs (as MAVSDK
    does on connecting), lands the vehicle if the fuzz left it in the air, then from the ground sets HOLD,
    uploads the mission's fence, arms, takes off to ``alt_m``, flies ``hop_m`` north in offboard (position
    setpoints, 10 Hz of vehicle time) and lands, and the vehicle disarms. Returns the figures; raises
    AssertionError where the flight fails."""
    wall = 1.0 / min(bridge.config.speed, 100.0)  # wall seconds per vehicle second, about
    for msg_id, us in ((M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000), (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000)):
        assert command(off, M.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), float(us)) == M.MAV_RESULT_ACCEPTED, \
            f"SET_MESSAGE_INTERVAL {msg_id} after the fuzz"
    st: dict = {}
    assert _vehicle_state(off, st, lambda s: True, 10.0), "no HEARTBEAT, LOCAL_POSITION_NED and EXTENDED_SYS_STATE"
    out = {} if out is None else out
    out["crashed_by_fuzz"] = bool(st["crashed"])
    assert not st["crashed"], "the fuzz crashed the vehicle (flight terminated): nothing left to fly"
    out["left_in_the_air"] = bool(st["armed"])
    if st["armed"]:
        assert command(gcs, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED, "LAND after the fuzz"
        landed = _vehicle_state(off, st, lambda s: s["landed"] == M.MAV_LANDED_STATE_ON_GROUND, 120 * wall + 5)
        assert landed, f"the vehicle the fuzz left in the air did not land: {st}"
        if not _vehicle_state(off, st, lambda s: not s["armed"], 5 * wall + 2):  # COM_DISARM_LAND may be off
            assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == M.MAV_RESULT_ACCEPTED, "disarm after landing"
    _check_still_flyable(bridge, off, gcs, disarm=False)
    home_alt = bridge.mission.home.alt_m
    assert command(off, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), home_alt + alt_m) == M.MAV_RESULT_ACCEPTED, \
        "take-off after the fuzz"
    up = _vehicle_state(off, st, lambda s: s["mode"] == FlightMode.HOLD and -s["pos_ned"][2] > alt_m - 0.5,
                        30 * wall + 5)
    assert up, f"the take-off after the fuzz did not reach {alt_m} m: {st}"
    start = st["pos_ned"]
    target = (start[0] + hop_m, start[1], -alt_m)
    last = [0.0]

    def setpoint() -> None:
        if time.monotonic() - last[0] >= 0.1 * wall:
            off.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY, *target,
                                                       0, 0, 0, 0, 0, 0, 0, 0)
            last[0] = time.monotonic()

    _vehicle_state(off, st, lambda s: False, 0.5 * wall + 0.1, each=setpoint)  # setpoints first, as PX4 wants
    main, sub = decode_custom_mode(FlightMode.OFFBOARD)
    assert command(off, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub) == \
        M.MAV_RESULT_ACCEPTED, "OFFBOARD after the fuzz"
    setpoint()

    def miss(s) -> float:
        return math.dist(s["pos_ned"], target)

    arrived = _vehicle_state(off, st, lambda s: miss(s) < 0.5, 40 * wall + 5, each=setpoint)
    assert arrived, f"the offboard hop after the fuzz did not arrive: {miss(st):.2f} m from {target}, {st}"
    out["hop_miss_m"] = round(miss(st), 2)
    assert command(off, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED, "LAND at the end of the flight after the fuzz"
    down = _vehicle_state(off, st, lambda s: not s["armed"], 60 * wall + 5)
    assert down, f"the vehicle did not land and disarm after the flight: {st}"
    out["flight_after_fuzz"] = "ok"
    return out


class ThreadErrors:
    """Collects exceptions escaping any thread (the bridge's) while active."""

    def __init__(self):
        self.errors: list[str] = []

    def __enter__(self):
        self._old = threading.excepthook

        def hook(args):
            import traceback
            self.errors.append("".join(traceback.format_exception(args.exc_type, args.exc_value, args.exc_traceback)))
            self._old(args)

        threading.excepthook = hook
        return self

    def __exit__(self, *exc):
        threading.excepthook = self._old


def take_off(bridge: Bridge, alt_m: float = 5.0, timeout_s: float = 30.0) -> None:
    """Arm and take off from the GCS port (then close it, for the fuzz to take it)."""
    cfg = bridge.config
    conn = mavutil.mavlink_connection(f"udpin:{cfg.host}:{cfg.gcs_port}", source_system=CHECK_SYSID)
    try:
        assert conn.wait_heartbeat(timeout=10.0) is not None, "no heartbeat before the fuzz"
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED, "arming before the fuzz"
        assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), bridge.mission.home.alt_m + alt_m) == \
            M.MAV_RESULT_ACCEPTED, "take-off before the fuzz"
        ap = bridge.autopilots[0]
        end = time.monotonic() + timeout_s
        while not (ap.mode == FlightMode.HOLD and -ap.pos[2] > alt_m - 0.5) and time.monotonic() < end:
            time.sleep(0.05)
        assert ap.mode == FlightMode.HOLD, "the take-off before the fuzz did not finish"
    finally:
        conn.close()


def _by_command(counts: Counter) -> dict:
    """{command name: {MAV_RESULT name: count}} from (command, result) counts; the random ids the fuzz sends
    beside ``KNOWN_COMMANDS`` go together under "other ids"."""
    out: dict = {}
    for (cmd, result), n in sorted(counts.items()):
        name = M.enums["MAV_CMD"][cmd].name if cmd in KNOWN_COMMANDS else "other ids"
        res = M.enums["MAV_RESULT"][result].name if result in M.enums["MAV_RESULT"] else str(result)
        res = res.removeprefix("MAV_RESULT_")
        out.setdefault(name, {})[res] = out.get(name, {}).get(res, 0) + n
    return out


PHASES = ("ground", "hover", "mission", "signed")
"""What the fuzz hits: a vehicle on the ground; one hovering at 5 m; one flying an offboard mission
(``PatrolFlyer``) whose client shares the offboard link with the fuzz; the same on links signed with a
key (MAVLink 2 signing) that the mission's client and the checker hold and the fuzz does not."""
SIGNED_PHASE_KEY = "00" * 31 + "01"
"""The ``signed`` phase's key, as ``BridgeConfig.signing_key`` takes it (64 hex digits; a test key)."""


def rss_mb() -> float:
    """This process's resident memory now, MB (Linux /proc; 0.0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return 0.0


def peak_rss_mb() -> float:
    """This process's peak resident memory so far, MB (ru_maxrss counts KiB on Linux)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6


def run(config: BridgeConfig, n: int, seed: int, rate_hz: float, heartbeats: int = 5, phase: str = "ground",
        samples: int = 20, progress=None) -> dict:
    """Fuzz a fresh bridge with ``config`` (``n`` datagrams of ``seed``, generated as they are sent), check it.
    Returns the figures (raises on a failure of the bridge's start, not of a check: ``check_error``).

    ``phase`` (``PHASES``): ``hover`` arms and takes off first; ``mission`` flies ``PatrolFlyer`` through
    the fuzz. ``samples`` times during the fuzz, the process's resident memory is recorded (``rss_mb``:
    datagrams sent, vehicle s, MB) and passed to ``progress(sent, n, vehicle_s, rss_mb)`` if given."""
    if phase not in PHASES:
        raise ValueError(f"phase must be one of {PHASES}, got {phase!r}")
    key = signing_key(SIGNED_PHASE_KEY) if phase == "signed" else None
    if key is not None:
        config = dataclasses.replace(config, signing_key=SIGNED_PHASE_KEY)
    with ThreadErrors() as te, Bridge(config) as bridge:
        if phase == "hover":
            take_off(bridge)
        flyer = None
        if phase in ("mission", "signed"):
            flyer = PatrolFlyer(bridge.mission.home.alt_m, *patrol_square(bridge.mission.geofence), key=key)
        sim0 = bridge.now_us
        memory = [[0, 0.0, round(rss_mb(), 1)]]

        def sample(sent: int) -> None:
            memory.append([sent, round((bridge.now_us - sim0) / 1e6, 1), round(rss_mb(), 1)])
            if progress is not None:
                progress(sent, n, *memory[-1][1:])

        report = fuzz_bridge(bridge, Fuzzer(seed).stream(n), rate_hz, flyer, every=max(n // max(samples, 1), 1),
                             on_progress=sample)
        stats = bridge.stats()
        sim_s = (bridge.now_us - sim0) / 1e6
        ap = bridge.autopilots[0]
        alive_after_fuzz = bridge.is_alive()
        checks: dict = {}
        check_error = None
        try:
            if alive_after_fuzz:
                check_bridge(bridge, heartbeats, "mission" if phase == "signed" else phase, out=checks, key=key)
        except AssertionError as e:
            check_error = str(e)
        figures = {
            "phase": phase, "datagrams": report.sent, "send_wall_s": round(report.wall_s, 2),
            "send_rate_hz": round(report.sent / report.wall_s, 1), "fuzz_sim_s": round(sim_s, 2),
            "kinds": dict(report.kinds),
            "bridge_datagrams": {k: v["datagrams"] for k, v in stats["links"][0].items()},
            "bridge_messages": {k: v["messages"] for k, v in stats["links"][0].items()},
            "bridge_bad_frames": {k: v["bad_frames"] for k, v in stats["links"][0].items()},
            "overruns": stats["overruns"], "replies": dict(report.replies.most_common(12)),
            "replies_to_stranger": dict(report.stranger_replies.most_common()),
            "receive_drops": report.receive_drops,
            "bridge_send_errors": {k: v["send_errors"] for k, v in stats["links"][0].items()},
            "command_acks": {int(k): v for k, v in sorted(report.acks.items())},
            "command_acks_by_command": _by_command(report.acks_by_command),
            "mission_acks": {int(k): v for k, v in sorted(report.mission_acks.items())},
            "commands_received": ap.commands_received, "setpoints_received": ap.setpoints_received,
            "setpoints_rejected": ap.setpoints_rejected, "alive_after_fuzz": alive_after_fuzz,
            "crashes": len(te.errors) + (not alive_after_fuzz),
            "thread_exceptions": te.errors, "check_error": check_error,
            "rss_mb": memory, "peak_rss_mb": round(max(peak_rss_mb(), *(m[2] for m in memory)), 1), **checks,
        }
        if flyer is not None:
            figures["mission_during_fuzz"] = flyer.figures()
    return figures
