"""MAV_CMD_INJECT_FAILURE, as PX4 SITL takes it, and what a GPS failure does to the vehicle.

PX4's MAVLink receiver answers DENIED while SYS_FAILURE_EN is 0; otherwise the simulator's handler
takes the failure. Here that is the GPS (FAILURE_UNIT_SENSOR_GPS, types OFF and OK, any instance), as
PX4's MAVLink-bridge simulator handles it; every other unit or type is UNSUPPORTED (PX4 SITL: sensors
on the Gazebo Classic / jMAVSim bridge, motors through ESC telemetry, battery with SIM_BAT_ENABLE --
none of them emulated here).

With the GPS off, as PX4's streams and estimator do it: 1 s after the last fix GPS_RAW_INT reports no
fix (fix type 0, no coordinates, accuracies 65535, 255 satellites); after EKF2_NOAID_TOUT (5 s) of dead
reckoning the global position is invalid -- GLOBAL_POSITION_INT stops, and a vehicle in the air in a
mode that needs a position fails safe to Descend (PX4's land without position: AUTO.LAND, holding no
position, "Failsafe activated: no position, descending"); after 7 s "GNSS data fusion stopped" and the
GPS leaves SYS_STATUS's present sensors (its health bit is off from the loss of the fix). The GPS back
(type OK): the fix returns at once; the failsafe stays until another mode is chosen. Arming needs a fix.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

M = mavlink
NO_FIX_AFTER_US = 1_000_000
POSITION_INVALID_AFTER_US = 5_000_000
"""PX4's EKF2_NOAID_TOUT default."""
FUSION_STOPPED_AFTER_US = 7_000_000


class FailureInjection:
    """The injected failures of ``vehicle`` (the GPS: off since ``gps_off_us``, None while it works)."""

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.gps_off_us: int | None = None
        self._announced = False

    def command(self, p) -> int:
        """INJECT_FAILURE's parameters (unit, type, instance) -> MAV_RESULT."""
        v = self.vehicle
        if int(v.params["SYS_FAILURE_EN"]) != 1:
            return M.MAV_RESULT_DENIED
        unit, kind = int(p[0]), int(p[1])
        if unit != M.FAILURE_UNIT_SENSOR_GPS or kind not in (M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF):
            return M.MAV_RESULT_UNSUPPORTED
        if kind == M.FAILURE_TYPE_OFF:
            if self.gps_off_us is None:
                self.gps_off_us, self._announced = v.now_us, False
        else:
            self.gps_off_us = None
        return M.MAV_RESULT_ACCEPTED

    def _off_for_us(self) -> int:
        """How long the position has had no GNSS: the GPS switched off, or a GNSS outage (``gnss_receiver``)."""
        v = self.vehicle
        off = -1 if self.gps_off_us is None else v.now_us - self.gps_off_us
        outage = v.gnss.outage_since_us if v.gnss is not None else None
        return off if outage is None else max(off, v.now_us - outage)

    @property
    def in_outage(self) -> bool:
        """A GNSS outage: the receiver works but has no fix (GPS_RAW_INT fix type NO_FIX)."""
        g = self.vehicle.gnss
        return g is not None and not g.fix

    @property
    def gps_fix(self) -> bool:
        off = -1 if self.gps_off_us is None else self.vehicle.now_us - self.gps_off_us
        return off < NO_FIX_AFTER_US and not self.in_outage

    @property
    def global_position_valid(self) -> bool:
        return self._off_for_us() < POSITION_INVALID_AFTER_US

    @property
    def gps_fused(self) -> bool:
        return self._off_for_us() < FUSION_STOPPED_AFTER_US

    def service(self) -> bool:
        """Once per tick: the 'fusion stopped' text when its time comes. Returns whether the global position is
        invalid (then a vehicle in the air in a mode that needs one fails safe)."""
        v = self.vehicle
        if not self.gps_fused and not self._announced:
            self._announced = True
            v.statustext(M.MAV_SEVERITY_WARNING, "GNSS data fusion stopped")
        return not self.global_position_valid
