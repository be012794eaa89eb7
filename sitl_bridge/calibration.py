"""MAV_CMD_PREFLIGHT_CALIBRATION as PX4's commander answers it, with its ``[cal]`` STATUSTEXT protocol.

PX4 (``src/modules/commander``: Commander.cpp, calibration_messages.h and the gyro, accelerometer,
magnetometer and level calibrations) acknowledges the command once, ACCEPTED, and then reports the
calibration in STATUSTEXTs that ground stations and MAVSDK's calibration plugin parse:
``[cal] calibration started: 2 <sensor>``, ``[cal] progress <N>``, the side-by-side instructions of
the accelerometer and magnetometer, and ``[cal] calibration done: <sensor>`` (or ``failed`` /
``cancelled``). Armed, or with a calibration running, the command is TEMPORARILY_REJECTED; one with
parameters 1-6 all zero cancels a running calibration (ACCEPTED, ``[cal] calibration cancelled``) and
is otherwise ACCEPTED doing nothing.

Parameters: 1 gyro (param1 = 1), magnetometer (param2 = 1), barometer (param3 = 1), accelerometer
(param5 = 1), level horizon (param5 = 2), quick accelerometer (param5 = 4). What needs hardware this
emulation has not (radio (param4), airspeed (param6), ESCs (param7 = 1), temperature (3)) is
UNSUPPORTED.

Where a person turns a real vehicle onto each of its six sides (accelerometer, magnetometer), the
emulated vehicle is turned for them: each side is detected, measured and done in turn, so a client's
calibration flow runs to its end as it does on the bench. Everything is timed in vehicle time (the
sim clock), so it runs as fast as the bridge's ``--speed``.
"""

from __future__ import annotations

import math
from collections import deque

from pymavlink.dialects.v20 import common as mavlink

from sim.dynamics import GRAVITY_MPS2

M = mavlink
INFO, CRITICAL = M.MAV_SEVERITY_INFO, M.MAV_SEVERITY_CRITICAL
TEXT_GAP_US = 10_000
"""PX4 sleeps 10 ms after each calibration message."""
GYRO_PROGRESS_US = 100_000
"""The gyro calibration reports progress every 10 % at this interval (250 samples in about a second)."""
SIDE_US = 1_000_000
"""Vehicle time to detect, hold and measure one side (accelerometer, magnetometer)."""
LEVEL_PROGRESS_US = 100_000
"""The level calibration reports 0, 20, ... 80 % at this interval, then 100."""
SIDES = ("back", "front", "left", "right", "up", "down")
"""PX4's side names, in its order (``detect_orientation_str``)."""
TURNED_ORDER = ("down", "up", "left", "right", "front", "back")
"""The order the emulated vehicle is turned in: from resting level first, as a person starts."""
SIDE_SPECIFIC_FORCE = {"down": (0.0, 0.0, -1.0), "up": (0.0, 0.0, 1.0), "front": (-1.0, 0.0, 0.0),
                       "back": (1.0, 0.0, 0.0), "left": (0.0, 1.0, 0.0), "right": (0.0, -1.0, 0.0)}
"""What the accelerometer reads (body FRD, in g) on each side: level ("down"), upside down, nose down
("front"), tail down ("back"), left side down, right side down."""


def _is_set(value: float, wanted: int) -> bool:
    return math.isfinite(value) and int(value) == wanted


def _asks(value: float) -> bool:
    """A parameter that asks for something (finite, non-zero); MAVSDK sends NaN for the ones it leaves out."""
    return math.isfinite(value) and int(value) != 0


class Calibration:
    """The calibration worker of ``vehicle``: ``command`` answers MAV_CMD_PREFLIGHT_CALIBRATION, ``service``
    sends its messages as the vehicle's clock reaches them."""

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.pending: deque[tuple[int, int, str]] = deque()
        """(due time us, severity, text) still to send."""

    @property
    def running(self) -> bool:
        return bool(self.pending)

    def command(self, p) -> int:
        """The command's seven parameters -> MAV_RESULT (module docstring)."""
        v = self.vehicle
        idle_request = all(_is_set(x, 0) for x in p[:6])
        if self.running:
            if idle_request:
                self.pending.clear()
                v.statustext(CRITICAL, "[cal] calibration cancelled")
                return M.MAV_RESULT_ACCEPTED
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if v.armed:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if _is_set(p[0], 1):
            texts = self._gyro()
        elif _is_set(p[1], 1):
            texts = self._sides("mag")
        elif _is_set(p[2], 1):
            texts = [(0, INFO, "[cal] calibration started: 2 baro"), (GYRO_PROGRESS_US, INFO, "[cal] progress <100>"),
                     (GYRO_PROGRESS_US, INFO, "[cal] calibration done: baro")]
        elif _is_set(p[4], 1):
            texts = self._sides("accel")
        elif _is_set(p[4], 2):
            texts = self._level()
        elif _is_set(p[4], 4):
            texts = [(0, INFO, "[cal] calibration started: 2 accel"), (GYRO_PROGRESS_US, INFO, "[cal] progress <100>"),
                     (GYRO_PROGRESS_US, INFO, "[cal] calibration done: accel")]
        elif any(_asks(x) for x in p):  # radio, airspeed, ESC, temperature, or a value PX4 has no calibration for
            return M.MAV_RESULT_UNSUPPORTED
        else:  # nothing asked: nothing done
            return M.MAV_RESULT_ACCEPTED
        due = v.now_us
        for delay_us, severity, text in texts:
            due += delay_us + TEXT_GAP_US
            self.pending.append((due, severity, text))
        return M.MAV_RESULT_ACCEPTED

    def service(self) -> None:
        """Send the messages whose time has come (once per tick)."""
        v = self.vehicle
        while self.pending and self.pending[0][0] <= v.now_us:
            _, severity, text = self.pending.popleft()
            v.statustext(severity, text)

    # ------------------------------------------------------------------ the calibrations' messages
    @staticmethod
    def _gyro() -> list[tuple[int, int, str]]:
        texts = [(0, INFO, "[cal] calibration started: 2 gyro")]
        texts += [(GYRO_PROGRESS_US, INFO, f"[cal] progress <{pct}>") for pct in range(10, 101, 10)]
        return texts + [(0, INFO, "[cal] calibration done: gyro")]

    @staticmethod
    def _level() -> list[tuple[int, int, str]]:
        texts = [(0, INFO, "[cal] calibration started: 2 level")]
        texts += [(LEVEL_PROGRESS_US, INFO, f"[cal] progress <{pct}>") for pct in (0, 20, 40, 60, 80)]
        return texts + [(LEVEL_PROGRESS_US, INFO, "[cal] progress <100>"), (0, INFO, "[cal] calibration done: level")]

    @staticmethod
    def _sides(sensor: str) -> list[tuple[int, int, str]]:
        """The accelerometer's or the magnetometer's six sides, turned in ``TURNED_ORDER``."""
        texts = [(0, INFO, f"[cal] calibration started: 2 {sensor}")]
        done: list[str] = []
        for k, side in enumerate(TURNED_ORDER, start=1):
            pending = " ".join(s for s in SIDES if s not in done)
            texts += [(0, INFO, f"[cal] pending: {pending}"), (0, INFO, "[cal] hold vehicle still on a pending side"),
                      (SIDE_US // 4, INFO, f"[cal] {side} orientation detected"),
                      (0, INFO, f"[cal] {side} orientation detected")]
            if sensor == "accel":
                f = ", ".join(f"{GRAVITY_MPS2 * x:.2f}" for x in SIDE_SPECIFIC_FORCE[side])
                texts += [(0, INFO, f"[cal] Hold still, measuring {side} side"),
                          (SIDE_US // 2, INFO, f"[cal] {side} side result: [{f}]"),
                          (0, INFO, f"[cal] progress <{17 * k}>")]  # PX4's 17 per side: 102 after the sixth
            else:
                texts += [(0, INFO, "[cal] Rotate vehicle")]
                texts += [(SIDE_US // 8, INFO, f"[cal] {side} side calibration: progress <{pct}>")
                          for pct in range(round(100 * (k - 1) / 6) + 4, round(100 * k / 6), 4)]
            texts += [(SIDE_US // 4, INFO, f"[cal] {side} side done, rotate to a different side")] * 2
            if sensor == "mag":
                texts.append((0, INFO, f"[cal] progress <{round(100 * k / 6)}>"))
            done.append(side)
        return texts + [(0, INFO, f"[cal] calibration done: {sensor}")]
