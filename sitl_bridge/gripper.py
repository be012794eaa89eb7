"""MAV_CMD_DO_GRIPPER as PX4's payload deliverer answers it (``src/modules/payload_deliverer``, PX4 v1.14 on).

PX4 starts the payload deliverer only where ``PD_GRIPPER_EN`` is 1, and its commander leaves DO_GRIPPER
to that module: a vehicle without a gripper does not answer the command at all (the client times out).
With one (``PD_GRIPPER_TYPE`` 0, a servo without a feedback sensor), param 2 is the action,
GRIPPER_ACTION_RELEASE (0) or GRIPPER_ACTION_GRAB (1); param 1 (the instance) is not read:
- the state the gripper already holds: ACCEPTED;
- otherwise IN_PROGRESS at once (progress 255: unknown), and ACCEPTED ``PD_GRIPPER_TO`` seconds later,
  when a servo without a sensor is taken to have moved;
- the same action again while it moves: TEMPORARILY_REJECTED; the other action: the first one's
  requester gets CANCELLED, and the new one goes IN_PROGRESS;
- any other action: DENIED.

The gripper starts closed on its parcel (PX4 commands a grab at start and reports it done after the
timeout). Each release that completes is kept in ``drops`` with where the vehicle was, so a test or a
bench can tell where a parcel fell. PX4 reads ``PD_GRIPPER_EN`` at boot; here a PARAM_SET takes effect at
the next command (there is no reboot to emulate). Everything is timed on the vehicle's clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.px4 import LandedState

M = mavlink
RELEASE, GRAB = M.GRIPPER_ACTION_RELEASE, M.GRIPPER_ACTION_GRAB
GRABBED, RELEASING, RELEASED, GRABBING = "grabbed", "releasing", "released", "grabbing"
CANCELLED = 6
"""MAV_RESULT_CANCELLED (MAVLink's common.xml, PX4's VEHICLE_CMD_RESULT_CANCELLED), which this pymavlink's
dialect lacks."""
PROGRESS_UNKNOWN = 255
"""COMMAND_ACK ``progress`` of an IN_PROGRESS answer whose progress is not known (PX4's UINT8_MAX)."""


@dataclass(frozen=True)
class Drop:
    """A completed release: when (vehicle time, microseconds), where (local NED, metres), and whether the
    vehicle was on the ground (a parcel left by landing) or in the air (dropped)."""
    time_us: int
    pos_ned: tuple[float, float, float]
    on_ground: bool


class Gripper:
    """The payload deliverer of ``vehicle``: ``command`` answers DO_GRIPPER (None: no answer), ``service``
    completes a moving gripper and sends its final answer once per tick."""

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.state = GRABBED
        self.moving_since_us = 0
        self.requester = None
        """(link, system, component) of the command the gripper is carrying out."""
        self.drops: list[Drop] = []

    @property
    def enabled(self) -> bool:
        p = self.vehicle.params
        return int(p["PD_GRIPPER_EN"]) == 1 and int(p["PD_GRIPPER_TYPE"]) == 0

    def command(self, p, link, system: int, component: int) -> tuple[int | None, int]:
        """DO_GRIPPER's seven parameters from (``system``, ``component``) on ``link`` -> (MAV_RESULT or None for
        no answer, progress)."""
        if not self.enabled:
            return None, 0
        action = round(p[1])
        moving = {RELEASING: RELEASE, GRABBING: GRAB}.get(self.state)
        if moving is not None and action == moving:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, 0
        if (self.state, action) in ((GRABBED, GRAB), (RELEASED, RELEASE)):
            return M.MAV_RESULT_ACCEPTED, 0
        if action not in (RELEASE, GRAB):
            return M.MAV_RESULT_DENIED, 0
        if moving is not None:
            self._answer(CANCELLED)
        self.state = RELEASING if action == RELEASE else GRABBING
        self.moving_since_us = self.vehicle.now_us
        self.requester = (link, system, component)
        return M.MAV_RESULT_IN_PROGRESS, PROGRESS_UNKNOWN

    def service(self) -> None:
        """Complete the movement whose time has come (once per tick)."""
        if self.state not in (RELEASING, GRABBING):
            return
        v = self.vehicle
        if v.now_us - self.moving_since_us < v.params["PD_GRIPPER_TO"] * 1e6:
            return
        if self.state == RELEASING:
            self.drops.append(Drop(v.now_us, tuple(float(x) for x in np.asarray(v.pos)),
                                   v.landed != LandedState.IN_AIR))
        self.state = RELEASED if self.state == RELEASING else GRABBED
        self._answer(M.MAV_RESULT_ACCEPTED)

    def _answer(self, result: int) -> None:
        link, system, component = self.requester
        self.requester = None
        self.vehicle.send(link, link.mav.command_ack_encode(M.MAV_CMD_DO_GRIPPER, result, 0, 0, system, component))
        if self.vehicle.flight_log is not None:
            self.vehicle.flight_log.ack(M.MAV_CMD_DO_GRIPPER, result, 0, (system, component))
