"""Deliver over MAVLink: ``python -m agent.fly --mission missions/D1.yaml``.

With no ``--connect`` it starts an embedded ``sitl_bridge`` (a child process, on free loopback ports,
in lockstep, as fast as it goes unless ``--speed``) and flies against it over real MAVLink UDP; with
``--connect udpin://0.0.0.0:14540`` it flies whatever autopilot talks there -- our bridge or a PX4 --
unchanged. The flight, top to bottom:

1. connect, wait for the autopilot's heartbeat and health;
2. upload the mission's geo-fence and read it back;
3. arm, take off to the cruise altitude, wait until the vehicle holds still;
4. stream a first setpoint, switch to offboard;
5. every agent step (timed by the vehicle's clock: the depth frames' ``time_boot_us``) build the
   observation from the depth frame and telemetry with the environments' own code, pick the action,
   turn it into a velocity (and yaw-rate) setpoint and keep streaming it, answering every frame;
6. at the destination fly over the delivery point itself (DO_REPOSITION), land there (the delivery) and wait
   for the disarm; or, with ``--drop gripper``, descend to ``DROP_HEIGHT_M`` over it, release the parcel with
   MAV_CMD_DO_GRIPPER (as PX4's payload deliverer takes it), climb back and hold there.

A vehicle already in the air when the flight starts (after a gripper drop) skips the arming and take-off:
it climbs or descends to the cruise altitude where it is and flies from there.

Any other end -- fence breach, collision, autopilot failsafe, time limit, lost telemetry or camera,
Ctrl-C, an error -- commands hold then land where possible, reports the reason and exits non-zero.
Ends are told from standard MAVLink (positions, SYS_STATUS, HEARTBEAT) and the depth frames' collision
flag, never from STATUSTEXT. ``--camera virtual`` renders the depth here (``agent.virtual_camera``), for
an autopilot that has no depth stream.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from agent.flight.config import REPO, SHIPPED_MODEL, FlyConfig
from agent.flight.delivery import deliver
from agent.navigator import add_flag as add_navigation_flag
from agent.navigator import navigation_for
from agent.network_file import load_network
from agent.orders import DROPS
from agent.shield import add_flag, shield_for
from agent.vehicle_link import LinkError
from sim.config import ConfigError
from sim.mission import CAMERA_MODELS, with_camera
from sim.mission_loader import resolve_mission


def parser() -> argparse.ArgumentParser:
    """The command line's flags."""
    p = argparse.ArgumentParser(prog="python -m agent.fly", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mission", default="missions/D1.yaml", help="mission YAML (default %(default)s)")
    p.add_argument("--connect", default=None,
                   help="autopilot MAVLink URL, e.g. udpin://0.0.0.0:14540; default: start an embedded sitl_bridge")
    p.add_argument("--camera", default=None, help="depth stream URL (default: the bridge's, udp://0.0.0.0:5600), or "
                                                  "'virtual': rendered here from the mission's world at the pose the "
                                                  "autopilot reports (for an autopilot with no depth stream)")
    p.add_argument("--model", default=None,
                   help="network file: a torch model (.pt) or its ONNX export (.onnx, agent.export: flown by ONNX "
                        "Runtime, without torch); default: the shipped generalist")
    p.add_argument("--out", default=None, help="folder for the flight record (default runs/fly/MISSION)")
    p.add_argument("--speed", default="max", help="embedded bridge: sim-time factor or 'max' (default max)")
    p.add_argument("--seed", type=int, default=0, help="embedded bridge: seed of the start jitter and noise")
    p.add_argument("--no-noise", dest="noise", action="store_false", help="embedded bridge: no noise")
    p.add_argument("--dynamics", choices=("reduced", "jsbsim"), default="reduced", help="embedded bridge dynamics")
    p.add_argument("--camera-model", choices=CAMERA_MODELS, default=None,
                   help="override the mission's depth camera (the embedded bridge's stream, or --camera virtual): "
                        "raycast (exact) or stereo (a rendered pair matched by StereoSGBM, sim.stereo)")
    p.add_argument("--drop", choices=DROPS, default="land",
                   help="land at the point and disarm, or release the parcel from the gripper over it "
                        "(MAV_CMD_DO_GRIPPER) and hold there (default %(default)s)")
    p.add_argument("--no-plot", dest="plot", action="store_false", help="do not draw the trajectory")
    add_flag(p)
    add_navigation_flag(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    speed = math.inf if args.speed in ("max", "inf") else float(args.speed)
    try:
        mission = with_camera(resolve_mission(args.mission), args.camera_model)
        net, meta = load_network(args.model or SHIPPED_MODEL)  # once, on one thread: the flight flies this one
        shield = shield_for(meta.task, args.collision_prevention)
        navigation = navigation_for(meta.task, args.navigation, mission.camera.model)
    except (ConfigError, ValueError, OSError) as e:
        print(f"agent.fly: {e}", file=sys.stderr)
        return 2
    out = Path(args.out or REPO / "runs" / "fly" / mission.name)
    try:
        config = FlyConfig(drop=args.drop, prevention=shield, navigation=navigation)
        result = deliver(mission, net, meta, args.connect, args.camera, out, speed, args.seed, args.noise,
                         args.dynamics, config=config, plot=args.plot)
    except (ValueError, OSError, LinkError) as e:
        print(f"agent.fly: {e}", file=sys.stderr)
        return 2
    print(result.line(mission.name))
    drawn = args.plot and (out / "trajectory.png").exists()  # not on a companion install without matplotlib
    copy = (result.vehicle_log or {}).get("copy")  # the embedded bridge's ULog of the flight
    print(f"flight record: {out}/ (result.json, flight.jsonl, flight.tlog{', trajectory.png' if drawn else ''}"
          f"{', ' + str(Path(copy).relative_to(out)) if copy else ''})")
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
