"""The link's set-up and the setpoint's MAVLink form: the depth camera beside the link, where the autopilot's
local frame lies in the mission's, the geo-fence uploaded and read back, the speed limits to decode with, and a
``Setpoint`` as SET_POSITION_TARGET_LOCAL_NED takes it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from pymavlink.dialects.v20 import common as M

from agent.vehicle_link import DepthCamera, LinkError, VehicleLink
from agent.virtual_camera import VirtualCamera
from sim.camera import CameraModel
from sim.dynamics import Setpoint, VelocityLoop
from sim.geodesy import MapProjection
from sim.mission import Geofence, Mission
from sitl_bridge.fence import box_items
from sitl_bridge.px4 import VELOCITY_XY_Z_YAW_RATE_MASK, VELOCITY_YAW_RATE_MASK

VIRTUAL_CAMERA = "virtual"
"""``--camera virtual``: ``agent.virtual_camera.VirtualCamera`` instead of a depth stream."""
SPEED_LIMITS = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN")
"""The autopilot's velocity limits the action decoder clips to (PX4 parameters, m/s)."""


def open_camera(link: VehicleLink, mission: Mission, url: str, world=None) -> DepthCamera | VirtualCamera:
    """The depth stream at ``url``; or, given the mission's ``world``, a ``VirtualCamera`` rendering the depth from
    it at the pose the autopilot reports over ``link`` (the mission's camera)."""
    if world is not None:
        return VirtualCamera(link, world, CameraModel(max_range_m=mission.depth_max_m), sensor=mission.camera)
    return DepthCamera(url)


def origin_offset_ned(link: VehicleLink, projection: MapProjection, home_alt_m: float) -> np.ndarray:
    """(3,) m: where the autopilot's local origin (its GPS_GLOBAL_ORIGIN, asked for) lies in the mission's frame,
    so that mission frame = autopilot local frame + this."""
    link.request_message(M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
    link.until(lambda: link.telemetry.origin, 5.0, "GPS_GLOBAL_ORIGIN")
    o = link.telemetry.origin
    n, e = projection.project(o.latitude * 1e-7, o.longitude * 1e-7)
    return np.array([n, e, -(o.altitude * 1e-3 - home_alt_m)])


def upload_fence(link: VehicleLink, projection: MapProjection, fence: Geofence) -> int:
    """Upload the mission's geo-fence (its box's vertices) and read it back; the number of vertices. Raises
    ``LinkError`` if what the autopilot gives back differs."""
    items = box_items(projection, fence.north_min_m, fence.north_max_m, fence.east_min_m, fence.east_max_m)
    link.upload_fence(items)
    back = link.download_fence()
    if [(i.command, i.x, i.y) for i in back] != [(i.command, i.x, i.y) for i in items]:
        raise LinkError("the fence read back from the autopilot differs from the one uploaded")
    return len(items)


def speed_limits(link: VehicleLink, log=print) -> VelocityLoop:
    """The velocity limits to decode actions with: the autopilot's (its parameters), where they are below
    those the network was trained with; the trained ones where the autopilot does not say."""
    trained = VelocityLoop()
    limits = {}
    for name in SPEED_LIMITS:
        try:
            theirs = link.read_param(name)
        except LinkError as err:
            log(f"{err}: decoding with the trained {name} ({getattr(trained, name):g} m/s)")
            continue
        if theirs != getattr(trained, name):
            log(f"the autopilot's {name} is {theirs:g} m/s, the network was trained at "
                f"{getattr(trained, name):g} m/s: the agent flies within the lower")
        limits[name] = min(theirs, getattr(trained, name))
    return replace(trained, **limits)


def mavlink_setpoint(sp: Setpoint, offset_z_m: float) -> tuple[int, float, np.ndarray, float]:
    """Vehicle 0's ``Setpoint`` (mission frame) -> SET_POSITION_TARGET_LOCAL_NED's type mask, z (the
    autopilot's local frame: mission z - ``offset_z_m``), velocity NED and yaw rate."""
    if sp.z_hold[0]:
        return VELOCITY_XY_Z_YAW_RATE_MASK, float(sp.z_ned[0] - offset_z_m), sp.vel_ned[0], float(sp.yaw_rate_rps[0])
    return VELOCITY_YAW_RATE_MASK, 0.0, sp.vel_ned[0], float(sp.yaw_rate_rps[0])
