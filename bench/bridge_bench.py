"""Bridge benchmark: how fast the bridge runs, how many vehicles it serves in real time, setpoint latency.

What it measures (the bridge always runs in its own process, started from this file's ``_serve`` mode
with the given BridgeConfig; this process is the client, as a companion computer would be):

0. Baselines, in this process, with no client: the cost of one tick of one hovering vehicle split into
   physics only (``Bridge._physics``: the numba velocity loop and collision checks) and the full tick
   (autopilot logic, physics, telemetry encoded and sent, the depth camera every 5th tick), as ticks/s
   and the real-time factor each would allow (50 ticks per sim second); and a bare pymavlink
   encode+decode loop of GLOBAL_POSITION_INT (messages/s), the unit cost of every telemetry message.
1. ``max_realtime_factor``: one vehicle at ``speed=inf`` (the physics step is unchanged: 20 ms of sim
   time per tick, only the sleeping goes). The client puts it in OFFBOARD, arms it, and then answers
   every depth frame with a SET_POSITION_TARGET_LOCAL_NED (hover at 5 m, stamped with the frame's time;
   another if 200 sim ms pass without one), while it reads all offboard and GCS telemetry (pymavlink
   parse) and assembles the frames. The factor is sim time (ATTITUDE.time_boot_ms) over wall time in
   a window after take-off; it is also reported whether the vehicle stayed in OFFBOARD.
2. ``vehicles_at_1x``: N vehicles at speed 1.0, each armed and hovering in OFFBOARD (setpoints at 20 Hz
   wall from the client). In a window of W wall seconds every vehicle's streams must be on time:
   GLOBAL_POSITION_INT at 50 Hz (offboard link) and 5 Hz (GCS link), HEARTBEAT at 1 Hz on both (mean
   interval), depth frames at 10 Hz, each within 10 %; sim time within 2 % of wall time; and the bridge
   reports no overruns. N goes 10, 16, 24, 32, 48, 64 while it passes (down 8, 6, 4, 2, 1 if 10 fails).
   The bridge process's CPU use is reported for each N.
3. ``setpoint_latency_ms``: at 1x, one vehicle hovering in OFFBOARD; the client sends a setpoint every
   20 ms (a distinct z, 0.1 mm apart, marks each) and times the arrival of the POSITION_TARGET_LOCAL_NED
   that echoes it (the bridge echoes an accepted setpoint at once, on the link it came on). Baseline:
   the same client against a bare pymavlink echo process (receive, decode, encode, send back), so the
   ratio is the bridge's own share.

Timings are wall-clock on a shared machine (``other processes`` is printed; a busy machine lowers the
speed figures and raises latency). With one bridge core's worth of CPU the factor is what
``realtime_factor_per_bridge_core`` says. The bridge process times its own ticks (wall and thread CPU
per tick of ``tick``, ``_physics``, ``_camera`` and ``_poll``); ``--profile`` also samples it with
py-spy during the speed=inf window. Where the wall time of ``_physics``/``_camera`` is far above
their CPU time, numba's default ("workqueue") threading layer is handing each parallel kernel to a
worker thread even with one thread set, and on a busy machine every hand-off waits for a core: compare
``NUMBA_THREADING_LAYER=omp python bench/bridge_bench.py`` (OpenMP runs a one-thread region inline).

Run:  python bench/bridge_bench.py           (about 100 s on 2 cores)
      python bench/bridge_bench.py --quick   (shorter windows, fewer N)
      python bench/bridge_bench.py --profile --skip vehicles,latency
The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from machine import LoadMeter  # bench/machine.py, next to this script
from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge import Bridge, BridgeConfig
from sitl_bridge.camera_stream import FrameAssembler
from sitl_bridge.ports import free_port_blocks
from sitl_bridge.px4 import VELOCITY_XY_Z_YAW_RATE_MASK, FlightMode

REPO_ROOT = Path(__file__).resolve().parent.parent

M = mavlink
CLIENT_SYSID = 245
HOVER_Z = -5.0
TICK_HZ = 50.0
KEEPALIVE_SIM_MS = 200
"""A companion answering frames also sends a setpoint when 200 sim ms passed without one (offboard loss is 1 s)."""


def config_for(vehicles: int = 1, **kw) -> BridgeConfig:
    n = vehicles
    off, off_bind, gcs, gcs_bind, cam = free_port_blocks(5, n)  # vehicle i at base + i, no overlaps
    return BridgeConfig(vehicles=n, offboard_port=off, offboard_bind_port=off_bind, gcs_port=gcs,
                        gcs_bind_port=gcs_bind, camera_port=cam, **kw)


# ------------------------------------------------------------------ the bridge process
def _serve(config_json: str) -> int:
    """Run a bridge until stdin closes; print READY, then its stats as JSON."""
    d = json.loads(config_json)
    d["speed"] = math.inf if d["speed"] == "inf" else d["speed"]
    bridge = Bridge(BridgeConfig(**d))
    timing = {name: [0.0, 0.0, 0] for name in ("tick", "_physics", "_camera", "_poll")}  # wall, thread cpu, calls

    def timed(name):
        fn = getattr(bridge, name)

        def wrapper(*args, **kwargs):
            w, c = time.perf_counter(), time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                t = timing[name]
                t[0] += time.perf_counter() - w
                t[1] += time.thread_time() - c
                t[2] += 1
        setattr(bridge, name, wrapper)

    for name in timing:
        timed(name)
    signal.signal(signal.SIGTERM, lambda *_: bridge.request_stop())
    bridge.start()
    print("READY", flush=True)
    sys.stdin.read()
    stats = bridge.stats()
    bridge.stop()
    ticks = max(timing["tick"][2], 1)
    stats["per_tick_us"] = {name: {"wall": round(1e6 * t[0] / ticks, 1), "cpu": round(1e6 * t[1] / ticks, 1)}
                            for name, t in timing.items()}
    print(json.dumps({k: v for k, v in stats.items() if k != "links"}
                     | {"links": stats["links"][:2]}), flush=True)
    return 0


def _echo(port: int, reply_port: int) -> int:
    """The latency baseline: a bare pymavlink echo of SET_POSITION_TARGET_LOCAL_NED."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = M.MAVLink(None, srcSystem=1, srcComponent=1)
    rx.robust_parsing = True
    print("READY", flush=True)
    t0 = time.perf_counter()
    while True:
        r, _, _ = select.select([sock, sys.stdin], [], [], 1.0)
        if sys.stdin in r:
            return 0
        if sock not in r:
            continue
        data, addr = sock.recvfrom(65535)
        for m in rx.parse_buffer(data) or []:
            if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                out = mav.position_target_local_ned_encode(int((time.perf_counter() - t0) * 1e3), m.coordinate_frame,
                                                          m.type_mask, m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy,
                                                          m.afz, m.yaw, m.yaw_rate)
                sock.sendto(out.pack(mav), ("127.0.0.1", reply_port))


class BridgeProcess:
    def __init__(self, config: BridgeConfig):
        self.config = config
        d = asdict(config)
        d["speed"] = "inf" if math.isinf(config.speed) else config.speed
        self.proc = subprocess.Popen([sys.executable, __file__, "_serve", json.dumps(d)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, cwd=REPO_ROOT)
        line = self.proc.stdout.readline()
        if line.strip() != "READY":
            self.proc.kill()
            raise RuntimeError(f"the bridge process did not start: {line!r}")
        self.cpu0 = self.cpu_s()
        self.wall0 = time.perf_counter()

    def cpu_s(self) -> float:
        try:
            with open(f"/proc/{self.proc.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            return math.nan

    def mark(self) -> None:
        self.cpu0, self.wall0 = self.cpu_s(), time.perf_counter()

    def cpu_fraction(self) -> float:
        return (self.cpu_s() - self.cpu0) / (time.perf_counter() - self.wall0)

    def stop(self) -> dict:
        try:
            out, _ = self.proc.communicate("", timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return {}
        lines = [line for line in out.splitlines() if line.startswith("{")]
        return json.loads(lines[-1]) if lines else {}


# ------------------------------------------------------------------ the client
class Endpoint:
    """One MAVLink link of one vehicle, client side: listens where the bridge sends, answers to its port."""

    def __init__(self, port: int, remote_port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.remote = ("127.0.0.1", remote_port)
        self.mav = M.MAVLink(None, srcSystem=CLIENT_SYSID, srcComponent=190)
        self.rx = M.MAVLink(None, srcSystem=CLIENT_SYSID, srcComponent=190)
        self.rx.robust_parsing = True

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.remote)

    def receive(self) -> list:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return out
            msgs = self.rx.parse_buffer(data)
            if msgs:
                out.extend(msgs)

    def close(self) -> None:
        self.sock.close()


class Vehicle:
    """The client's view of one vehicle: its two links, its camera socket, what arrived and when."""

    def __init__(self, cfg: BridgeConfig, i: int):
        self.i = i
        self.off = Endpoint(cfg.offboard_port + i, cfg.offboard_bind_port + i)
        self.gcs = Endpoint(cfg.gcs_port + i, cfg.gcs_bind_port + i)
        self.cam = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cam.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.cam.bind(("127.0.0.1", cfg.camera_port + i))
        self.cam.setblocking(False)
        self.frames = FrameAssembler()
        self.sysid = 1 + i
        self.reset_counts()
        self.acks: dict[int, int] = {}
        self.mode = None
        self.armed = False
        self.sim_ms = None
        self.texts: list[str] = []
        self.last_sp = 0.0
        self.last_sp_sim_ms = 0
        self.sp_sent = 0
        self.on_echo = None

    def reset_counts(self) -> None:
        self.counts = {"off_gpi": 0, "gcs_gpi": 0, "frames": 0, "off_msgs": 0, "gcs_msgs": 0}
        self.hb_times = {"off": [], "gcs": []}
        self.sim_samples: list[tuple[float, int]] = []

    def socks(self):
        return (self.off.sock, self.gcs.sock, self.cam)

    def setpoint(self, link: Endpoint | None = None, time_boot_ms: int = 0, z: float = HOVER_Z) -> None:
        ep = link or self.off
        ep.send(ep.mav.set_position_target_local_ned_encode(
            time_boot_ms, self.sysid, 1, M.MAV_FRAME_LOCAL_NED, int(VELOCITY_XY_Z_YAW_RATE_MASK), 0.0, 0.0, z, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        self.sp_sent += 1

    def pump(self, now: float, setpoint_period_s: float, answer_frames: bool = False) -> None:
        """Read everything waiting; answer frames; a setpoint when ``setpoint_period_s`` wall seconds (> 0) or,
        when answering frames, 200 sim ms have passed without one."""
        for name, ep in (("off", self.off), ("gcs", self.gcs)):
            for m in ep.receive():
                if m.get_srcSystem() != self.sysid:
                    continue
                t = m.get_type()
                self.counts[f"{name}_msgs"] += 1
                if t == "GLOBAL_POSITION_INT":
                    self.counts[f"{name}_gpi"] += 1
                elif t == "HEARTBEAT":
                    self.hb_times[name].append(now)
                    self.mode = m.custom_mode
                    self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                elif t == "ATTITUDE" and name == "off":
                    self.sim_ms = m.time_boot_ms
                    self.sim_samples.append((now, m.time_boot_ms))
                elif t == "COMMAND_ACK" and m.target_system == CLIENT_SYSID:
                    self.acks[m.command] = m.result
                elif t == "STATUSTEXT":
                    self.texts.append(m.text)
                elif t == "POSITION_TARGET_LOCAL_NED" and name == "off" and self.on_echo is not None:
                    self.on_echo(m)
        while True:
            try:
                data = self.cam.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            frame = self.frames.feed(data)
            if frame is not None:
                self.counts["frames"] += 1
                if answer_frames:
                    self.setpoint(time_boot_ms=frame.time_boot_us // 1000)
                    self.last_sp, self.last_sp_sim_ms = now, frame.time_boot_us // 1000
        sim_ms = self.sim_ms or 0
        if (setpoint_period_s > 0 and now - self.last_sp >= setpoint_period_s) or \
                (answer_frames and sim_ms - self.last_sp_sim_ms >= KEEPALIVE_SIM_MS):
            self.setpoint(time_boot_ms=sim_ms)
            self.last_sp, self.last_sp_sim_ms = now, sim_ms

    def command(self, cmd: int, *params) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(cmd, None)
        self.gcs.send(self.gcs.mav.command_long_encode(self.sysid, 1, cmd, 0, *p))

    def close(self) -> None:
        self.off.close()
        self.gcs.close()
        self.cam.close()


class Client:
    def __init__(self, cfg: BridgeConfig):
        self.vehicles = [Vehicle(cfg, i) for i in range(cfg.vehicles)]
        self.socks = [s for v in self.vehicles for s in v.socks()]

    def run_for(self, seconds: float, setpoint_period_s: float, answer_frames: bool = False, until=None,
                select_s: float = 0.002) -> bool:
        end = time.perf_counter() + seconds
        while True:
            now = time.perf_counter()
            if now >= end:
                return False
            if until is not None and until():
                return True
            select.select(self.socks, [], [], select_s)
            now = time.perf_counter()
            for v in self.vehicles:
                v.pump(now, setpoint_period_s, answer_frames)

    def take_off_offboard(self, setpoint_period_s: float, timeout_s: float = 30.0) -> None:
        """Setpoints flowing, OFFBOARD, arm: every vehicle climbs to the hover altitude."""
        vs = self.vehicles
        if not self.run_for(timeout_s, setpoint_period_s, until=lambda: all(v.sim_ms is not None for v in vs)):
            raise RuntimeError("no telemetry from the bridge")
        self.run_for(0.05, setpoint_period_s)
        off = int(FlightMode.OFFBOARD)
        for cmd, params in ((M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (off >> 16) & 0xFF, 0)),
                            (M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))):
            for v in vs:
                v.command(cmd, *params)
            if not self.run_for(timeout_s, setpoint_period_s, until=lambda cmd=cmd: all(cmd in v.acks for v in vs)):
                raise RuntimeError(f"no COMMAND_ACK to {cmd}")
            bad = [(v.i, v.acks[cmd]) for v in vs if v.acks[cmd] != M.MAV_RESULT_ACCEPTED]
            if bad:
                raise RuntimeError(f"command {cmd} refused: {bad}; texts {vs[0].texts[-5:]}")

    def close(self) -> None:
        for v in self.vehicles:
            v.close()


# ------------------------------------------------------------------ 0. baselines
def baseline_ticks(seconds: float) -> dict:
    cfg = config_for(speed=math.inf)
    bridge = Bridge(cfg)
    try:
        bridge._warm_up()
        ap = bridge.autopilots[0]
        ap.armed, ap.mode, ap.takeoff_z = True, int(FlightMode.TAKEOFF), HOVER_Z
        for _ in range(400):  # climb to the hover (take-off, then HOLD)
            bridge.tick()
        assert ap.mode == FlightMode.HOLD and abs(ap.pos[2] - HOVER_Z) < 0.2, (ap.mode, ap.pos)

        def rate(fn) -> float:
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                for _ in range(50):
                    fn()
                n += 50
            return n / (time.perf_counter() - t0)

        controls = [a.control(bridge.now_us) for a in bridge.autopilots]
        active = np.array([c.active for c in controls])
        physics = rate(lambda: bridge._physics(controls, active))
        full = rate(bridge.tick)
        camera = rate(bridge._camera) if seconds > 0 else 0.0
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        rx = M.MAVLink(None, srcSystem=2, srcComponent=1)

        def codec():
            data = mav.global_position_int_encode(1000, 412757012, 19870971, 5000, 5000, 1, 2, 3, 4500).pack(mav)
            rx.parse_buffer(data)

        mavlink_rate = rate(codec)
        assert ap.armed and not ap.crashed
    finally:
        bridge.close()
    return {"physics_ticks_per_s": round(physics), "full_ticks_per_s": round(full),
            "camera_frames_per_s": round(camera), "pymavlink_codec_msgs_per_s": round(mavlink_rate),
            "physics_only_realtime_factor": round(physics / TICK_HZ, 1),
            "full_tick_realtime_factor": round(full / TICK_HZ, 1)}


# ------------------------------------------------------------------ 1. max real-time factor
def py_spy_top(raw_path: str, top: int = 12) -> list[tuple[str, float]]:
    """py-spy's raw (collapsed) stacks -> the functions where the samples were (self time), as fractions."""
    own: dict[str, int] = {}
    total = 0
    with open(raw_path) as f:
        for line in f:
            stack, _, count = line.rstrip().rpartition(" ")
            if not stack or not count.isdigit():
                continue
            n = int(count)
            total += n
            leaf = stack.split(";")[-1]
            name = leaf.split(" (")[0]
            where = leaf[leaf.find("(") + 1:leaf.rfind(")")].split(":")[0] if "(" in leaf else ""
            key = f"{name} ({'/'.join(Path(where).parts[-2:])})"
            own[key] = own.get(key, 0) + n
    return [(k, round(v / total, 3)) for k, v in sorted(own.items(), key=lambda kv: -kv[1])[:top]] if total else []


def max_realtime_factor(window_s: float, profile: bool = False) -> dict:
    cfg = config_for(speed=math.inf)
    bp = BridgeProcess(cfg)
    client = Client(cfg)
    v = client.vehicles[0]
    spy = None
    raw = f"/tmp/bridge_bench_pyspy_{os.getpid()}.txt"
    try:
        client.take_off_offboard(setpoint_period_s=0.002)
        client.run_for(0.5, 0.0, answer_frames=True)  # climbing
        if profile:
            exe = Path(sys.executable).with_name("py-spy")
            spy = subprocess.Popen([str(exe if exe.exists() else "py-spy"), "record", "-r", "250", "-d",
                                    str(int(window_s)), "-f", "raw", "-o", raw, "-p", str(bp.proc.pid)],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        v.reset_counts()
        sp0 = v.sp_sent
        bp.mark()
        client.run_for(window_s, 0.0, answer_frames=True, select_s=0.001)
        cpu = bp.cpu_fraction()
        s = v.sim_samples
        wall = s[-1][0] - s[0][0]
        sim = (s[-1][1] - s[0][1]) / 1000.0
        rtf = sim / wall
        result = {"realtime_factor": round(rtf, 1), "window_wall_s": round(wall, 2), "window_sim_s": round(sim, 1),
                  "offboard_msgs_per_wall_s": round(v.counts["off_msgs"] / wall),
                  "gcs_msgs_per_wall_s": round(v.counts["gcs_msgs"] / wall),
                  "frames_per_wall_s": round(v.counts["frames"] / wall),
                  "frames_per_sim_s": round(v.counts["frames"] / sim, 2),
                  "setpoints_per_wall_s": round((v.sp_sent - sp0) / wall),
                  "stayed_offboard": v.mode == FlightMode.OFFBOARD and v.armed,
                  "failsafe_texts": [t for t in v.texts if "ailsafe" in t],
                  "bridge_cpu_fraction": round(cpu, 2),
                  "realtime_factor_per_bridge_core": round(rtf / cpu, 1) if cpu > 0 else None}
    finally:
        client.close()
        if spy is not None:
            try:
                spy.wait(window_s + 20)
            except subprocess.TimeoutExpired:
                spy.kill()
        stats = bp.stop()
    result["bridge_ticks"] = stats.get("ticks")
    result["bridge_per_tick_us"] = stats.get("per_tick_us")  # over the whole run, setup included
    if spy is not None and os.path.exists(raw):
        result["py_spy_self_time"] = py_spy_top(raw)
        os.remove(raw)
    return result


# ------------------------------------------------------------------ 2. vehicles at 1x
NOMINAL = {"off_gpi": 50.0, "gcs_gpi": 5.0, "frames": 10.0}


def vehicles_trial(n: int, window_s: float) -> dict:
    cfg = config_for(vehicles=n, speed=1.0)
    bp = BridgeProcess(cfg)
    client = Client(cfg)
    failures = []
    try:
        client.take_off_offboard(setpoint_period_s=0.05)
        client.run_for(3.0, 0.05)  # climb to the hover
        for v in client.vehicles:
            v.reset_counts()
        bp.mark()
        t0 = time.perf_counter()
        client.run_for(window_s, 0.05, select_s=0.005)
        wall = time.perf_counter() - t0
        cpu = bp.cpu_fraction()
        worst = {}
        for v in client.vehicles:
            for key, hz in NOMINAL.items():
                rate = v.counts[key] / wall
                err = rate / hz - 1.0
                worst[key] = max(worst.get(key, 0.0), abs(err))
                if abs(err) > 0.10:
                    failures.append(f"vehicle {v.i} {key} {rate:.1f}/s vs {hz:g}")
            for link, times in v.hb_times.items():
                if len(times) < 3:
                    failures.append(f"vehicle {v.i} {link} heartbeats: {len(times)}")
                    continue
                mean = (times[-1] - times[0]) / (len(times) - 1)
                worst[f"{link}_hb"] = max(worst.get(f"{link}_hb", 0.0), abs(mean - 1.0))
                if abs(mean - 1.0) > 0.10:
                    failures.append(f"vehicle {v.i} {link} heartbeat interval {mean:.3f} s")
            s = v.sim_samples
            if len(s) >= 2:
                ratio = (s[-1][1] - s[0][1]) / 1000.0 / (s[-1][0] - s[0][0])
                worst["sim_over_wall"] = max(worst.get("sim_over_wall", 0.0), abs(ratio - 1.0))
                if abs(ratio - 1.0) > 0.02:
                    failures.append(f"vehicle {v.i} sim/wall {ratio:.3f}")
            if not (v.armed and v.mode == FlightMode.OFFBOARD):
                failures.append(f"vehicle {v.i} not armed in OFFBOARD (mode {v.mode}, texts {v.texts[-3:]})")
    except RuntimeError as e:
        failures.append(str(e))
        worst, cpu = {}, math.nan
    finally:
        client.close()
        stats = bp.stop()
    overruns = stats.get("overruns")
    if overruns:
        failures.append(f"{overruns} overruns")
    return {"vehicles": n, "ok": not failures, "failures": failures[:6], "overruns": overruns,
            "bridge_cpu_fraction": round(cpu, 2),
            "worst_rate_error_pct": {k: round(100 * x, 1) for k, x in worst.items()}}


def vehicles_at_1x(window_s: float, up=(10, 16, 24, 32, 48, 64), down=(8, 6, 4, 2, 1)) -> tuple[int, list]:
    trials = []
    best = 0
    for n in up:
        t = vehicles_trial(n, window_s)
        trials.append(t)
        print(f"  {n:3d} vehicles at 1x: {'ok' if t['ok'] else 'FAIL'}; "
              f"bridge CPU {t['bridge_cpu_fraction']:.2f} core; "
              f"worst rate errors % {t['worst_rate_error_pct']}" + ("" if t["ok"] else f"; {t['failures']}"),
              flush=True)
        if not t["ok"]:
            break
        best = n
    if best == 0:
        for n in down:
            t = vehicles_trial(n, window_s)
            trials.append(t)
            print(f"  {n:3d} vehicles at 1x: {'ok' if t['ok'] else 'FAIL'}", flush=True)
            if t["ok"]:
                best = n
                break
    return best, trials


# ------------------------------------------------------------------ 3. setpoint latency
def _latency(client: Client, samples: int, period_s: float) -> list[float]:
    v = client.vehicles[0]
    lat: list[float] = []
    pending: dict[float, float] = {}  # float32 z -> send time

    def on_echo(m):
        t = pending.pop(float(np.float32(m.z)), None)
        if t is not None:
            lat.append((time.perf_counter() - t) * 1e3)

    v.on_echo = on_echo
    k = 0
    next_t = time.perf_counter()
    while len(lat) < samples and k < samples * 2:
        now = time.perf_counter()
        if now >= next_t:
            z = HOVER_Z - (k % 100) * 1e-4
            pending.clear()
            pending[float(np.float32(z))] = time.perf_counter()
            v.setpoint(z=z, time_boot_ms=v.sim_ms or 0)
            v.last_sp = now
            k += 1
            next_t += period_s
        select.select(client.socks, [], [], max(0.0, min(0.005, next_t - time.perf_counter())))
        v.pump(time.perf_counter(), 0.0)
    v.on_echo = None
    return lat


def percentiles(lat: list[float]) -> dict:
    q = np.percentile(lat, [50, 90, 99]) if lat else [math.nan] * 3
    return {"p50": round(float(q[0]), 3), "p90": round(float(q[1]), 3), "p99": round(float(q[2]), 3),
            "max": round(max(lat), 3) if lat else math.nan, "n": len(lat)}


def setpoint_latency(samples: int) -> dict:
    cfg = config_for(speed=1.0)
    bp = BridgeProcess(cfg)
    client = Client(cfg)
    try:
        client.take_off_offboard(setpoint_period_s=0.05)
        client.run_for(3.0, 0.05)
        bridge = percentiles(_latency(client, samples, 0.02))
    finally:
        client.close()
        bp.stop()
    # baseline: the same client against a bare pymavlink echo
    cfg = config_for(speed=1.0)
    echo = subprocess.Popen([sys.executable, __file__, "_echo", str(cfg.offboard_bind_port), str(cfg.offboard_port)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO_ROOT)
    try:
        assert echo.stdout.readline().strip() == "READY"
        client = Client(cfg)
        try:
            base = percentiles(_latency(client, samples, 0.02))
        finally:
            client.close()
    finally:
        echo.communicate("", timeout=10)
    return {"bridge": bridge, "bare_pymavlink_echo": base}


# ------------------------------------------------------------------ main
def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if argv and argv[0] == "_serve":
        return _serve(argv[1])
    if argv and argv[0] == "_echo":
        return _echo(int(argv[1]), int(argv[2]))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter windows and fewer N")
    ap.add_argument("--profile", action="store_true", help="py-spy the bridge process during the speed=inf window")
    ap.add_argument("--skip", default="", help="comma list of sections to skip: baseline,rtf,vehicles,latency")
    args = ap.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    meter = LoadMeter()
    quick = args.quick
    result: dict = {}
    if "baseline" not in skip:
        b = baseline_ticks(0.5 if quick else 2.0)
        result["baseline"] = b
        print(f"baseline       one hovering vehicle, in process, no client: physics only {b['physics_ticks_per_s']} "
              f"ticks/s ({b['physics_only_realtime_factor']}x real time), full tick {b['full_ticks_per_s']} ticks/s "
              f"({b['full_tick_realtime_factor']}x); depth frames {b['camera_frames_per_s']}/s; pymavlink "
              f"encode+decode {b['pymavlink_codec_msgs_per_s']} GLOBAL_POSITION_INT/s", flush=True)
    if "rtf" not in skip:
        r = max_realtime_factor(3.0 if quick else 8.0, args.profile)
        result["max_realtime"] = r
        ratio = ""
        if "baseline" in result:
            ratio = (f"; {r['realtime_factor'] / result['baseline']['full_tick_realtime_factor']:.2f} of the no-client "
                     f"full tick, {r['realtime_factor'] / result['baseline']['physics_only_realtime_factor']:.2f} of "
                     f"physics only")
        print(f"max rtf        speed=inf with a client in OFFBOARD: {r['realtime_factor']}x real time over "
              f"{r['window_wall_s']} wall s{ratio}; client read {r['offboard_msgs_per_wall_s']} offboard + "
              f"{r['gcs_msgs_per_wall_s']} GCS msgs/s and {r['frames_per_wall_s']} frames/s "
              f"({r['frames_per_sim_s']} per sim s), sent {r['setpoints_per_wall_s']} setpoints/s; stayed in OFFBOARD "
              f"{r['stayed_offboard']}; bridge CPU {r['bridge_cpu_fraction']} core "
              f"({r['realtime_factor_per_bridge_core']}x real time per bridge core)", flush=True)
        print("  bridge per tick (whole run, wall/thread-CPU us): "
              + ", ".join(f"{k} {v['wall']}/{v['cpu']}" for k, v in (r.get("bridge_per_tick_us") or {}).items()))
        for name, frac in r.get("py_spy_self_time", []):
            print(f"  py-spy self  {100 * frac:5.1f} %  {name}")
    if "vehicles" not in skip:
        print("vehicles       N vehicles at 1x, every stream within 10 % of its rate, no overruns:", flush=True)
        best, trials = vehicles_at_1x(3.0 if quick else 6.0, up=(10, 16, 32) if quick else (10, 16, 24, 32, 48, 64))
        result["vehicles_trials"] = trials
        result["vehicles_at_1x_best"] = best
        print(f"vehicles       largest N passing: {best}", flush=True)
    if "latency" not in skip:
        lat = setpoint_latency(150 if quick else 400)
        result["latency"] = lat
        b, e = lat["bridge"], lat["bare_pymavlink_echo"]
        print(f"latency        setpoint -> echo at 1x: p50 {b['p50']} ms, p90 {b['p90']} ms, p99 {b['p99']} ms, "
              f"max {b['max']} ms (n {b['n']}); bare pymavlink echo p50 {e['p50']} ms, p90 {e['p90']} ms "
              f"(bridge/echo p50 {b['p50'] / e['p50']:.2f}x)", flush=True)
    meter.report(result)
    summary = {
        "max_realtime_factor": result.get("max_realtime", {}).get("realtime_factor"),
        "vehicles_at_1x": result.get("vehicles_at_1x_best"),
        "setpoint_latency_ms_p50": result.get("latency", {}).get("bridge", {}).get("p50"),
        "setpoint_latency_ms_p90": result.get("latency", {}).get("bridge", {}).get("p90"),
        "baseline_full_tick_realtime_factor": result.get("baseline", {}).get("full_tick_realtime_factor"),
        "baseline_physics_only_realtime_factor": result.get("baseline", {}).get("physics_only_realtime_factor"),
        "baseline_echo_latency_ms_p50": result.get("latency", {}).get("bare_pymavlink_echo", {}).get("p50"),
        "other_processes_cores": result.get("other_processes_cores"),
        "details": result,
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
