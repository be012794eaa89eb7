"""The fuzz's hostile datagrams: ``Fuzzer`` generates them (seeded), ``frame_v2`` builds a MAVLink 2 frame by hand.

The kinds (seeded, generated as they are sent, so a long fuzz is never all in memory; sender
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
                 numbers, MISSION_SET_CURRENT), the log requests (LIST, DATA, ERASE, END), a GCS HEARTBEAT of
                 any type and mode, DO_REPOSITION climbing or descending in place, DO_GRIPPER,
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
outlives arming and would move the check flight's take-off), and never changes the ATTITUDE stream
interval: the vehicle stays on the ground unless a phase flies it, and can fly after the fuzz, so the
checks after it stay meaningful. It does try to change HEARTBEAT's (off,
absurd rates), which the bridge must refuse, and it does set home where the vehicle is, in the air too, as PX4
takes it: the fence's ceiling (GF_MAX_VER_DIST over home) rises with it, so a vehicle flown up to the ceiling
again and again ends far over the ground without ever leaving the fence in force (``sitl_bridge.testing.ceiling``
watches that). ``Datagram.stranger`` marks the few (2 % of those outside an upload)
to be sent from a stranger's socket rather than the link's usual one (``sitl_bridge.testing.fuzz`` sends them): a
stranger is heard, never answered.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.generator.mavcrc import x25crc

from sitl_bridge.fence import CIRCLE_EXCLUSION, CIRCLE_INCLUSION, POLYGON_EXCLUSION, POLYGON_INCLUSION, RETURN_POINT
from sitl_bridge.mavlink import common as M
from sitl_bridge.params import SPECS
from sitl_bridge.px4 import FORCE_MAGIC, FlightMode

FUZZ_SYSID = 77
FUZZ_COMPID = 190
FLOAT_MAX = 3.4028234663852886e38
NASTY_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 3.0, 4.0, 1e38, -1e38,
                FLOAT_MAX, -FLOAT_MAX, 1e-45, -1e-45, 1.17e-38, 2.0**31, -2.0**31, 2.0**32, 65535.0, 65536.0, 1e7,
                float(FORCE_MAGIC), 123456.789, -999.0, 90.0, 180.0, 1e-7, 4294967295.0)
KNOWN_COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
                  M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_DO_SET_MODE,
                  M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
                  M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_MISSION_START,
                  M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, M.MAV_CMD_DO_FLIGHTTERMINATION,
                  M.MAV_CMD_DO_GRIPPER, M.MAV_CMD_DO_ORBIT, M.MAV_CMD_DO_SET_MISSION_CURRENT,
                  M.MAV_CMD_GET_MESSAGE_INTERVAL)
"""The commands the fuzz sends most (beside random ids). Not MAV_CMD_INJECT_FAILURE nor PREFLIGHT_CALIBRATION:
a GPS failed or a calibration running would leave nothing for the checks after the fuzz to fly."""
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
        return [(k, frame, POLYGON_INCLUSION, rng.choice((5.0, 3.0, 40.0)), x, y, 0.0)
                for k, (x, y) in enumerate(square)]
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
        return [(0, frame, POLYGON_INCLUSION, 3.0, *square[0], 0.0),
                (1, frame, POLYGON_INCLUSION, 3.0, *square[1], 0.0),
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
        if cmd == M.MAV_CMD_DO_REPOSITION and self.rng.random() < 0.5:  # a plausible climb or descent in place
            p[4] = p[5] = math.nan
            p[6] = self.rng.choice((self.rng.uniform(-50.0, 300.0), self.rng.uniform(0.0, 30.0)))  # AMSL, home at 0
        if cmd == M.MAV_CMD_DO_GRIPPER and self.rng.random() < 0.5:
            p[0], p[1] = self.rng.choice((0.0, 1.0, 2.0)), self.rng.choice((0.0, 1.0, 2.0))  # instance, action
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL and math.isfinite(p[0]) and int(p[0] + 0.5) in PROTECTED_STREAMS:
            p[0] = self.rng.choice((math.nan, 1e9, -1.0, float(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)))
        if cmd == M.MAV_CMD_DO_SET_MODE and self.rng.random() < 0.5:
            mode = self.rng.choice(MODES)
            p[:3] = [self.rng.choice((1.0, 0.0, 157.0, math.nan)), float((mode >> 16) & 0xFF),
                     float((mode >> 24) & 0xFF)]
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
            which = rng.randrange(5)
            if which == 0:
                return mav.mission_set_current_encode(ts, tc, self.u(16))
            if which == 1:
                return mav.log_request_data_encode(ts, tc, self.u(16), self.u(32), self.u(32))
            if which == 2:
                return mav.log_erase_encode(ts, tc)
            if which == 3:
                return mav.log_request_end_encode(ts, tc)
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
            out.append((port, self.pack(mav.mission_item_int_encode(self.target, 1, seq, frame, cmd, 0, 1, *params,
                                                                      x, y, z, M.MAV_MISSION_TYPE_MISSION)), "plan"))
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
            # NaN floats (little endian 0x7fc00000 swapped)
            payload = b"\x7f\xc0\x00\x00" * (n // 4) + b"\x00" * (n % 4)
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
