"""Fuzz the MAVLink bridge: hostile datagrams on both links, then check that it still flies.

A thin CLI over ``sitl_bridge.fuzz`` (the datagram kinds, the checks after the fuzz and the two
phases are described there): a long fuzz of a vehicle on the ground, then one of a vehicle in the
air, each on a fresh bridge on free loopback ports.

Run:  python bench/bridge_fuzz.py                 (100,000 + 20,000 datagrams, about 40 s on 2 cores)
      python bench/bridge_fuzz.py --datagrams 5000 --flying-datagrams 0 --seed 2
The last stdout line is one JSON object. ``tests/test_bridge_fuzz.py`` runs a short fuzz.
"""

from __future__ import annotations

import argparse
import json
import sys

from machine import LoadMeter  # bench/machine.py, next to this script

from sitl_bridge.fuzz import run
from sitl_bridge.ports import loopback_config


def print_phase(name: str, fig: dict, speed: float, seed: int) -> bool:
    print(f"[{name}]")
    print(f"fuzz           {fig['datagrams']} datagrams (seed {seed}) generated in {fig['generate_s']} s, sent in "
          f"{fig['send_wall_s']} s ({fig['send_rate_hz']:.0f}/s) while the bridge ran {fig['fuzz_sim_s']} sim s "
          f"at {speed:g}x")
    print("kinds          " + ", ".join(f"{k} {v}" for k, v in sorted(fig["kinds"].items())))
    print(f"bridge         received {fig['bridge_datagrams']} datagrams, decoded {fig['bridge_messages']} messages, "
          f"{fig['bridge_bad_frames']} bad frames, {fig['overruns']} overruns")
    print(f"autopilot      {fig['commands_received']} commands (acks by MAV_RESULT {fig['command_acks']}), "
          f"{fig['setpoints_received']} setpoints ({fig['setpoints_rejected']} rejected), "
          f"MISSION_ACKs by MAV_MISSION_RESULT {fig['mission_acks']}")
    print("replies        " + ", ".join(f"{k} {v}" for k, v in fig["replies"].items()))
    if fig["thread_exceptions"]:
        print("EXCEPTIONS     " + "\n".join(fig["thread_exceptions"]))
    ok = fig["alive_after_fuzz"] and not fig["thread_exceptions"] and fig["check_error"] is None
    end = (f"armed by a fresh client {fig.get('armed_after_fuzz', False)}" if not fig["flying"] else
           f"end state {fig.get('flying_end_state')}, arm answered with MAV_RESULT {fig.get('arm_result_after_fuzz')}")
    print(f"after          thread alive {fig['alive_after_fuzz']}, heartbeat gaps (sim ms) offboard "
          f"{fig.get('offboard_heartbeat_gaps_ms')}, gcs {fig.get('gcs_heartbeat_gaps_ms')}, {end}"
          + (f"; FAILED: {fig['check_error']}" if fig["check_error"] else ""))
    return bool(ok)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datagrams", type=int, default=100_000, help="datagrams at a vehicle on the ground")
    ap.add_argument("--flying-datagrams", type=int, default=20_000,
                    help="then datagrams at a vehicle in the air, on a fresh bridge (0: skip)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--speed", type=float, default=5.0, help="bridge sim-time factor during the fuzz")
    ap.add_argument("--rate", type=float, default=4000.0, help="datagrams per wall second")
    args = ap.parse_args(argv)
    meter = LoadMeter()
    result = {}
    ok = True
    phases = [("ground", args.datagrams, False)] + ([("flying", args.flying_datagrams, True)]
                                                     if args.flying_datagrams > 0 else [])
    for name, n, flying in phases:
        fig = run(loopback_config(speed=args.speed), n, args.seed, args.rate, flying=flying)
        ok &= print_phase(name, fig, args.speed, args.seed)
        fig["thread_exceptions"] = len(fig["thread_exceptions"])
        result[name] = fig
    meter.report(result)
    result["datagrams_total"] = sum(result[name]["datagrams"] for name, _, _ in phases)
    result["ok"] = bool(ok)
    print(json.dumps(result))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
