"""A fleet's day, soaked (issue 32): ``python -m agent.serve --vehicles 8`` at 1x for an hour, orders all along.

The service runs as a child process, as an operator starts it (the embedded bridge's vehicles in one airspace, each
on its pad, their companions and the dispatcher; noise on unless ``--no-noise``). This process keeps ``--queue``
orders waiting at all times (the world's addresses inside the fence, in order, cycled) and every ``--sample-s`` (wall)
records the service's and its bridge's resident memory, descriptors, threads and CPU time (``/proc``), the orders by
state, how many times a vehicle waited on its pad for charge, gave way to another, and the closest approach the
dispatcher saw. At the end (the service stopped with SIGINT): orders delivered per hour, the bridge's own collisions
and closest approach (``bridge_stats.json``), and the growth per hour of memory and descriptors (a least-squares line
through the samples after the first, per hour of wall: at 1x, of sim time too, as long as the machine keeps up).

    python bench/fleet.py                                       (8 vehicles, 3600 s: an hour)
    python bench/fleet.py --vehicles 3 --wall-s 300 --sample-s 30 --out /tmp/fleet.json

Prints a line per sample (rate, ETA); ``--out`` writes the record after every sample (``complete`` false until the
end, so a run cut short leaves its figures).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

from machine import LoadMeter  # bench/machine.py, next to this script
from record import write_record
from soak import growth_per_hour, proc_figures

from agent.serve import service_mission, service_pads
from agent.testing.serve_process import ServiceProcess
from sim.addresses import addresses_of
from sim.world_loader import load_mission_world

DELIVERED = ("delivered", "returned")


def bridge_pid(pid: int) -> int | None:
    """The embedded bridge among the child processes of ``pid`` (Linux /proc): not multiprocessing's resource
    tracker."""
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as f:
            for child in f.read().split():
                with open(f"/proc/{child}/cmdline", "rb") as c:
                    if b"resource_tracker" not in c.read():
                        return int(child)
    return None


def order_names(args) -> list[str]:
    """The world's addresses inside the fence and off every pad, in order."""
    mission = service_mission(args.mission, args.world)
    pads = service_pads(mission, args.vehicles)
    return [a.name for a in addresses_of(load_mission_world(mission)) if mission.geofence.contains(a.north_m, a.east_m)
            and min(math.hypot(a.north_m - n, a.east_m - e) for n, e in pads) > mission.goal_radius_m]


def sample(svc: ServiceProcess, t0: float) -> dict:
    """What the service and its bridge look like now."""
    orders, status = svc.orders(), svc.call("GET", "/status")[1]
    states: dict[str, int] = {}
    for o in orders:
        states[o["state"]] = states.get(o["state"], 0) + 1
    bridge = bridge_pid(svc.proc.pid)
    return {"wall_s": round(time.monotonic() - t0, 1), "vehicle_s": round(time.monotonic() - t0, 1),
            "service": proc_figures(svc.proc.pid), "bridge": None if bridge is None else proc_figures(bridge),
            "orders": states, "charge_waits": sum("waits on the pad, battery low" in line for line in svc.lines),
            "gave_way": status.get("gave_way"), "closest_approach_m": status.get("closest_approach_m")}


def summarize(samples: list[dict], seen: dict | None, args, wall_s: float) -> dict:
    last = samples[-1]
    delivered = sum(last["orders"].get(s, 0) for s in DELIVERED)
    out = {"vehicles": args.vehicles, "world": args.world or args.mission, "wall_s": round(wall_s, 1),
           "orders": last["orders"], "delivered": delivered,
           "delivered_per_hour": round(delivered / (wall_s / 3600.0), 1), "charge_waits": last["charge_waits"],
           "gave_way": last["gave_way"], "closest_approach_dispatcher_m": last["closest_approach_m"]}
    if seen is not None:
        out.update(sim_time_s=round(seen["sim_time_s"], 1), collisions=len(seen["collisions"]),
                   drone_collisions=seen["drone_collisions"], closest_approach=seen["closest_approach"])
    for proc in ("service", "bridge"):
        if samples[0].get(proc) and last.get(proc):
            out[proc] = {"rss_mb": [samples[1 if len(samples) > 1 else 0][proc]["rss_mb"], last[proc]["rss_mb"]],
                         "fds": [samples[1 if len(samples) > 1 else 0][proc]["fds"], last[proc]["fds"]],
                         "rss_mb_per_hour": growth_per_hour(samples, (proc, "rss_mb")),
                         "fds_per_hour": growth_per_hour(samples, (proc, "fds")), "cpu_s": last[proc]["cpu_s"]}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, default=8)
    p.add_argument("--wall-s", type=float, default=3600.0, help="how long the service runs, wall seconds (at 1x: "
                                                                 "sim seconds too)")
    p.add_argument("--sample-s", type=float, default=60.0)
    p.add_argument("--queue", type=int, default=4, help="orders kept waiting at all times")
    p.add_argument("--mission", default="missions/D1.yaml")
    p.add_argument("--world", default=None, help="agent.serve --world (town:SEED, procedural:SEED, osm:EXTRACT)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-noise", dest="noise", action="store_false")
    p.add_argument("--out", default=None, help="JSON record")
    args = p.parse_args(argv)
    names = order_names(args)
    records = Path(tempfile.mkdtemp(prefix="fleet_soak_"))
    flags = ["--vehicles", str(args.vehicles), "--speed", "1", "--mission", args.mission, "--seed", str(args.seed),
             "--out", str(records), *([] if args.world is None else ["--world", args.world]),
             *([] if args.noise else ["--no-noise"])]
    meter, svc = LoadMeter(), ServiceProcess(*flags)
    if not svc.ready.wait(180.0):
        raise SystemExit("agent.serve did not start:\n" + svc.output(30))
    t0, samples, placed, next_sample = time.monotonic(), [], 0, 0.0
    record = {"args": vars(args), "records": str(records), "complete": False, "samples": samples}
    try:
        while time.monotonic() - t0 < args.wall_s:
            assert svc.proc.poll() is None, f"agent.serve exited with {svc.proc.returncode}:\n{svc.output(30)}"
            queued = sum(o["state"] == "queued" for o in svc.orders())
            for _ in range(max(args.queue - queued, 0)):
                svc.call("POST", "/orders", {"address": names[placed % len(names)]})
                placed += 1
            if time.monotonic() - t0 >= next_sample:
                samples.append(sample(svc, t0))
                s, elapsed = samples[-1], time.monotonic() - t0
                done = sum(s["orders"].get(k, 0) for k in DELIVERED)
                print(f"{elapsed:6.0f} s: {done} delivered ({done / max(elapsed, 1) * 3600:.1f}/h), orders "
                      f"{s['orders']}, service {s['service']['rss_mb']} MB {s['service']['fds']} fds, closest "
                      f"{s['closest_approach_m']} m, ETA {args.wall_s - elapsed:.0f} s", flush=True)
                next_sample += args.sample_s
                if args.out:
                    write_record(args.out, record, indent=1)
            time.sleep(1.0)
        samples.append(sample(svc, t0))
    finally:
        exit_code = svc.stop(60.0)
    stats = records / "bridge_stats.json"
    record.update(summary=summarize(samples, json.loads(stats.read_text()) if stats.exists() else None, args,
                                    time.monotonic() - t0), serve_exit=exit_code, complete=True)
    meter.report(record)
    print(json.dumps(record["summary"]), flush=True)
    if args.out:
        write_record(args.out, record, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
