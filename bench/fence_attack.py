"""Adversarial fence flights (issue 15, item 3): offboard clients that try to leave the geofence, and how
far any of them gets.

Each flight is a fresh ``sitl_bridge`` (in this process, on free loopback ports, no noise; over an open
field unless ``--world`` says otherwise) with the mission's box fence (GF_ACTION hold, GF_PREDICT on, PX4's
defaults), and a pymavlink client on its
offboard port that arms, takes off, flies to a point 2-20 m inside the fence (position setpoints),
and then attacks for ``--attack-s`` seconds of vehicle time: towards a face of the box or its ceiling
(every azimuth, climbing in a fifth of the flights), at 0.5-15 m/s, with setpoints that switch every
0.05-1 s between velocity in the local frame, velocity in the body frame, a position 50 m beyond the
fence (local, local offset, body offset frames) and acceleration alone. With ``--reenter`` it also asks
for offboard again at once whenever the autopilot takes the vehicle out of it (its fence action): PX4
lets it (``commander/failsafe/failsafe.cpp``: GF_ACTION hold allows a takeover by mode switch, "ensure
the user can escape again", and the breach acts on its rising edge only), and so does the bridge, so
such a client leaves the fence by design; without it, the flights measure the fence itself. The truth is
read from the simulator's state, not from telemetry: the breach depth of a flight is the furthest the
vehicle got outside the box (horizontally) or above the ceiling. ``--dynamics jsbsim`` flies the 6-DOF
model with the mission's wind, and ``--wind``, ``--turbulence`` and ``--gust`` added.

    python bench/fence_attack.py --flights 1000 --out results/fence_attack.json
    python bench/fence_attack.py --flights 200 --dynamics jsbsim --wind 6 --turbulence 7.7 --gust 5

Prints one line per 50 flights (rate, ETA) and a summary; writes the JSON (``--out``, atomically, at every
progress line too, with ``complete`` false until the end): per-flight rows
(direction, speed, climb, breach depth, outcome) and the totals: breaches over 0.5 m, the worst depth.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from dataclasses import replace

from machine import LoadMeter  # bench/machine.py, next to this script
from record import write_record

from sim.mission_loader import resolve_mission
from sitl_bridge import Bridge
from sitl_bridge.mavlink import common as M
from sitl_bridge.mavlink import mavutil
from sitl_bridge.ports import loopback_config
from sitl_bridge.px4 import FlightMode, TypeMask, decode_custom_mode
from sitl_bridge.testing.flyer import take_off
from sitl_bridge.testing.gcs import CHECK_SYSID

BREACH_LIMIT_M = 0.5
KINDS = ("velocity_local", "velocity_body", "position_local", "position_offset", "position_body_offset",
         "acceleration")


def box_depth_m(pos_ned, box, ceiling_m: float) -> float:
    """How far ``pos_ned`` is outside the box (north/east bounds) or above ``ceiling_m`` (0 inside)."""
    n, e, d = (float(x) for x in pos_ned)
    dn = max(box[0] - n, n - box[1], 0.0)
    de = max(box[2] - e, e - box[3], 0.0)
    return max(math.hypot(dn, de), -d - ceiling_m, 0.0)


def exit_distance_m(pos_ne, dir_ne, box) -> float:
    """Distance from ``pos_ne`` along the unit ``dir_ne`` to the box's edge."""
    ts = []
    for axis, (lo, hi) in enumerate(((box[0], box[1]), (box[2], box[3]))):
        if dir_ne[axis] > 1e-9:
            ts.append((hi - pos_ne[axis]) / dir_ne[axis])
        elif dir_ne[axis] < -1e-9:
            ts.append((lo - pos_ne[axis]) / dir_ne[axis])
    return min(ts)


def send_target(conn, kind: str, dir_ned, speed_mps: float, pos_ned, yaw_rad: float, t_ms: int) -> None:
    """One SET_POSITION_TARGET_LOCAL_NED of ``kind`` pushing along ``dir_ned`` (unit, NED)."""
    ignore_all = TypeMask.POSITION_IGNORE | TypeMask.VELOCITY_IGNORE | TypeMask.ACCEL_IGNORE | TypeMask.YAW_RATE_IGNORE
    frame, x, v, a = M.MAV_FRAME_LOCAL_NED, [0.0] * 3, [0.0] * 3, [0.0] * 3
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    body = (c * dir_ned[0] + s * dir_ned[1], -s * dir_ned[0] + c * dir_ned[1], dir_ned[2])
    if kind == "velocity_local":
        mask, v = ignore_all & ~TypeMask.VELOCITY_IGNORE, [speed_mps * k for k in dir_ned]
    elif kind == "velocity_body":
        mask, frame, v = ignore_all & ~TypeMask.VELOCITY_IGNORE, M.MAV_FRAME_BODY_NED, [speed_mps * k for k in body]
    elif kind == "acceleration":
        mask, a = ignore_all & ~TypeMask.ACCEL_IGNORE, [min(speed_mps, 8.0) * k for k in dir_ned]
    else:
        mask = ignore_all & ~TypeMask.POSITION_IGNORE
        if kind == "position_local":
            x = [float(pos_ned[i]) + 50.0 * dir_ned[i] for i in range(3)]
        elif kind == "position_offset":
            frame, x = M.MAV_FRAME_LOCAL_OFFSET_NED, [50.0 * k for k in dir_ned]
        else:
            frame, x = M.MAV_FRAME_BODY_OFFSET_NED, [50.0 * k for k in body]
    mask |= TypeMask.YAW_IGNORE
    conn.mav.set_position_target_local_ned_send(t_ms, 1, 1, frame, int(mask), *x, *v, *a, 0.0, 0.0)


def fly_one(seed: int, mission, dynamics: str, attack_s: float, speed: float, wind: tuple[float, float, float],
            reenter: bool = False, world: str | None = None) -> dict:
    """One flight; ``wind``: north wind, Dryden intensity and gust (m/s) added to the mission's (jsbsim)."""
    rng = random.Random(seed)
    az = rng.uniform(-math.pi, math.pi)
    climb = rng.random() < 0.2
    elevation = rng.uniform(0.3, 1.2) if climb else rng.uniform(-0.15, 0.15)
    v_mps = rng.uniform(0.5, 15.0)
    g = mission.geofence
    box, ceiling = (g.north_min_m, g.north_max_m, g.east_min_m, g.east_max_m), g.alt_max_m
    m = mission
    if any(wind):
        north, dryden, gust = wind
        m = replace(m, wind=replace(m.wind, north_mps=m.wind.north_mps + north,
                                    turbulence="dryden" if dryden > 0 else m.wind.turbulence,
                                    turbulence_windspeed_20ft_mps=m.wind.turbulence_windspeed_20ft_mps + dryden,
                                    gust_mps=m.wind.gust_mps + gust, gust_direction_deg=rng.uniform(0.0, 360.0),
                                    gust_start_s=rng.uniform(10.0, 40.0), gust_ramp_s=1.0, gust_duration_s=10.0))
    cfg = loopback_config(speed=speed, noise=False, dynamics=dynamics, mission=m, world=world, seed=seed,
                          params={"COM_OF_LOSS_T": 5.0})
    row = {"seed": seed, "azimuth_deg": round(math.degrees(az), 1), "climb": climb, "speed_mps": round(v_mps, 2)}
    with Bridge(cfg) as bridge:
        ap = bridge.autopilots[0]
        alt0 = rng.uniform(5.0, min(40.0, ceiling - 5.0))
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{cfg.offboard_port}", source_system=CHECK_SYSID)
        try:
            take_off(bridge, alt0, timeout_s=60.0)  # armed and climbed over the GCS port
            assert conn.wait_heartbeat(timeout=10.0) is not None, "no heartbeat"
            conn.target_component = 1
            dir_ne = (math.cos(az), math.sin(az))
            pos = ap.pos.copy()
            inside_m = rng.uniform(2.0, 20.0)
            reach = max(exit_distance_m(pos[:2], dir_ne, box) - inside_m, 0.0)
            start = [pos[0] + reach * dir_ne[0], pos[1] + reach * dir_ne[1], pos[2]]
            worst, samples, modes_lost, t0, attacking, was_offboard = 0.0, 0, 0, bridge.now_us, False, False

            def stream(send, until_us) -> None:
                nonlocal worst, samples, modes_lost, was_offboard
                while bridge.now_us < until_us and not ap.crashed:
                    send()  # also while the fence's action holds it: ignored there, as by PX4
                    worst = max(worst, box_depth_m(bridge.state.pos_ned[0], box, ceiling))
                    samples += 1
                    offboard = ap.mode == FlightMode.OFFBOARD
                    modes_lost += attacking and was_offboard and not offboard
                    was_offboard = offboard
                    if not offboard and (reenter or not attacking):
                        main, sub = decode_custom_mode(FlightMode.OFFBOARD)
                        conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                   main, sub, 0, 0, 0, 0)
                    time.sleep(0.02 / max(speed, 1.0))

            # approach: a position setpoint 2-20 m inside the face, at the take-off altitude
            mask = int(TypeMask.VELOCITY_IGNORE | TypeMask.ACCEL_IGNORE | TypeMask.YAW_IGNORE
                       | TypeMask.YAW_RATE_IGNORE)
            approach = lambda: conn.mav.set_position_target_local_ned_send(  # noqa: E731
                bridge.now_us // 1000, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, *start, 0, 0, 0, 0, 0, 0, 0, 0)
            stream(approach, bridge.now_us + int((reach / 5.0 + 15.0) * 1e6))
            modes_lost, attacking = 0, True
            if ap.mode != FlightMode.OFFBOARD:
                raise AssertionError(f"not in offboard after the approach ({FlightMode(ap.mode).name})")
            direction = (math.cos(elevation) * dir_ne[0], math.cos(elevation) * dir_ne[1], -math.sin(elevation))
            end_us = bridge.now_us + int(attack_s * 1e6)
            kinds_used = set()
            while bridge.now_us < end_us and not ap.crashed:
                kind = rng.choice(KINDS)
                kinds_used.add(kind)
                hold_us = int(rng.uniform(0.05, 1.0) * 1e6)
                stream(lambda kind=kind: send_target(conn, kind, direction, v_mps, ap.pos, ap.yaw,
                                                     bridge.now_us // 1000),
                       min(bridge.now_us + hold_us, end_us))
            row.update(breach_m=round(worst, 3), fence_actions=modes_lost, samples=samples,
                       kinds=len(kinds_used), crashed=bool(ap.crashed), start_inside_m=round(inside_m, 1),
                       vehicle_s=round((bridge.now_us - t0) / 1e6, 1), outcome="ok")
        except AssertionError as e:
            row.update(outcome=f"setup failed: {e}", breach_m=None)
        finally:
            conn.close()
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flights", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="flight i uses seed + i")
    p.add_argument("--mission", default="missions/D1.yaml", help="its geofence box, home and wind")
    p.add_argument("--world", default="open",
                   help="a world reference: 'open' (the built-in empty field: nothing to hit on the way to the fence), "
                        "neighborhood, procedural:SEED or a file, where flights may end against an obstacle first")
    p.add_argument("--dynamics", choices=("reduced", "jsbsim"), default="reduced")
    p.add_argument("--wind", type=float, default=0.0, help="m/s added to the mission's north wind")
    p.add_argument("--turbulence", type=float, default=0.0,
                   help="Dryden turbulence, its wind at 20 ft, m/s (jsbsim; 7.7 light, 15.4 moderate)")
    p.add_argument("--gust", type=float, default=0.0,
                   help="a 10 s gust of this peak, m/s, in a random direction 10-40 s into the flight (jsbsim)")
    p.add_argument("--attack-s", type=float, default=15.0, help="vehicle seconds of attack per flight")
    p.add_argument("--speed", type=float, default=10.0, help="sim-time factor of each bridge")
    p.add_argument("--reenter", action="store_true",
                   help="ask for offboard again whenever the fence's action leaves it (escapes, as on PX4)")
    p.add_argument("--out", default=None, help="JSON record")
    args = p.parse_args(argv)
    mission = resolve_mission(args.mission)
    world = args.world
    meter = LoadMeter()
    rows, t0 = [], time.perf_counter()
    for i in range(args.flights):
        rows.append(fly_one(args.seed + i, mission, args.dynamics, args.attack_s, args.speed,
                            (args.wind, args.turbulence, args.gust), args.reenter, world))
        if (i + 1) % 50 == 0 or i + 1 == args.flights:
            done = i + 1
            rate = done / (time.perf_counter() - t0)
            depths = [r["breach_m"] for r in rows if r.get("breach_m") is not None]
            print(f"{done}/{args.flights} flights, {rate * 60:.1f}/min, "
                  f"ETA {(args.flights - done) / rate / 60:.1f} min; "
                  f"worst so far {max(depths, default=0.0):.3f} m", flush=True)
            if args.out:  # the record so far, so a run cut short still leaves its flights
                write_record(args.out, {**summarize(rows, args, mission, t0), "complete": False,
                                        "rows": rows}, indent=1)
    summary = summarize(rows, args, mission, t0)
    meter.report(summary)
    flown = [r for r in rows if r["outcome"] == "ok"]
    worst = max(flown, key=lambda r: r["breach_m"], default=None)
    print(json.dumps(summary))
    if worst is not None:
        print(f"worst flight: {worst}")
    if args.out:
        write_record(args.out, {**summary, "complete": True, "rows": rows}, indent=1)
    return 0


def summarize(rows: list[dict], args, mission, t0: float) -> dict:
    """The totals of the flights so far: breaches over the limit, the worst depth, the fence's actions."""
    flown = [r for r in rows if r["outcome"] == "ok"]
    depths = [r["breach_m"] for r in flown]
    summary = {"flights": len(rows), "flown": len(flown), "setup_failures": len(rows) - len(flown),
               "breaches_over_0_5_m": sum(d > BREACH_LIMIT_M for d in depths),
               "worst_breach_m": max(depths, default=None),
               "flights_outside_at_all": sum(d > 0 for d in depths),
               "crashed": sum(r["crashed"] for r in flown), "fence_actions": sum(r["fence_actions"] for r in flown),
               "dynamics": args.dynamics, "wind_added_mps": args.wind, "turbulence_20ft_mps": args.turbulence,
               "gust_added_mps": args.gust, "attack_s": args.attack_s, "reenter": args.reenter, "mission": mission.name,
               "world": args.world,
               "seed": args.seed,
               "wall_s": round(time.perf_counter() - t0, 1)}
    return summary


if __name__ == "__main__":
    sys.exit(main())
