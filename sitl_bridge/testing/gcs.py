"""A pymavlink ground station's side of the MAVLink protocols, as the tests and the fuzz's checks run it:
wait for a message, drop what piled up unread, send a command and retry it as the command protocol
does, upload a fence or a mission, date heartbeats by the vehicle's clock. Each takes a
``mavutil.mavlink_connection``; ``command`` and the uploads only hear answers addressed to ``CHECK_SYSID``,
so open it with that source system."""

from __future__ import annotations

import time

from sitl_bridge.mavlink import common as M
from sitl_bridge.px4 import TypeMask

CHECK_SYSID = 245
"""The checker's (a fresh ground station's) system id: a stranger to the fuzz (77) and the mission flyer (246)."""
POSITION_ONLY = int(TypeMask.VELOCITY_IGNORE | TypeMask.ACCEL_IGNORE | TypeMask.YAW_IGNORE | TypeMask.YAW_RATE_IGNORE)
"""A SET_POSITION_TARGET_LOCAL_NED type mask: position only."""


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
