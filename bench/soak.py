"""Soak the bridge (issue 15, item 6): ten vehicles at 1x for an hour of vehicle time, with agents flying
deliveries one after another, and the figures that show a leak or a drift.

``sitl_bridge serve --vehicles N --speed 1`` runs as a child process, as a user starts it (over an open
field by default: a policy's collision would end a vehicle's soak, since a crashed vehicle cannot fly
again, as PX4 after a flight termination; ``--world neighborhood`` flies the street). In this process
one agent thread per vehicle flies the shipped generalist with ``agent.flight.flight.Flight`` -- the same
``VehicleLink`` and depth stream for the whole soak, as a companion computer holds them -- to D1, D2,
D3, D1, ..., lands there, takes off again and comes home (DO_REPOSITION over the pad, LAND); and one
monitor reads every vehicle's GCS link.

Every ``--sample-s`` (wall) it records the bridge process's resident memory, open file descriptors,
threads and CPU time (from /proc), this process's memory and descriptors, and each vehicle's stream
rates on its GCS link over the last window, measured in vehicle time (the ``time_boot_ms`` of the
window's first and last ATTITUDE). At the end: memory and descriptors at the start (after the first
window) and the end, the growth per hour of vehicle time (a least-squares line through the samples
after the first), the largest drift of any stream rate of any vehicle between the first and last
window, the heartbeat rate, and every delivery's outcome.

    python bench/soak.py                                  (10 vehicles, 3600 s of vehicle time: an hour)
    python bench/soak.py --vehicles 2 --vehicle-s 300 --sample-s 30 --out /tmp/soak.json

Prints a line per sample (rate, ETA) and a summary; the last stdout line is the JSON (``--out``
writes it too, atomically, with every sample and delivery; and after every sample, with ``complete``
false, so a soak cut short leaves its figures).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from collections import Counter

import numpy as np
from machine import LoadMeter  # bench/machine.py, next to this script
from record import write_record

MISSIONS = ("missions/D1.yaml", "missions/D2.yaml", "missions/D3.yaml")
STREAMS = ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYS_STATUS", "GPS_RAW_INT",
           "VFR_HUD", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "ALTITUDE")
"""The GCS link's streams whose rates are compared between the first and the last window."""


def proc_figures(pid: int) -> dict:
    """Resident memory (MB), open descriptors, threads and CPU seconds of process ``pid`` (Linux /proc)."""
    with open(f"/proc/{pid}/status") as f:
        status = dict(line.split(":", 1) for line in f if ":" in line)
    with open(f"/proc/{pid}/stat") as f:
        stat = f.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return {"rss_mb": round(int(status["VmRSS"].split()[0]) / 1024, 1), "fds": len(os.listdir(f"/proc/{pid}/fd")),
            "threads": int(status["Threads"]), "cpu_s": round((int(stat[11]) + int(stat[12])) / ticks, 1)}


class StreamMonitor:
    """Reads vehicle i's GCS link (udpin on ``gcs_port + i``) for every vehicle in one thread; counts each
    message type per window and dates the window by ATTITUDE's ``time_boot_ms``."""

    def __init__(self, host: str, gcs_port: int, vehicles: int):
        from sitl_bridge.mavlink import mavutil

        self.conns = [mavutil.mavlink_connection(f"udpin:{host}:{gcs_port + i}", source_system=250 + (i % 5))
                      for i in range(vehicles)]
        self.lock = threading.Lock()
        self._reset()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _reset(self) -> None:
        n = len(self.conns)
        self.counts = [Counter() for _ in range(n)]
        self.first_ms: list[int | None] = [None] * n
        self.last_ms: list[int | None] = [None] * n

    def _run(self) -> None:
        while not self.stop.is_set():
            idle = True
            for i, c in enumerate(self.conns):
                while (m := c.recv_msg()) is not None:
                    idle = False
                    t = m.get_type()
                    with self.lock:
                        self.counts[i][t] += 1
                        if t == "ATTITUDE":
                            ms = int(m.time_boot_ms)
                            self.first_ms[i] = ms if self.first_ms[i] is None else self.first_ms[i]
                            self.last_ms[i] = ms
            if idle:
                time.sleep(0.005)

    def window(self) -> list[dict]:
        """Each vehicle's stream rates (Hz of vehicle time) since the last call, and the window's vehicle span."""
        with self.lock:
            counts, first, last = self.counts, self.first_ms, self.last_ms
            self._reset()
        out = []
        for c, a, b in zip(counts, first, last):
            span_s = (b - a) / 1e3 if a is not None and b is not None and b > a else None
            out.append({"span_s": span_s, "vehicle_s": None if b is None else round(b / 1e3, 1),
                        "hz": {k: round(c[k] / span_s, 3) for k in STREAMS} if span_s else {}})
        return out

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        for c in self.conns:
            c.close()


def deliveries(i: int, off_port: int, cam_port: int, host: str, net, meta, until, rows: list, lock) -> None:
    """Vehicle ``i``'s agent: deliveries to D1, D2, D3, ... (landing there), home again after each, until
    ``until()``; one row per delivery into ``rows``."""
    from pymavlink.dialects.v20 import common as M

    from agent.flight.config import FlyConfig
    from agent.flight.flight import Flight
    from agent.vehicle_link import CommandRefused, DepthCamera, LinkError, VehicleLink
    from sim.mission_loader import resolve_mission
    from sitl_bridge.px4 import FlightMode

    missions = [resolve_mission(m) for m in MISSIONS]
    link = VehicleLink(f"udpin://{host}:{off_port + i}")
    cam = DepthCamera(f"udp://{host}:{cam_port + i}")
    k = 0
    try:
        while not until():
            m = missions[(i + k) % len(missions)]
            wall0 = time.monotonic()
            result = Flight(m, net, meta, link, cam, FlyConfig(), log=lambda text: None).run()
            row = {"vehicle": i, "delivery": k, "mission": m.name, "outcome": result.outcome, "reason": result.reason,
                   "steps": result.steps, "flight_time_s": round(result.flight_time_s, 1),
                   "landed": result.landed, "resends": result.resends}
            try:  # home again from the ground at the destination (RTL would return to where it armed: PX4
                # sets home at arming): arm, take off, reposition over the pad, land, disarm
                tel = link.telemetry
                if not tel.armed:
                    link.set_mode(FlightMode.HOLD)
                    link.arm()
                    link.takeoff(m.home.alt_m + m.cruise_alt_m)
                    link.until(lambda tel=tel, m=m: tel.mode == FlightMode.HOLD and tel.local is not None
                               and -tel.local.z > m.cruise_alt_m - 0.5, 120.0, "the take-off home")
                link.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, m.home.lat_deg, m.home.lon_deg,
                             m.home.alt_m + m.cruise_alt_m)
                link.until(lambda tel=tel: tel.local is not None and math.hypot(tel.local.x, tel.local.y) < 1.0
                           and math.hypot(tel.local.vx, tel.local.vy) < 0.3, 300.0, "the flight home")
                link.land()
                link.until(lambda tel=tel: not tel.armed, 120.0, "the landing at home and disarm")
                row["returned"] = True
                row["home_miss_m"] = round(math.hypot(tel.local.x, tel.local.y), 2)
            except (CommandRefused, LinkError) as e:
                row["returned"] = False
                row["return_error"] = str(e)
            row["wall_s"] = round(time.monotonic() - wall0, 1)
            with lock:
                rows.append(row)
            k += 1
            if not row["returned"] and result.outcome in ("collision", "error"):
                break  # a crashed vehicle cannot fly again
    finally:
        link.close()
        cam.close()


def growth_per_hour(samples: list[dict], key: tuple[str, str]) -> float | None:
    """Least-squares slope of ``samples[.][key[0]][key[1]]`` against vehicle hours, after the first sample."""
    pts = [(s["vehicle_s"] / 3600.0, s[key[0]][key[1]]) for s in samples[1:] if s["vehicle_s"] is not None]
    if len(pts) < 3:
        return None
    x, y = np.array(pts).T
    return round(float(np.polyfit(x, y, 1)[0]), 3)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, default=10)
    p.add_argument("--vehicle-s", type=float, default=3600.0, help="vehicle seconds to soak (at 1x, wall too)")
    p.add_argument("--sample-s", type=float, default=120.0, help="wall seconds between samples")
    p.add_argument("--world", default="open",
                   help="serve's --world: 'open' (the built-in empty field), neighborhood, ...")
    p.add_argument("--model", default=None, help="network (default: the shipped generalist)")
    p.add_argument("--out", default=None, help="JSON record")
    args = p.parse_args(argv)

    import torch

    from agent.checkpoint import load_model
    from agent.flight.config import SHIPPED_MODEL
    from sitl_bridge.testing.process import ServeProcess, serve_ports

    torch.set_num_threads(1)
    net, meta = load_model(args.model or SHIPPED_MODEL)
    world = args.world
    off, gcs, cam = serve_ports()
    meter = LoadMeter()
    host = "127.0.0.1"
    serve = ServeProcess("--mission", MISSIONS[0], "--world", world, "--vehicles", str(args.vehicles), "--speed", "1",
                         "--offboard-port", str(off), "--gcs-port", str(gcs), "--camera-port", str(cam))
    rows: list[dict] = []
    samples: list[dict] = []
    lock = threading.Lock()
    t0 = time.monotonic()
    try:
        if not serve.ready.wait(60.0):
            raise SystemExit(f"sitl_bridge serve did not start:\n{serve.output()}")
        monitor = StreamMonitor(host, gcs, args.vehicles)
        stop = threading.Event()
        agents = [threading.Thread(target=deliveries, args=(i, off, cam, host, net, meta, stop.is_set, rows, lock),
                                   daemon=True) for i in range(args.vehicles)]
        for a in agents:
            a.start()
        vehicle_s = 0.0
        while vehicle_s < args.vehicle_s:
            time.sleep(args.sample_s)
            if serve.proc.poll() is not None:
                raise SystemExit(f"sitl_bridge serve exited with {serve.proc.returncode}:\n{serve.output()[-3000:]}")
            win = monitor.window()
            spans = [w["vehicle_s"] for w in win if w["vehicle_s"] is not None]
            vehicle_s = min(spans) if spans else 0.0
            sample = {"wall_s": round(time.monotonic() - t0, 1), "vehicle_s": vehicle_s,
                      "bridge": proc_figures(serve.proc.pid), "soak": proc_figures(os.getpid()), "streams": win}
            samples.append(sample)
            with lock:
                done = len(rows)
                ok = sum(r["outcome"] == "success" for r in rows)
            rate = vehicle_s / max(sample["wall_s"], 1e-9)
            eta_min = (args.vehicle_s - vehicle_s) / max(rate, 1e-9) / 60
            print(f"{vehicle_s:7.0f}/{args.vehicle_s:.0f} vehicle s ({rate:.2f}x), ETA {eta_min:.1f} min; "
                  f"{done} deliveries ({ok} delivered); bridge {sample['bridge']['rss_mb']} MB, "
                  f"{sample['bridge']['fds']} fds, {sample['bridge']['threads']} threads; "
                  f"agents {sample['soak']['rss_mb']} MB, {sample['soak']['fds']} fds", flush=True)
            if args.out:  # the record so far, so a soak cut short still leaves its figures
                with lock:
                    so_far = list(rows)
                write_record(args.out, {**summarize(samples, so_far, args, None), "complete": False,
                                        "samples": samples, "deliveries": so_far}, indent=1)
        stop.set()
        for a in agents:
            a.join(900.0)
        monitor.close()
    finally:
        code = serve.stop()
    summary = summarize(samples, rows, args, code, verbose=True)
    meter.report(summary)
    print(json.dumps(summary))
    if args.out:
        write_record(args.out, {**summary, "complete": True, "samples": samples, "deliveries": rows}, indent=1)
    return 0 if summary["ok"] else 1


def summarize(samples: list[dict], rows: list[dict], args, serve_exit: int | None, verbose: bool = False) -> dict:
    """The soak's figures from its samples and deliveries (``serve_exit`` None while it still runs)."""
    first, last = samples[0], samples[-1]
    drift, worst = 0.0, None
    for v, (a, b) in enumerate(zip(first["streams"], last["streams"])):
        for name in STREAMS:
            ra, rb = a["hz"].get(name), b["hz"].get(name)
            if ra and rb is not None and abs(rb - ra) / ra > drift:
                drift, worst = abs(rb - ra) / ra, {"vehicle": v, "stream": name, "first_hz": ra, "last_hz": rb}
    heartbeat = [w["hz"].get("HEARTBEAT") for s in samples for w in s["streams"] if w["hz"]]
    outcomes = Counter(r["outcome"] for r in rows)
    summary = {
        "vehicles": args.vehicles, "vehicle_s": last["vehicle_s"], "wall_s": last["wall_s"], "world": args.world,
        "bridge_rss_mb": [first["bridge"]["rss_mb"], last["bridge"]["rss_mb"]],
        "bridge_rss_growth_mb_per_vehicle_h": growth_per_hour(samples, ("bridge", "rss_mb")),
        "bridge_fds": [first["bridge"]["fds"], last["bridge"]["fds"]],
        "bridge_threads": [first["bridge"]["threads"], last["bridge"]["threads"]],
        "bridge_cpu_s": last["bridge"]["cpu_s"],
        "agents_rss_mb": [first["soak"]["rss_mb"], last["soak"]["rss_mb"]],
        "agents_rss_growth_mb_per_vehicle_h": growth_per_hour(samples, ("soak", "rss_mb")),
        "agents_fds": [first["soak"]["fds"], last["soak"]["fds"]],
        "stream_rates_first_window": first["streams"][0]["hz"], "stream_rates_last_window": last["streams"][0]["hz"],
        "stream_rate_drift_max": round(drift, 4), "stream_rate_drift_worst": worst,
        "heartbeat_hz": [min(heartbeat, default=None), max(heartbeat, default=None)],
        "deliveries": len(rows), "outcomes": dict(outcomes),
        "returned_home": sum(r.get("returned", False) for r in rows), "serve_exit": serve_exit,
    }
    summary["ok"] = serve_exit == 0 and summary["bridge_fds"][1] == summary["bridge_fds"][0]
    if not verbose:
        return summary
    print(f"bridge         {summary['bridge_rss_mb'][0]} -> {summary['bridge_rss_mb'][1]} MB "
          f"({summary['bridge_rss_growth_mb_per_vehicle_h']} MB per vehicle hour), fds {summary['bridge_fds']}, "
          f"threads {summary['bridge_threads']}, {summary['bridge_cpu_s']} CPU s; exit {serve_exit}")
    print(f"agents         {summary['agents_rss_mb'][0]} -> {summary['agents_rss_mb'][1]} MB "
          f"({summary['agents_rss_growth_mb_per_vehicle_h']} MB per vehicle hour), fds {summary['agents_fds']}")
    print(f"streams        largest drift of a rate between the first and last window {drift:.2%} ({worst}); "
          f"heartbeats {summary['heartbeat_hz']} Hz")
    print(f"deliveries     {len(rows)}: {dict(outcomes)}; {summary['returned_home']} came home")
    return summary


if __name__ == "__main__":
    sys.exit(main())
