"""PX4's MAVLink vocabulary: custom flight modes, type masks, capabilities, health bits, failsafe texts.

PX4 packs its flight mode into HEARTBEAT.custom_mode as ``main << 16 | sub << 24``
(``px4_custom_mode.h``); clients such as MAVSDK decode exactly that.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag

from pymavlink.dialects.v20 import common as mavlink


class MainMode(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8


class PosctlSubMode(IntEnum):
    POSCTL = 0
    ORBIT = 1


class FlightMode(IntEnum):
    """The modes this autopilot flies, as (main, sub) pairs encoded in one int (``custom_mode``)."""

    HOLD = MainMode.AUTO << 16 | AutoSubMode.LOITER << 24
    TAKEOFF = MainMode.AUTO << 16 | AutoSubMode.TAKEOFF << 24
    LAND = MainMode.AUTO << 16 | AutoSubMode.LAND << 24
    RETURN = MainMode.AUTO << 16 | AutoSubMode.RTL << 24
    MISSION = MainMode.AUTO << 16 | AutoSubMode.MISSION << 24
    FOLLOW_TARGET = MainMode.AUTO << 16 | AutoSubMode.FOLLOW_TARGET << 24
    OFFBOARD = MainMode.OFFBOARD << 16
    POSCTL = MainMode.POSCTL << 16
    ORBIT = MainMode.POSCTL << 16 | PosctlSubMode.ORBIT << 24
    ALTCTL = MainMode.ALTCTL << 16
    MANUAL = MainMode.MANUAL << 16
    STABILIZED = MainMode.STABILIZED << 16


def custom_mode(main: int, sub: int = 0) -> int:
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def decode_custom_mode(value: int) -> tuple[int, int]:
    """``custom_mode`` -> (main, sub)."""
    return (int(value) >> 16) & 0xFF, (int(value) >> 24) & 0xFF


def mode_name(mode: int) -> str:
    try:
        return FlightMode(mode).name
    except ValueError:
        main, sub = decode_custom_mode(mode)
        return f"MODE({main},{sub})"


class TypeMask(IntFlag):
    """SET_POSITION_TARGET_LOCAL_NED.type_mask bits (MAVLink POSITION_TARGET_TYPEMASK): a set bit ignores the field."""

    X_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    Y_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    Z_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
    VX_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
    VY_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    VZ_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    AX_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    AY_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    AZ_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    FORCE_SET = mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
    YAW_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    YAW_RATE_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE

    POSITION_IGNORE = X_IGNORE | Y_IGNORE | Z_IGNORE
    VELOCITY_IGNORE = VX_IGNORE | VY_IGNORE | VZ_IGNORE
    ACCEL_IGNORE = AX_IGNORE | AY_IGNORE | AZ_IGNORE


# what MAVSDK's offboard plugin sends for set_velocity_ned / set_velocity_body
VELOCITY_YAW_MASK = TypeMask.POSITION_IGNORE | TypeMask.ACCEL_IGNORE | TypeMask.YAW_RATE_IGNORE
VELOCITY_YAW_RATE_MASK = TypeMask.POSITION_IGNORE | TypeMask.ACCEL_IGNORE | TypeMask.YAW_IGNORE
"""Velocity (x, y, z) and yaw rate: the agent's vertical actions."""
VELOCITY_XY_Z_YAW_RATE_MASK = (TypeMask.X_IGNORE | TypeMask.Y_IGNORE | TypeMask.VZ_IGNORE | TypeMask.ACCEL_IGNORE
                               | TypeMask.YAW_IGNORE)
"""Horizontal velocity, altitude (z position) and yaw rate: the agent's horizontal actions."""


CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
"""What AUTOPILOT_VERSION claims: only what is implemented (rally points are stored, as PX4 stores them; no
SET_POSITION_TARGET_GLOBAL_INT)."""

# SYS_STATUS sensor bits this vehicle has (all present, enabled and healthy unless a check fails)
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
           | mavlink.MAV_SYS_STATUS_GEOFENCE | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
           | mavlink.MAV_SYS_STATUS_PREARM_CHECK)

FORCE_MAGIC = 21196
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming/disarming (PX4)."""


class GeofenceAction(IntEnum):
    """PX4's GF_ACTION values."""

    @staticmethod
    def acts(value: float) -> bool:
        """Whether GF_ACTION ``value`` does something about a breach (hold, return, terminate, land): PX4's
        navigator then also refuses commanded targets outside the fence (``geofence_allows_position``)."""
        return int(value) not in (GeofenceAction.NONE, GeofenceAction.WARNING)

    NONE = 0
    WARNING = 1
    HOLD = 2
    RETURN = 3
    TERMINATE = 4
    LAND = 5


class LandedState(IntEnum):
    UNDEFINED = mavlink.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
    LANDING = mavlink.MAV_LANDED_STATE_LANDING
