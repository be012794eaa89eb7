"""The vehicle's GNSS receiver and what its estimator makes of it, from the mission's ``gnss`` block.

The same error as the environments' (``sim.gnss.GnssTrack``, keyed by the vehicle's seed, timed from its
arming): the position the autopilot knows is the truth plus that error, and everything of the autopilot
that reads a position -- its hold, reposition, return and mission controllers, its fence, and what it
reports (LOCAL_POSITION_NED, GLOBAL_POSITION_INT, GPS_RAW_INT) -- reads the known one, as PX4's read its
estimator's; the physics and the collision check keep the truth. The height is the barometer's, as PX4's
by default (EKF2_HGT_REF): the known altitude is the true one, and the GNSS's vertical error shows in
GPS_RAW_INT's altitude alone.

During an outage GPS_RAW_INT reports no fix (fix type 1, NO_FIX: a receiver that sees too few
satellites) at once, and the known position holds its last value; after EKF2_NOAID_TOUT (5 s) the
global position is invalid and the autopilot fails safe as it does when the GPS is switched off
(``sitl_bridge.failure_injection``).
"""

from __future__ import annotations

import math

import numpy as np

from sim.gnss import GnssTrack
from sim.mission import Gnss


class GnssReceiver:
    """The GNSS of ``vehicle``: ``tick`` (after each physics step) updates ``error_ned`` and the fix."""

    def __init__(self, vehicle, spec: Gnss, key: int):
        self.vehicle, self.spec, self.key = vehicle, spec, int(key)
        self.track = GnssTrack(spec, np.array([self.key], dtype=np.uint64))
        self.error_ned = np.zeros(3)
        """The known position minus the true one, metres NED (down 0: the barometer's height)."""
        self.raw_error_ned = np.zeros(3)
        """The receiver's fix minus the truth (GPS_RAW_INT), metres NED."""
        self.fix = True
        self.outage_since_us: int | None = None
        self._armed_us = vehicle.armed_us

    @property
    def accuracy_m(self) -> tuple[float, float]:
        """(horizontal, vertical) one-sigma accuracy the receiver reports, metres."""
        s = self.spec
        return math.hypot(s.horizontal_std_m, s.bias_std_m), math.hypot(s.vertical_std_m, 0.5 * s.bias_std_m)

    def tick(self) -> None:
        v = self.vehicle
        if v.armed_us != self._armed_us:  # a new flight: the error's clock starts again
            self._armed_us = v.armed_us
            self.track.reset(np.array([0]), np.array([self.key], dtype=np.uint64))
        truth = v.true_pos
        known, fix = self.track.measure(truth[None], np.array([(v.now_us - v.armed_us) / 1e6]))
        self.raw_error_ned = known[0] - truth
        self.error_ned = np.array([self.raw_error_ned[0], self.raw_error_ned[1], 0.0])
        self.fix = bool(fix[0])
        if self.fix:
            self.outage_since_us = None
        elif self.outage_since_us is None:
            self.outage_since_us = v.now_us
