"""Helpers for the tests that talk to a running bridge over real UDP."""

from __future__ import annotations

import time
from dataclasses import replace

from pymavlink import mavutil

from sitl_bridge.ports import free_udp_ports
from sitl_bridge import BridgeConfig


def bridge_config(**kwargs) -> BridgeConfig:
    """A config on free loopback ports (one vehicle unless told)."""
    off, off_bind, gcs, gcs_bind, cam = free_udp_ports(5)
    base = BridgeConfig(offboard_port=off, offboard_bind_port=off_bind, gcs_port=gcs, gcs_bind_port=gcs_bind,
                        camera_port=cam)
    return replace(base, **kwargs)


def connect(port: int, timeout_s: float = 10.0, **kwargs):
    """A pymavlink connection listening where the bridge sends, as a companion would (udpin)."""
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, **kwargs)
    hb = m.wait_heartbeat(timeout=timeout_s)
    assert hb is not None, f"no heartbeat on {port}"
    m.target_component = 1  # the autopilot
    return m


def wait_for(m, msg_type: str, cond=lambda msg: True, timeout_s: float = 10.0):
    """The first message of ``msg_type`` for which ``cond`` holds, or an AssertionError."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        msg = m.recv_match(type=msg_type, blocking=True, timeout=max(0.0, end - time.monotonic()))
        if msg is not None and cond(msg):
            return msg
    raise AssertionError(f"no {msg_type} satisfying the condition within {timeout_s} s")


def command(m, cmd: int, *params, timeout_s: float = 5.0):
    """COMMAND_LONG and its COMMAND_ACK; returns the ack's result."""
    p = list(params) + [0.0] * (7 - len(params))
    m.mav.command_long_send(m.target_system, m.target_component, cmd, 0, *p)
    ack = wait_for(m, "COMMAND_ACK", lambda a: a.command == cmd, timeout_s)
    return ack.result


def set_mode(m, mode: int) -> int:
    """DO_SET_MODE with a PX4 custom mode (``sitl_bridge.px4.FlightMode``); returns the ack's result."""
    from pymavlink.dialects.v20 import common as M

    from sitl_bridge.px4 import decode_custom_mode
    main, sub = decode_custom_mode(mode)
    return command(m, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)


def take_off(m, timeout_s: float = 30.0):
    """Arm, take off to MIS_TAKEOFF_ALT and wait for hold; returns the LOCAL_POSITION_NED at hold."""
    from pymavlink.dialects.v20 import common as M

    from sitl_bridge.px4 import FlightMode
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    nan = float("nan")
    assert command(m, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan) == M.MAV_RESULT_ACCEPTED
    wait_for(m, "HEARTBEAT", lambda h: h.custom_mode == FlightMode.HOLD, timeout_s)
    return wait_for(m, "LOCAL_POSITION_NED", timeout_s=timeout_s)


def send_velocity(m, vn: float, ve: float, z_ned: float, yaw_rate: float = 0.0, time_boot_ms: int = 0) -> None:
    """The agent's horizontal setpoint: north/east velocity, altitude held at ``z_ned``, a yaw rate."""
    from pymavlink.dialects.v20 import common as M

    from sitl_bridge.px4 import VELOCITY_XY_Z_YAW_RATE_MASK
    m.mav.set_position_target_local_ned_send(time_boot_ms, m.target_system, m.target_component, M.MAV_FRAME_LOCAL_NED,
                                             int(VELOCITY_XY_Z_YAW_RATE_MASK), 0.0, 0.0, z_ned, vn, ve, 0.0,
                                             0.0, 0.0, 0.0, 0.0, yaw_rate)
