"""The delivery service at work: one order for every address of the world inside the fence, submitted at
once to ``python -m agent.serve`` over HTTP, flown one after another there and back; how many were
delivered, how many came home, where each landed, and what stopped the queue if something did.

    python bench/serve_orders.py --out /tmp/serve_orders.json          (embedded bridge, as fast as it goes)
    python bench/serve_orders.py --speed 1 --seed 3

Prints a line per order as it ends and a summary; writes the JSON (``--out``) with every order.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import urllib.request
from pathlib import Path

from machine import LoadMeter  # bench/machine.py, next to this script
from record import write_record

from agent.testing.serve_process import ServiceProcess
from sim.addresses import addresses_of

ENDED = ("returned", "failed", "cancelled")


def call(url: str, method: str = "GET", body=None):
    data = None if body is None else json.dumps(body).encode()
    with urllib.request.urlopen(urllib.request.Request(url, data=data, method=method), timeout=10) as r:
        return json.loads(r.read())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", default="missions/D1.yaml")
    p.add_argument("--speed", default="max")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timeout-s", type=float, default=3600.0, help="wall seconds before giving up")
    p.add_argument("--records", default=None, help="agent.serve's --out (default: a temporary folder)")
    p.add_argument("--out", default=None, help="JSON record")
    args = p.parse_args(argv)
    import tempfile

    from sim.mission_loader import resolve_mission
    from sim.world_loader import load_mission_world

    mission = resolve_mission(args.mission)
    addresses = [a.name for a in addresses_of(load_mission_world(mission))
                 if mission.geofence.contains(a.north_m, a.east_m)]
    records = Path(args.records or tempfile.mkdtemp(prefix="serve_orders_"))
    meter = LoadMeter()
    svc = ServiceProcess("--mission", args.mission, "--speed", args.speed, "--seed", str(args.seed), "--out",
                         str(records))
    t0 = time.monotonic()
    try:
        if not svc.ready.wait(120.0):
            raise SystemExit("agent.serve did not start:\n" + svc.output(30))
        base = svc.url + "/orders"
        for name in addresses:
            call(base, "POST", {"address": name})
        print(f"{len(addresses)} orders submitted to {base}", flush=True)
        seen: set[int] = set()
        while time.monotonic() - t0 < args.timeout_s:
            orders = call(base)["orders"]
            status = call(svc.url + "/status")
            for o in orders:
                if o["state"] in ENDED and o["id"] not in seen:
                    seen.add(o["id"])
                    print(f"order {o['id']:3d} {o['address']:>16}: {o['state']:9} {o['reason']}", flush=True)
            if status["halted"] or all(o["state"] in ENDED for o in orders):
                break
            time.sleep(1.0)
    finally:
        svc.stop(30.0)
    for o in orders:
        for leg in ("delivery", "return"):
            path = Path(o["record"] or "") / leg / "result.json"
            o[leg] = json.loads(path.read_text()) if o["record"] and path.exists() else None
    states = {}
    for o in orders:
        states[o["state"]] = states.get(o["state"], 0) + 1
    misses = [o["delivery"]["landing_miss_m"] for o in orders if o["delivery"] and o["delivery"].get("landing_miss_m")
              is not None]
    summary = {"orders": len(orders), "states": states, "halted": status["halted"],
               "delivered": sum(o["state"] in ("delivered", "returned") for o in orders),
               "returned": states.get("returned", 0),
               "landing_miss_m_max": max(misses, default=None),
               "vehicle_end": {k: status[k] for k in ("vehicle", "armed", "from_pad_m")},
               "mission": mission.name, "speed": args.speed, "seed": args.seed,
               "wall_s": round(time.monotonic() - t0, 1)}
    meter.report(summary)
    print(json.dumps(summary))
    if args.out:
        write_record(args.out, {**summary, "rows": orders}, indent=1)
    return 0 if summary["returned"] == len(orders) else 1


if __name__ == "__main__":
    sys.exit(main())
