"""One emulated vehicle as its autopilot sees it: identity, flight state, the offboard target, outgoing messages.

The protocol handlers (``commands``, ``param_protocol``, ``mission_protocol``, ``offboard``), the mode state
machine (``modes``) and the telemetry encoders (``telemetry``) all read and change this one object; none of
them holds flight state of its own apart from what its protocol needs (a fence upload in progress).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.failure_injection import FailureInjection
from sitl_bridge.fence import Geofence
from sitl_bridge.geo import MapProjection
from sitl_bridge.manual_control import Sticks
from sitl_bridge.offboard import OffboardTarget
from sitl_bridge.params import Params
from sitl_bridge.px4 import FlightMode, LandedState

COMP_ID = mavlink.MAV_COMP_ID_AUTOPILOT1


class Vehicle:
    """Vehicle ``index`` (system id ``sysid``), flying row ``index`` of the batched physics ``state``.

    Positions are local NED metres around the local origin, whose altitude is ``origin_alt_amsl_m``;
    times are the sim clock's ``now_us`` (microseconds since boot).
    """

    def __init__(self, index: int, sysid: int, state, projection: MapProjection, home_alt_amsl_m: float,
                 geofence: Geofence, params: Params, log=None):
        self.index, self.sysid = index, sysid
        self.state = state
        self.projection = projection
        self.origin_alt_amsl_m = home_alt_amsl_m
        self.params = params
        self.geofence = geofence
        self.log = log or (lambda text: None)
        self.gnss = None
        """The GNSS receiver (``sitl_bridge.gnss_receiver.GnssReceiver``) when the mission has a GNSS error."""
        self.armed = False
        self.mode = int(FlightMode.HOLD)
        self.landed = LandedState.ON_GROUND
        self.crashed = False
        self.resting_since_us: int | None = None
        """Since when the vehicle has been low and still (the land detector)."""
        self.fall_us: int | None = None
        """When a crashed vehicle's fall was last stepped (sim clock)."""
        self.home_ned = self.pos.copy()
        self.home_yaw = float(self.yaw)
        self.manual_home = False
        """Home was set by a client's coordinates (DO_SET_HOME): arming keeps it, as PX4 keeps a manual home."""
        self.terminated = False
        """A client terminated the flight (DO_FLIGHTTERMINATION): crashed, and HEARTBEAT says FLIGHT_TERMINATION."""
        self.target: OffboardTarget | None = None
        self.hold_pos = self.pos.copy()
        self.hold_yaw = float(self.yaw)
        self.takeoff_z = 0.0
        self.armed_us = 0
        self.touchdown_us: int | None = None
        self.failsafe_at_us: int | None = None
        """When a failsafe's hold ends in its final action ``failsafe_mode`` (None: no failsafe pending)."""
        self.failsafe_mode = FlightMode.LAND
        self.sticks = Sticks()
        """The latest MANUAL_CONTROL (``sitl_bridge.manual_control``), received at ``sticks_us``."""
        self.sticks_us: int | None = None
        self.manual_lock_xy: np.ndarray | None = None
        """POSCTL/ALTCTL: the held position (north, east) and altitude (NED z), when the sticks are centred."""
        self.manual_lock_z: float | None = None
        self.manual_vel_sp: np.ndarray | None = None
        """ALTCTL: the horizontal velocity setpoint the tilt sticks integrate into."""
        self.manual_tick_us: int | None = None
        self.failures = FailureInjection(self)
        """Injected failures (MAV_CMD_INJECT_FAILURE): the GPS."""
        self.descending = False
        """Landing without a position (the position-loss failsafe's Descend): no horizontal hold."""
        self.attitude_vel_sp: np.ndarray | None = None
        """Offboard attitude: the velocity setpoint (NED) the attitude's acceleration integrates into."""
        self.fence_breached = False
        self.last_safe_pos = self.pos.copy()
        self.rtl_phase = ""
        self.rtl_z = 0.0
        self.plan: list = []
        """The mission (``flight_plan.PlanItem``s) as uploaded and accepted."""
        self.rally: list = []
        """The rally points (``rally.RallyItem``s) as uploaded: kept, not flown to."""
        self.plan_seq = 0
        """The current mission item."""
        self.plan_started = False
        self.plan_reached = -1
        """The last mission item reached (MISSION_ITEM_REACHED)."""
        self.plan_target = None
        """Local NED target of the current position item, set when it becomes current."""
        self.plan_hold_until_us: int | None = None
        self.plan_speed_mps = math.nan
        """DO_CHANGE_SPEED's ground speed for the mission (NaN: the speed limit)."""
        self.announcements: list[int] = []
        """Message ids to send on every link after this tick (built by the telemetry encoders)."""
        self.outbox: list[tuple[object | None, object]] = []
        """(link, message), or (None, a function of a link's encoder to its message) for every link."""
        self.statustexts: list[tuple[int, str]] = []
        self.companion_attached = False
        """Lockstep: a companion answers the camera frames (set by its setpoints, cleared by a POWEROFF
        heartbeat or a missed frame)."""
        self.setpoints_received = 0
        self.setpoints_rejected = 0
        self.commands_received = 0
        self.now_us = 0
        self.attitude_fn = None
        """Roll, pitch, yaw from a 6-DOF model, when the dynamics have one (JSBSim)."""

    # ------------------------------------------------------------------ views on the physics state
    @property
    def pos(self) -> np.ndarray:
        """The position the autopilot knows (local NED, m): the truth, or with a GNSS error the truth plus it
        (``sitl_bridge.gnss_receiver``; then a copy: write the truth through ``true_pos``)."""
        if self.gnss is None:
            return self.state.pos_ned[self.index]
        return self.state.pos_ned[self.index] + self.gnss.error_ned

    @property
    def true_pos(self) -> np.ndarray:
        """Where the vehicle is (a view on the physics state)."""
        return self.state.pos_ned[self.index]

    @property
    def vel(self) -> np.ndarray:
        return self.state.vel_ned[self.index]

    @property
    def yaw(self) -> float:
        return float(self.state.yaw_rad[self.index])

    # ------------------------------------------------------------------ outputs
    def send(self, link, message) -> None:
        """Queue ``message`` for ``link`` (the server sends the outbox after each step)."""
        self.outbox.append((link, message))

    def broadcast(self, build) -> None:
        """Send ``build(mav)`` on every link, each encoded by its own ``mav``."""
        self.outbox.append((None, build))

    def announce(self, msg_id: int) -> None:
        """Send message ``msg_id`` as it is after this tick on every link (MISSION_CURRENT on a change, ...)."""
        if msg_id not in self.announcements:
            self.announcements.append(msg_id)

    @property
    def plan_complete(self) -> bool:
        return bool(self.plan) and self.plan_seq >= len(self.plan)

    def statustext(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT for every link (the server encodes it per link, in chunks if it is long)."""
        self.statustexts.append((severity, text))
        self.log(f"vehicle {self.index}: {text}")
