"""MAVProxy, headless, as a ground station of the bridge: fence download, arming, take-off and landing.

MAVProxy runs as a subprocess in its interactive mode with commands written to its stdin (the
``--daemon`` and ``--non-interactive`` modes read no commands at all; ``--cmd`` runs them blind,
before anything is known about the vehicle). The test reads MAVProxy's stdout line by line and
writes each command when the previous one has shown its effect, then checks the bridge's state.

Two MAVProxy quirks with PX4 shape the commands: ``mode NAME`` passes PX4's (base, main, sub)
tuple where a number is expected and fails inside MAVProxy ("required argument is not a float"),
so modes are set with ``long DO_SET_MODE base main sub``; and ``takeoff ALT`` puts ALT in param7,
which PX4 (and the bridge) read as AMSL: the mission's home is at 0 m AMSL, so both readings agree.
"""

from __future__ import annotations

import math
import queue
import re
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("MAVProxy", reason="MAVProxy is not installed (pip install MAVProxy, or the 'test' extra)")

from sitl_bridge import Bridge  # noqa: E402
from sitl_bridge.mavlink import common as mavlink  # noqa: E402
from sitl_bridge.ports import loopback_config  # noqa: E402
from sitl_bridge.px4 import AutoSubMode, FlightMode, LandedState, MainMode  # noqa: E402

SPEED = 4.0
"""Sim seconds per wall second: take-off and landing take a few wall seconds."""
TAKEOFF_ALT_M = 5.0


class MAVProxy:
    """A headless MAVProxy process: write commands, wait for lines of its output."""

    def __init__(self, port: int, cwd):
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}", "--no-state",
             "--source-system=255"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1, cwd=cwd)
        self.lines: queue.Queue[str] = queue.Queue()
        self.transcript: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        self.transcript.append(f">>> {command}")
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = 20.0, past: bool = False) -> re.Match:
        """The first output line from now on (``past``: or already read) matching ``pattern``; fails with the
        transcript."""
        rx = re.compile(pattern)
        for line in self.transcript if past else ():
            m = None if line.startswith(">>> ") else rx.search(line)
            if m:
                return m
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            try:
                line = self.lines.get(timeout=min(left, 0.5))
            except queue.Empty:
                if self.proc.poll() is not None and self.lines.empty():
                    break
                continue
            self.transcript.append(line)
            m = rx.search(line)
            if m:
                return m
        pytest.fail(f"MAVProxy printed no line matching {pattern!r} within {timeout_s} s "
                    f"(exit code {self.proc.poll()}); transcript:\n" + "\n".join(self.transcript[-60:]))

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()  # EOF on stdin makes MAVProxy exit
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5)


def wait_until(cond, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    pytest.fail(f"timed out waiting for {what}")


def do_set_mode(mode: FlightMode) -> str:
    main, sub = (int(mode) >> 16) & 0xFF, (int(mode) >> 24) & 0xFF
    return f"long DO_SET_MODE {mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED} {main} {sub}"


def test_mavproxy_fence_arm_takeoff_land(tmp_path):
    cfg = loopback_config(speed=SPEED)
    with Bridge(cfg) as bridge:
        ap = bridge.autopilots[0]
        mp = MAVProxy(cfg.gcs_port, tmp_path)
        try:
            mp.expect(r"Detected vehicle 1:1", 60.0)
            mp.expect(r"Mode LOITER")  # PX4's HOLD is AUTO.LOITER, which MAVProxy names LOITER
            mp.send("set param_ftp 0")  # the bridge has no MAVLink FTP: fetch parameters with PARAM_REQUEST_LIST

            # the mission's fence: one inclusion polygon of 4 vertices, as MAVProxy downloads it
            mp.send("fence list")
            mp.expect(r"Requesting 4 fence items")
            vertex = r"^(\d+) (\d+) (-?\d+\.\d+) (-?\d+\.\d+) \S+ p1=(\S+)"
            got = [mp.expect(vertex) for _ in range(4)]
            for m, item in zip(got, ap.geofence.items):
                assert int(m.group(1)) == mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION == item.command
                assert int(m.group(2)) == item.frame
                assert float(m.group(5)) == 4.0
                assert abs(float(m.group(3)) - item.x * 1e-7) < 1e-7
                assert abs(float(m.group(4)) - item.y * 1e-7) < 1e-7
            lats = {round(float(m.group(3)), 7) for m in got}
            lons = {round(float(m.group(4)), 7) for m in got}
            assert len(lats) == 2 and len(lons) == 2, "the mission's fence box has two latitudes and two longitudes"

            # arm, then take off at once (PX4 disarms an armed vehicle that does not take off)
            mp.send("arm throttle")
            mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
            mp.expect(r"^ARMED")
            assert ap.armed
            mp.send(f"takeoff {TAKEOFF_ALT_M:g}")
            mp.expect(r"NAV_TAKEOFF: ACCEPTED")
            # take-off reached: PX4 goes to HOLD (MAVProxy announces a mode at most every 2 wall seconds,
            # so the modes are read from the bridge and from the HEARTBEAT MAVProxy holds)
            wait_until(lambda: ap.mode == FlightMode.HOLD and ap.landed == LandedState.IN_AIR, 30.0, "take-off")
            assert ap.armed and not ap.crashed
            assert abs(-ap.pos[2] - TAKEOFF_ALT_M) < 0.3, ap.pos
            time.sleep(2.0 / SPEED)  # a heartbeat or two
            mp.send("status HEARTBEAT")
            m = mp.expect(r"HEARTBEAT \{.*base_mode : (\d+), custom_mode : (\d+)")
            assert int(m.group(2)) == FlightMode.HOLD and int(m.group(1)) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

            # MAVProxy's view of the altitude agrees with the bridge's
            mp.send("status GLOBAL_POSITION_INT")
            m = mp.expect(r"GLOBAL_POSITION_INT \{.*relative_alt : (-?\d+)")
            assert abs(int(m.group(1)) / 1000.0 - TAKEOFF_ALT_M) < 0.3

            # parameters came over PARAM_REQUEST_LIST; a set is answered with the new value
            mp.expect(r"Received \d+ parameters", 30.0, past=True)
            mp.send("param set MPC_LAND_SPEED 1.5")
            wait_until(lambda: ap.params["MPC_LAND_SPEED"] == 1.5, 10.0, "PARAM_SET")
            time.sleep(0.5)  # the PARAM_VALUE answer reaches MAVProxy
            mp.send("param show MPC_LAND_SPEED")
            mp.expect(r"MPC_LAND_SPEED\s+1\.5")

            # land through DO_SET_MODE (AUTO.LAND); the vehicle touches down and disarms itself
            assert ((int(FlightMode.LAND) >> 24) & 0xFF == AutoSubMode.LAND
                    and (int(FlightMode.LAND) >> 16) & 0xFF == MainMode.AUTO)
            mp.send(do_set_mode(FlightMode.LAND))
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            assert ap.mode == FlightMode.LAND
            mp.expect(r"^DISARMED", 40.0)
            assert not ap.armed and not ap.crashed and ap.landed == LandedState.ON_GROUND
            assert math.isclose(ap.pos[2], 0.0, abs_tol=1e-6)
        finally:
            mp.close()
    gcs = bridge.stats()["links"][0]["gcs"]
    assert gcs["bad_frames"] == 0 and gcs["messages"] > 0
