"""What a flight is asked to do (``FlyConfig``), what it gives back (``FlightResult``), and the default network."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.navigator import Navigation
from agent.shield import CollisionPrevention

REPO = Path(__file__).resolve().parents[2]
SHIPPED_MODEL = REPO / "models" / "generalist" / "last.pt"
"""The default network: the generalist (``models/generalist``), trained over procedural neighbourhoods and never
in the built-in one, which delivers to any address (99-100 % on D1, D2 and D3; the D1 specialists stay in
``models/`` for the paper's tables)."""
VEHICLE_LOGS = "vehicle"
"""The embedded bridge's log folder in a record (``agent.fly``'s flight, ``agent.serve``'s service): its ULog
files under ``vehicle/log/``."""


@dataclass(frozen=True)
class FlyConfig:
    telemetry_timeout_s: float = 2.0
    """Wall seconds without any MAVLink message before the flight is abandoned."""
    camera_timeout_s: float = 2.0
    """Wall seconds without a depth frame (in offboard) before the flight is abandoned."""
    connect_timeout_s: float = 30.0
    takeoff_timeout_s: float = 120.0
    """Sim... and wall seconds allowed for take-off and settling (the vehicle clock may run fast)."""
    land: bool = True
    """End the flight on the ground (land) or, on success, as ``drop`` says; an evaluation episode ends at the
    outcome instead (False)."""
    drop: str = "land"
    """On success: ``land`` at the point and disarm, or ``gripper``: release the parcel over it and hold (``DROPS``)."""
    land_failed: bool = True
    """A flight that ends otherwise than in success, with the vehicle whole and in the air, lands where it stops
    (False: it holds there, for a companion that brings it home with the agent, as ``agent.serve`` does)."""
    prevention: CollisionPrevention | None = None
    """The shield over the network's choice (``agent.shield``: no forward step into what the camera shows
    ahead), or None: the network's greedy action always."""
    navigation: Navigation | None = None
    """Waypoints round what the drone has seen, shown to the network in place of the goal once it makes no
    progress (``agent.navigator``), or None: the network always sees the goal."""
    settle_alt_m: float = 0.05
    settle_speed_mps: float = 0.05
    """After take-off the agent starts once altitude and speed are this close to a hover at the cruise
    altitude. The embedded bridge uses 2 cm and 2 cm/s, so that flights start from the same state the
    environments start from (a hover at the cruise altitude) to about a centimetre."""


@dataclass
class FlightResult:
    outcome: str  # success | collision | geofence | timeout | failsafe | error | interrupted
    reason: str
    steps: int = 0
    episode_return: float = 0.0
    flight_time_s: float = 0.0
    path_length_m: float = 0.0
    wall_s: float = 0.0
    landed: bool = False
    landing_miss_m: float | None = None
    """On success, how far from the delivery point it touched down (horizontally, metres)."""
    dropped: bool = False
    """A gripper delivery released its parcel (the autopilot's final ACCEPTED of DO_GRIPPER)."""
    drop_miss_m: float | None = None
    """How far from the delivery point the parcel was released (horizontally, metres)."""
    drop_error: str | None = None
    """Why a gripper delivery that reached the point did not release its parcel."""
    refused: int | None = None
    """With collision prevention (``FlyConfig.prevention``), the forward steps it refused; None without it."""
    navigated: int | None = None
    """With navigation (``FlyConfig.navigation``), the decisions made toward a waypoint in place of the goal; None
    without it."""
    held_without_fix: int = 0
    """Steps the agent held the vehicle, deciding nothing, while the GNSS had no fix (``GNSS_LOSS_LIMIT_S``)."""
    held_for_traffic: int = 0
    """Steps the agent held the vehicle, deciding nothing, to let another vehicle by (``Flight.traffic``)."""
    holding: bool = False
    """The flight left the vehicle holding in the air, armed and whole (after a gripper drop, or a failure with
    ``FlyConfig.land_failed`` off)."""
    resends: int = 0
    """Commands the autopilot did not answer in time, sent again (a flight with resends may not repeat)."""
    lockstep_misses: int = 0
    """Frames an embedded bridge stopped waiting for the agent's answer (a flight with misses may not repeat)."""
    vehicle_log: dict | None = None
    """The autopilot's flight log of this flight as its log list names it at the end (``id``, ``size_bytes``,
    ``time_utc``: PX4's newest), and, against an embedded bridge, ``copy``: the ULog file it wrote in the record
    (``vehicle/log/...``); None if the autopilot lists no log."""
    battery: dict | None = None
    """The autopilot's battery (SYS_STATUS) at the flight's first and last report of it: ``start`` and ``end``, each
    ``remaining_pct`` and ``voltage_v`` (None where the autopilot does not know); None if it reported none."""
    path_ned: list = field(default_factory=list)
    decisions: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.outcome == "success"

    def _battery_text(self) -> str:
        ends = [(self.battery or {}).get(k) or {} for k in ("start", "end")]
        if ends[0].get("voltage_v") is None or ends[1].get("voltage_v") is None:
            return ""
        pct = [e.get("remaining_pct") for e in ends]
        of = f" ({pct[0]} -> {pct[1]} %)" if None not in pct else ""
        return f", battery {ends[0]['voltage_v']:.2f} -> {ends[1]['voltage_v']:.2f} V{of}"

    def line(self, mission: str) -> str:
        lat = [d["latency_ms"] for d in self.decisions]
        timing = f", decisions {np.median(lat):.1f} ms (max {max(lat):.1f}) after their frames" if lat else ""
        return (f"{mission}: {self.outcome} ({self.reason}) in {self.steps} steps, "
                f"{self.flight_time_s:.1f} s of flight, path {self.path_length_m:.1f} m, "
                f"return {self.episode_return:.2f}, wall {self.wall_s:.1f} s"
                f"{timing}{', landed' if self.landed else ''}"
                f"{f' {self.landing_miss_m:.2f} m from the point' if self.landing_miss_m is not None else ''}"
                f"{f', dropped {self.drop_miss_m:.2f} m from the point' if self.dropped else ''}"
                f"{f', not dropped: {self.drop_error}' if self.drop_error else ''}"
                f"{self._battery_text()}"
                f"{f', {self.resends} resends' if self.resends else ''}"
                f"{f', {self.refused} forward steps refused' if self.refused else ''}"
                f"{f', {self.navigated} decisions toward waypoints' if self.navigated else ''}"
                f"{f', held {self.held_without_fix} steps without a GNSS fix' if self.held_without_fix else ''}"
                f"{f', held {self.held_for_traffic} steps for traffic' if self.held_for_traffic else ''}"
                + (f", {self.lockstep_misses} lockstep frames missed (not repeatable)" if self.lockstep_misses else ""))
