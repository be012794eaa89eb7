"""Fuzz the MAVLink bridge: hostile datagrams on both links, then check that it still flies.

A thin CLI over ``sitl_bridge.testing.fuzz`` (the phases are described there, the datagram kinds in
``sitl_bridge.testing.datagrams``, the checks after the fuzz in ``sitl_bridge.testing.checks``). By
default two phases over the built-in open field, each on a fresh bridge on free loopback ports:
``mission``, a million datagrams at a vehicle that a client flies on an offboard mission through them
(over the fuzz's own offboard socket), then a fresh client lands it if it is still up and flies it again;
and ``signed``, the same on links signed with a key the fuzz does not have.

Run:  python bench/bridge_fuzz.py                     (2 x 1,000,000 datagrams, about 10 min on 2 cores)
      python bench/bridge_fuzz.py --datagrams 5000 --phases ground,hover --seed 2
      python bench/bridge_fuzz.py --out results/bridge_fuzz/million.json
It prints progress twenty times a phase (rate, ETA, vehicle time, memory). The last stdout line is one
JSON object (``--out`` also writes it, atomically): per phase the datagrams, crashes (exceptions
escaping the bridge thread, or the thread dead), heartbeat gaps during the fuzz (as the mission's
client heard them) and after it, the bridge loop's overruns with what took the time, the fence and
parameters the fuzz left in force and how high the vehicle went against the ceiling in force
(``sitl_bridge.testing.ceiling``), the landing from there against PX4's descent law, the mission's and the
flight after's outcome, what went to a stranger, and the process's resident memory sampled during the fuzz
with its peak. It exits 1 when a phase crashed, failed a check, had a heartbeat gap over 1.5 s or saw the
vehicle climb more than ``CEILING_LIMIT_M`` above the ceiling in force, or when anything was sent to the
stranger (a link answers its first partner only, as PX4's). ``tests/test_bridge_fuzz.py`` runs
short fuzzes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from machine import LoadMeter  # bench/machine.py, next to this script
from record import write_record

from sitl_bridge.ports import loopback_config
from sitl_bridge.testing.fuzz import PHASES, run

HEARTBEAT_GAP_LIMIT_MS = 1500
"""The issue's limit on a heartbeat gap, vehicle time."""
CEILING_LIMIT_M = 0.5
"""How far above the ceiling of the fence in force a vehicle that was inside it may be seen: the watch samples
every 32 datagrams, and the velocity loop brakes within the predicted stopping distance, not to the centimetre."""


def print_phase(fig: dict, speed: float, seed: int) -> bool:
    name = fig["phase"]
    print(f"[{name}]")
    print(f"fuzz           {fig['datagrams']} datagrams (seed {seed}) sent in {fig['send_wall_s']} s "
          f"({fig['send_rate_hz']:.0f}/s) while the bridge ran {fig['fuzz_sim_s']} sim s at {speed:g}x")
    print("kinds          " + ", ".join(f"{k} {v}" for k, v in sorted(fig["kinds"].items())))
    print(f"bridge         received {fig['bridge_datagrams']} datagrams, decoded {fig['bridge_messages']} messages, "
          f"{fig['bridge_bad_frames']} bad frames, {fig['overruns']} overruns")
    loop = fig["loop"]
    print(f"loop           {loop['ticks']} ticks, {loop['tick_ms_mean']} ms a tick on average (longest "
          f"{loop['longest_tick_ms']} ms), {loop['handling_s']} s handling datagrams (longest poll "
          f"{loop['longest_handling_ms']} ms)")
    for o in loop["overrun_log"]:
        print(f"  overrun      at {o['vehicle_s']} s, {o['behind_ms']} ms behind: of the {o['wall_ms']} ms of the "
              f"{o['ticks']} ticks before, ticking {o['ticking_ms']}, handling {o['handling_ms']}, waiting "
              f"{o['waiting_ms']}, not running {o['not_running_ms']} (longest tick {o['longest_tick_ms']})")
    print(f"autopilot      {fig['commands_received']} commands (acks by MAV_RESULT {fig['command_acks']}), "
          f"{fig['setpoints_received']} setpoints ({fig['setpoints_rejected']} rejected), "
          f"MISSION_ACKs by MAV_MISSION_RESULT {fig['mission_acks']}")
    print("replies        " + ", ".join(f"{k} {v}" for k, v in fig["replies"].items()))
    print(f"lost           dropped at the fuzz's full sockets {fig['receive_drops']}, bridge send errors "
          f"{fig['bridge_send_errors']}; sent to the stranger: {fig['replies_to_stranger'] or 'nothing'}")
    mem = fig["rss_mb"]
    warm = mem[max(len(mem) // 10, 1)] if len(mem) > 1 else mem[0]
    fig["rss_growth_after_warmup_mb"] = round(mem[-1][2] - warm[2], 1)
    print(f"memory         resident {mem[0][2]} MB before the fuzz, {warm[2]} MB after {warm[0]} datagrams, "
          f"{mem[-1][2]} MB at the end ({fig['rss_growth_after_warmup_mb']:+.1f} MB after the warm-up), "
          f"peak {fig['peak_rss_mb']} MB")
    during = fig.get("mission_during_fuzz")
    if during is not None:
        print(f"mission        {during['laps']} laps, {during['offboard_s']} s of {during['vehicle_s']} s in offboard, "
              f"crashed {during['crashed']}; took the vehicle back: {during.get('arm_requests', 0)} arm, "
              f"{during.get('takeoff_requests', 0)} take-off, {during.get('offboard_requests', 0)} offboard requests "
              f"(taken out of offboard {during.get('taken_out_of_offboard', 0)} times); heard {during['heartbeats']} "
              f"heartbeats, largest gap {during['heartbeat_gap_max_ms']} ms")
    ceiling = fig["ceiling"]
    print(f"fence          in force at the end {ceiling['fence_in_force']}; home moved {ceiling['home_moves']} times; "
          f"highest {ceiling['highest_m']} m over the ground, {ceiling['height_over_home_m']} m over home at the end; "
          f"climbed out of the ceiling in force {ceiling['ceiling_climbs_out']} times, worst "
          f"{ceiling['ceiling_worst_excess_m']} m above it {ceiling['ceiling_worst'] or ''}")
    if fig["thread_exceptions"]:
        print("EXCEPTIONS     " + "\n".join(fig["thread_exceptions"]))
    gaps_after = (fig.get("offboard_heartbeat_gaps_ms") or []) + (fig.get("gcs_heartbeat_gaps_ms") or [])
    gaps = gaps_after + ([during["heartbeat_gap_max_ms"]] if during and during["heartbeat_gap_max_ms"] else [])
    fig["heartbeat_gap_max_ms"] = max(gaps, default=None)
    ok = (fig["crashes"] == 0 and fig["check_error"] is None and all(g <= HEARTBEAT_GAP_LIMIT_MS for g in gaps)
          and ceiling["ceiling_worst_excess_m"] <= CEILING_LIMIT_M and not fig["replies_to_stranger"])
    if name == "ground":
        end = f"armed by a fresh client {fig.get('armed_after_fuzz', False)}"
    elif name == "hover":
        end = (f"end state {fig.get('flying_end_state')}, arm answered with MAV_RESULT "
               f"{fig.get('arm_result_after_fuzz')}")
    else:
        end = (f"left in the air {fig.get('left_in_the_air')} (landed from {fig.get('landing_from_m')} m in "
               f"{fig.get('landing_took_s')} s, PX4's law {fig.get('landing_expected_s')} s), a fresh client's flight: "
               f"{fig.get('flight_after_fuzz')} (offboard hop missed by {fig.get('hop_miss_m')} m)")
    print(f"after          {fig['crashes']} crashes, heartbeat gaps (sim ms) offboard "
          f"{fig.get('offboard_heartbeat_gaps_ms')}, gcs {fig.get('gcs_heartbeat_gaps_ms')}, {end}"
          + (f"; FAILED: {fig['check_error']}" if fig["check_error"] else ""))
    return bool(ok)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datagrams", type=int, default=1_000_000, help="datagrams per phase")
    ap.add_argument("--phases", default="mission,signed", help=f"comma-separated, of {', '.join(PHASES)}")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--speed", type=float, default=5.0, help="bridge sim-time factor during the fuzz")
    ap.add_argument("--rate", type=float, default=4000.0, help="datagrams per wall second")
    ap.add_argument("--world", default="open",
                    help="the bridge's world: 'open' (the built-in empty field, where neither the fuzz's setpoints "
                         "nor the mission can hit anything) or any world reference")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args(argv)
    phases = [p.strip() for p in args.phases.split(",") if p.strip()]
    bad = [p for p in phases if p not in PHASES]
    if bad or not phases:
        ap.error(f"--phases: expected a comma-separated list of {', '.join(PHASES)}, got {args.phases!r}")
    meter = LoadMeter()
    result = {"seed": args.seed, "speed": args.speed, "rate_hz": args.rate}
    ok = True
    for name in phases:
        t0 = time.perf_counter()

        def progress(sent: int, n: int, vehicle_s: float, rss: float, name: str = name, t0: float = t0) -> None:
            rate = sent / max(time.perf_counter() - t0, 1e-9)
            print(f"  {name}: {sent}/{n} datagrams, {rate:.0f}/s, ETA {(n - sent) / rate / 60:.1f} min; "
                  f"{vehicle_s:.0f} s of vehicle time, resident {rss} MB", flush=True)

        fig = run(loopback_config(speed=args.speed, world=args.world), args.datagrams, args.seed, args.rate, phase=name,
                  progress=progress)
        ok &= print_phase(fig, args.speed, args.seed)
        fig["thread_exceptions"] = len(fig["thread_exceptions"])
        result[name] = fig
    meter.report(result)
    result["datagrams_total"] = sum(result[name]["datagrams"] for name in phases)
    result["crashes_total"] = sum(result[name]["crashes"] for name in phases)
    result["ok"] = bool(ok)
    text = json.dumps(result)
    if args.out:
        write_record(args.out, result)
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
