"""A pymavlink ground station's side of the MAVLink protocols, as the tests and the fuzz's checks run it:
wait for a message, drop what piled up unread, send a command and retry it as the command protocol
does, upload a fence or a mission, date heartbeats by the vehicle's clock. Each takes a
``mavutil.mavlink_connection``; ``command`` and the uploads only hear answers addressed to ``CHECK_SYSID``,
so open it with that source system."""

from __future__ import annotations

import time

from sitl_bridge.mavlink import common as M
from sitl_bridge.mavlink import mavutil
from sitl_bridge.px4 import TypeMask

CHECK_SYSID = 245
"""The checker's (a fresh ground station's) system id: a stranger to the fuzz (77) and the mission flyer (246)."""
POSITION_ONLY = int(TypeMask.VELOCITY_IGNORE | TypeMask.ACCEL_IGNORE | TypeMask.YAW_IGNORE | TypeMask.YAW_RATE_IGNORE)
"""A SET_POSITION_TARGET_LOCAL_NED type mask: position only."""


def connect(port: int, timeout_s: float = 10.0, **kwargs):
    """A pymavlink connection (system ``CHECK_SYSID``) listening where the bridge sends, as a companion would
    (udpin), once it has heard the autopilot's heartbeat."""
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=CHECK_SYSID, **kwargs)
    hb = m.wait_heartbeat(timeout=timeout_s)
    assert hb is not None, f"no heartbeat on {port}"
    m.target_component = 1  # the autopilot
    return m


def wait_for(conn, msg_type: str | list[str], cond=lambda msg: True, timeout_s: float = 10.0):
    """The first message of ``msg_type`` (a name, or a list of them) for which ``cond`` holds, or an AssertionError."""
    msg = wait_msg(conn, msg_type, cond, timeout_s)
    if msg is None:
        raise AssertionError(f"no {msg_type} satisfying the condition within {timeout_s} s")
    return msg


def set_param(conn, name: str, value: float) -> float:
    """PARAM_SET of a REAL32 and the autopilot's PARAM_VALUE echo; returns the value it now holds."""
    conn.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
    return wait_for(conn, "PARAM_VALUE", lambda p: p.param_id == name).param_value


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


def param_value(conn, name: str, timeout_s: float = 2.0, attempts: int = 3) -> float | None:
    """The autopilot's value of parameter ``name`` (PARAM_REQUEST_READ, retried), or None if it never answers."""
    for _ in range(attempts):
        drain(conn)
        conn.mav.param_request_read_send(conn.target_system, conn.target_component, name.encode(), -1)
        pv = wait_msg(conn, "PARAM_VALUE", lambda p: p.param_id == name, timeout_s)
        if pv is not None:
            return float(pv.param_value)
    return None


def home_local_ned(conn, timeout_s: float = 2.0) -> tuple[float, float, float] | None:
    """Home in the local frame (HOME_POSITION's x, y, z, asked for with REQUEST_MESSAGE), or None."""
    conn.messages.pop("HOME_POSITION", None)  # the answer, not one heard before
    if command(conn, M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HOME_POSITION)) != M.MAV_RESULT_ACCEPTED:
        return None
    home = conn.messages.get("HOME_POSITION") or wait_msg(conn, "HOME_POSITION", timeout_s=timeout_s)
    return None if home is None else (home.x, home.y, home.z)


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
