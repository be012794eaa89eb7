"""A fleet against one vehicle: the same orders to ``python -m agent.serve --vehicles N`` and to one vehicle, in the
same world and seed; orders delivered per hour of sim time, collisions of every kind, the closest approach.

Each run is a fresh service (embedded bridge, as fast as it goes, no noise unless ``--noise``): ``--orders`` orders
to the world's addresses inside the fence, in their order, cycled, all submitted at once; the run ends when every
order has ended (returned, failed) or a queue halts. The sim time is the bridge's own (``bridge_stats.json``, written
when it stops), so the rate does not depend on how fast this machine ran it.

    python bench/fleet_orders.py --vehicles 4 --orders 40 --out results/fleet/orders_4.json
    python bench/fleet_orders.py --world town:3 --vehicles 4 --orders 40 --out results/fleet/orders_town3_4.json

Addresses on a vehicle's pad (which the service refuses) are left out. ``--no-baseline`` flies the fleet alone (no
one-vehicle run), e.g. several seeds with ``--noise`` side by side for the spread of the fleet's own figures.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from machine import LoadMeter  # bench/machine.py, next to this script
from record import write_record

from agent.serve import service_mission, service_pads
from agent.testing.serve_process import ServiceProcess
from sim.addresses import addresses_of
from sim.world_loader import load_mission_world

ENDED = ("returned", "failed", "cancelled")


def call(url: str, method: str = "GET", body=None):
    data = None if body is None else json.dumps(body).encode()
    with urllib.request.urlopen(urllib.request.Request(url, data=data, method=method), timeout=10) as r:
        return json.loads(r.read())


def run(vehicles: int, names: list[str], args, records: Path) -> dict:
    """One service of ``vehicles`` vehicles flying ``names``: what became of them, and what the bridge saw."""
    flags = ["--mission", args.mission, "--speed", "max", "--seed", str(args.seed), "--out", str(records),
             "--vehicles", str(vehicles), *([] if args.noise else ["--no-noise"]),
             *([] if args.world is None else ["--world", args.world])]
    svc = ServiceProcess(*flags)
    t0 = time.monotonic()
    try:
        if not svc.ready.wait(180.0):
            raise SystemExit("agent.serve did not start:\n" + svc.output(30))
        for name in names:
            call(svc.url + "/orders", "POST", {"address": name})
        done = 0
        while time.monotonic() - t0 < args.timeout_s:
            orders, status = call(svc.url + "/orders")["orders"], call(svc.url + "/status")
            ended = sum(o["state"] in ENDED for o in orders)
            if ended != done:
                done, wall = ended, time.monotonic() - t0
                print(f"  {vehicles} vehicle(s): {done}/{len(orders)} orders ended, {done / wall * 60:.1f} a minute of "
                      f"wall, ETA {(len(orders) - done) * wall / max(done, 1):.0f} s", flush=True)
            vehicles_halted = ([v["halted"] for v in status["vehicles"]] if "vehicles" in status
                               else [status["halted"]])
            if all(vehicles_halted) or ended == len(orders):  # a fleet goes on while one of its vehicles is up
                break
            time.sleep(1.0)
    finally:
        svc.stop(60.0)
    stats = records / "bridge_stats.json"
    for _ in range(120):  # the embedded bridge writes it as it stops, after the service on a loaded machine
        if stats.exists():
            break
        time.sleep(0.5)
    seen = json.loads(stats.read_text())
    states: dict[str, int] = {}
    for o in orders:
        states[o["state"]] = states.get(o["state"], 0) + 1
    delivered = sum(o["state"] in ("delivered", "returned") for o in orders)
    hours = seen["sim_time_s"] / 3600.0
    by_vehicle: dict[str, int] = {}
    for o in orders:
        by_vehicle[str(o["vehicle"])] = by_vehicle.get(str(o["vehicle"]), 0) + 1
    held = [json.loads(f.read_text()).get("held_for_traffic", 0) for f in records.glob("orders/*/*/result.json")]
    separation = {"gave_way": sum("gives way to vehicle" in line for line in svc.lines),
                  "take_off_waits": sum("waiting for the air above to clear" in line for line in svc.lines),
                  "flights_held": sum(h > 0 for h in held), "steps_held": sum(held)}
    return {"vehicles": vehicles, "orders": len(orders), "states": states, "delivered": delivered,
            "separation": separation,
            "sim_time_s": round(seen["sim_time_s"], 1), "delivered_per_sim_hour": round(delivered / hours, 1),
            "collisions": seen["collisions"], "drone_collisions": seen["drone_collisions"],
            "closest_approach": seen["closest_approach"], "orders_by_vehicle": by_vehicle,
            "halted": vehicles_halted, "wall_s": round(time.monotonic() - t0, 1),
            "failed": [{"id": o["id"], "address": o["address"], "vehicle": o["vehicle"], "reason": o["reason"]}
                       for o in orders if o["state"] == "failed"]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", default="missions/D1.yaml")
    p.add_argument("--world", default=None, help="base the service in this world (agent.serve --world: "
                                                 "town:SEED, procedural:SEED, osm:EXTRACT)")
    p.add_argument("--vehicles", type=int, default=4)
    p.add_argument("--orders", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", action="store_true", help="the embedded bridge's noise on (default off)")
    p.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=True,
                   help="also fly the orders with one vehicle, for the fleet's rate against one's (default on)")
    p.add_argument("--timeout-s", type=float, default=3600.0, help="wall seconds per run before giving up")
    p.add_argument("--out", default=None, help="JSON record")
    args = p.parse_args(argv)
    mission = service_mission(args.mission, args.world)
    world = load_mission_world(mission)
    pads = service_pads(mission, args.vehicles)
    inside = [a.name for a in addresses_of(world) if mission.geofence.contains(a.north_m, a.east_m)
              and min(math.hypot(a.north_m - n, a.east_m - e) for n, e in pads) > mission.goal_radius_m]
    names = [inside[i % len(inside)] for i in range(args.orders)]
    meter = LoadMeter()
    result = {"mission": mission.name, "world": mission.world, "seed": args.seed, "noise": args.noise,
              "addresses": names}
    for vehicles in (1, args.vehicles) if args.baseline else (args.vehicles,):
        print(f"{vehicles} vehicle(s), {len(names)} orders:", flush=True)
        result[f"{vehicles}_vehicles"] = run(vehicles, names, args, Path(tempfile.mkdtemp(prefix="fleet_orders_")))
        print("  " + json.dumps({k: v for k, v in result[f"{vehicles}_vehicles"].items() if k != "failed"}), flush=True)
    fleet = result[f"{args.vehicles}_vehicles"]
    if args.baseline:
        one = result["1_vehicles"]
        result["fleet_over_one"] = round(fleet["delivered_per_sim_hour"] / max(one["delivered_per_sim_hour"], 1e-9), 2)
        print(f"delivered per sim hour: 1 vehicle {one['delivered_per_sim_hour']}, {args.vehicles} vehicles "
              f"{fleet['delivered_per_sim_hour']} (x {result['fleet_over_one']})", flush=True)
    meter.report(result)
    if args.out:
        write_record(args.out, result, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
