"""A virtual depth camera: the companion renders the depth band itself, from the mission's world at the
pose the autopilot reports, so any autopilot -- PX4 SITL with its own physics (SIH), HITL, a vehicle
over an empty field -- flies through the virtual neighbourhood (``agent.fly --camera virtual``).

Frames come at ``hz`` of the autopilot's clock: one at the first LOCAL_POSITION_NED at or after each
multiple of the frame period (its ``time_boot_ms`` is the frame's time), rendered at that position and
the ATTITUDE's heading, level as the simulator's stabilised mount is. A frame is flagged collided
(``sitl_bridge.camera_stream.FLAG_COLLIDED``) when the vehicle's sphere met an object of the virtual
world on the way from the previous frame's position: nothing physical stops the vehicle, so the
flight ends there, as on any other collision. The ground is not an object (the autopilot lands).

The same interface as ``agent.vehicle_link.DepthCamera`` (``fileno``, ``frames``, ``last_frame_wall``,
``align``, ``close``): ``VehicleLink.wait`` reads it the same way.
"""

from __future__ import annotations

import time

import numpy as np

from agent.vehicle_link import VehicleLink
from sim.camera import CameraModel
from sim.depth import sense_depth
from sim.geometry import segment_clearance
from sim.mission import Camera
from sim.task import DRONE_RADIUS_M
from sim.world import World
from sitl_bridge.camera_stream import FLAG_COLLIDED, DepthFrame

SWEEP_STEP_M = 0.05
"""The collision check samples the path between two frames this finely (the bridge's ticks are 0.1 m at 5 m/s)."""


class VirtualCamera:
    """Depth frames rendered from ``world`` at the pose ``link`` reports; ``hz`` frames per second of vehicle time."""

    url = "virtual"
    after_telemetry = True
    """Its frames are made from the telemetry: ``VehicleLink.wait`` reads them after the telemetry."""
    collision_reason = "the vehicle met an object of the virtual world"

    def __init__(self, link: VehicleLink, world: World, camera: CameraModel = CameraModel(), hz: float = 10.0,
                 sensor: Camera = Camera()):
        self.link, self.world, self.camera, self.sensor = link, world, camera, sensor
        self.period_ms = int(round(1000.0 / hz))
        self.offset_ned: np.ndarray | None = None
        self.next_ms = 0
        self.counter = 0
        self.last_pos: np.ndarray | None = None
        self.last_frame_wall = time.monotonic()
        self._depth = np.zeros((1, camera.band_rows, camera.width), dtype=np.float32)

    def align(self, offset_ned: np.ndarray) -> None:
        """Mission frame = the autopilot's local frame + ``offset_ned`` (known once the autopilot gave its origin).
        Until then the camera renders in the local frame (take-off from the mission's start)."""
        self.offset_ned = np.asarray(offset_ned, dtype=np.float64)

    def fileno(self) -> int:
        return self.link.conn.fd  # a frame can come with any telemetry message

    def frames(self) -> list[DepthFrame]:
        """The frame due at the latest position, if its time has come (renders at most one per call)."""
        tel = self.link.telemetry
        local, att = tel.local, tel.attitude
        if local is None or att is None or local.time_boot_ms < self.next_ms:
            return []
        offset = self.offset_ned if self.offset_ned is not None else np.zeros(3)
        pos = np.array([local.x, local.y, local.z], dtype=np.float64) + offset
        yaw = float(att.yaw)
        sense_depth(self.world, pos[None], np.array([yaw]), self.camera, self.sensor, out=self._depth)
        start = self.last_pos if self.last_pos is not None else pos
        clearance, _ = segment_clearance(self.world.kind, self.world.params, start, pos, SWEEP_STEP_M)
        self.last_pos = pos
        t_ms = int(local.time_boot_ms)
        self.next_ms = (t_ms // self.period_ms + 1) * self.period_ms
        frame = DepthFrame(0, self.counter, t_ms * 1000, self._depth[0].copy(),
                           (*map(float, pos), float(att.roll), float(att.pitch), yaw), time.monotonic(),
                           FLAG_COLLIDED if clearance <= DRONE_RADIUS_M else 0)
        self.counter += 1
        self.last_frame_wall = time.monotonic()
        return [frame]

    def close(self) -> None:
        pass

