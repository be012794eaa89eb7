"""MAVSDK-Python's official examples, unchanged, against ``sitl_bridge serve``: which pass, which fail, and why.

The examples are not ours and are not copied here: point ``--examples`` at the ``examples/`` folder of a
MAVSDK-Python checkout (``git clone https://github.com/mavlink/MAVSDK-Python``) and ``--python`` at an
interpreter that has the gRPC API with its ``mavsdk_server`` (``python -m venv v && v/bin/pip install
mavsdk==3.15.3``: the 4.x binding on this project's path is the native one, which has no server). Each
example runs as a user runs it -- ``python example.py`` in the examples folder, connecting to
``udpin://0.0.0.0:14540`` -- against a fresh bridge on PX4 SITL's default ports and home (the examples'
missions and orbits are written in coordinates around it), over an open field, at real-time speed. An
example passes when it exits 0 within ``--timeout``; those that never end by themselves (``ENDLESS``:
goto's and manual control's loops, highres_imu's printing, wait for Ctrl-C) run ``--endless`` seconds,
get SIGINT, and pass if no exception was raised. A ground station on UDP 14550 (pymavlink) watches the
vehicle meanwhile: the
record has its last position, mode and armed state beside the example's last lines and the bridge's
status texts. ``--only mission,geofence`` runs some. Writes ``--out`` (JSON) and prints a
table; it takes about a minute per example.

    python bench/mavsdk_examples.py --examples ~/MAVSDK-Python/examples --python ~/mavsdk3/bin/python
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from machine import LoadMeter  # bench/machine.py, next to this script

from sitl_bridge.testing.process import ServeProcess

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ("takeoff_and_land", "telemetry_takeoff_and_land", "goto", "offboard_velocity_ned",
            "offboard_velocity_body", "offboard_position_ned", "offboard_position_velocity_ned", "all_params",
            "firmware_version", "mission", "mission_raw", "mission_import", "geofence", "calibration",
            "manual_control", "offboard_attitude", "do_orbit", "highres_imu", "logfile_download",
            "follow_me_example", "failure_injection", "gripper")
"""The examples the issue lists (mission to failure injection) and those that applied to a multicopter before;
logfile_download after flights (it downloads their logs)."""
EXAMPLE_ARGS = {"gripper": ("--param", "PD_GRIPPER_EN=1")}
"""``serve`` flags an example needs (the gripper example a vehicle with a gripper, as PX4 with PD_GRIPPER_EN 1)."""
ENDLESS = ("goto", "manual_control", "highres_imu")
"""Examples that loop until Ctrl-C (goto and manual control at their end, highres_imu printing the IMU)."""
PX4_SITL_HOME = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0}
"""PX4 SITL's default home (PX4_HOME_LAT/LON/ALT): the examples' coordinates are written around it."""
OPEN_FIELD_MISSION = """\
name: open-field
world: {world}
home: {{lat_deg: {lat_deg}, lon_deg: {lon_deg}, alt_m: {alt_m}}}
destination: {{north_m: 50.0, east_m: 0.0}}
geofence: {{north_min_m: -1000.0, north_max_m: 1000.0, east_min_m: -1000.0, east_max_m: 1000.0, alt_min_m: 0.5,
           alt_max_m: 120.0}}
"""


class GroundStation:
    """pymavlink on the ground-station port: the vehicle's last position, mode and armed state."""

    def __init__(self, port: int = 14550):
        from pymavlink import mavutil
        self.mavutil = mavutil
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
        self.last: dict = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"], blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() == "GLOBAL_POSITION_INT":
                self.last.update(lat_deg=msg.lat * 1e-7, lon_deg=msg.lon * 1e-7,
                                 rel_alt_m=round(msg.relative_alt * 1e-3, 2))
            elif msg.autopilot == self.mavutil.mavlink.MAV_AUTOPILOT_PX4:
                self.last.update(mode=self.mavutil.mode_string_v10(msg),
                                 armed=bool(msg.base_mode & self.mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED))

    def close(self) -> dict:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()
        return dict(self.last)


def raised_before_ctrl_c(out: str) -> str | None:
    """The exception an example's output reports, other than the KeyboardInterrupt (and the asyncio
    cancellation it causes) of the Ctrl-C that ended it; None if there is none."""
    import re
    names = re.findall(r"^([A-Za-z_][\w.]*(?:Error|Exception|Exit))\b", out, flags=re.MULTILINE)
    others = [n for n in names if n.split(".")[-1] not in ("KeyboardInterrupt", "CancelledError")]
    return others[0] if others else None


def run_example(name: str, examples: Path, python: str, mission: Path, timeout_s: float, endless_s: float,
                log_dir: Path) -> dict:
    """One example against a fresh bridge keeping its flight logs in ``log_dir`` (one folder for the run, as PX4
    SITL's log folder outlives a restart): its outcome, wall time, last lines, the vehicle at the end and the
    bridge's texts."""
    serve = ServeProcess("--mission", str(mission), "--no-noise", "--log-dir", str(log_dir),
                         *EXAMPLE_ARGS.get(name, ()))
    gcs = None
    try:
        if not serve.ready.wait(60.0):
            return {"example": name, "outcome": "no bridge", "bridge": serve.lines[-20:]}
        gcs = GroundStation()
        t0 = time.perf_counter()
        # its own process group: the mavsdk_server it starts must go with it (a server left behind holds
        # UDP 14540 and gRPC 50051, and the next example cannot bind)
        proc = subprocess.Popen([python, f"{name}.py"], cwd=examples, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, start_new_session=True)
        try:
            out, _ = proc.communicate(timeout=endless_s if name in ENDLESS else timeout_s)
            outcome = "pass" if proc.returncode == 0 else f"fail (exit {proc.returncode})"
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGINT)  # as a user ends it at the terminal
            try:
                out, _ = proc.communicate(timeout=10.0)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                out, _ = proc.communicate()
            if name in ENDLESS:
                raised = raised_before_ctrl_c(out)
                outcome = (f"fail (raised {raised} within {endless_s:g} s)" if raised
                           else f"pass (ran {endless_s:g} s, Ctrl-C)")
            else:
                outcome = f"timeout ({timeout_s:g} s)"
        wall_s = time.perf_counter() - t0
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever of the example is left (its mavsdk_server)
        except ProcessLookupError:
            pass
        if "Bind error" in out:
            outcome = "not run (UDP 14540 or gRPC 50051 was taken)"
    finally:
        vehicle = gcs.close() if gcs is not None else {}
        serve.stop()
    lines = [line for line in out.splitlines() if line.strip() and "mavsdk_server" not in line]  # the example's own
    return {"example": name, "outcome": outcome, "wall_s": round(wall_s, 1), "last_lines": lines[-12:],
            "vehicle_at_end": vehicle,
            "bridge": [line for line in serve.lines if not line.startswith("sitl_bridge ready")][-25:]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--examples", type=Path, required=True, help="the examples/ folder of a MAVSDK-Python checkout")
    ap.add_argument("--python", required=True, help="an interpreter with mavsdk 3.x (the gRPC API and mavsdk_server)")
    ap.add_argument("--only", default="", help="comma list of example names (default: all of EXAMPLES)")
    ap.add_argument("--timeout", type=float, default=150.0, help="seconds an example may run (default 150)")
    ap.add_argument("--endless", type=float, default=60.0, help="seconds the ENDLESS examples run (default 60)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench/mavsdk_examples.json"))
    args = ap.parse_args(argv)
    names = [n for n in args.only.split(",") if n] or list(EXAMPLES)
    missing = [n for n in names if not (args.examples / f"{n}.py").exists()]
    if missing:
        print(f"error: {args.examples}: no {', '.join(f'{n}.py' for n in missing)}", file=sys.stderr)
        return 2
    version = subprocess.run([args.python, "-c", "import importlib.metadata as m; print(m.version('mavsdk'))"],
                             capture_output=True, text=True)
    if version.returncode != 0:
        print(f"error: {args.python} has no mavsdk package:\n{version.stderr}", file=sys.stderr)
        return 2
    meter = LoadMeter()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        mission = Path(tmp) / "open_field_mission.yaml"
        mission.write_text(OPEN_FIELD_MISSION.format(world="open", **PX4_SITL_HOME))
        for name in names:
            r = run_example(name, args.examples, args.python, mission, args.timeout, args.endless, Path(tmp) / "logs")
            results.append(r)
            print(f"{name:<32} {r['outcome']:<20} {r.get('wall_s', 0):6.1f} s   "
                  f"{(r.get('last_lines') or [''])[-1][:90]}", flush=True)
    summary = {"mavsdk": version.stdout.strip(), "examples": str(args.examples),
               "passed": sum(r["outcome"].startswith("pass") for r in results), "run": len(results), "results": results}
    meter.report(summary)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1))
    print(f"{summary['passed']} of {summary['run']} examples passed; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
