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
6. at the destination land there (the delivery) and wait for the disarm.

Any other end -- fence breach, collision, autopilot failsafe, time limit, lost telemetry or camera,
Ctrl-C, an error -- commands hold then land where possible, reports the reason and exits non-zero.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from agent.checkpoint import atomic_write, env_options, load_model
from agent.policy import greedy_actions
from agent.vehicle_link import CommandRefused, DepthCamera, LinkError, VehicleLink
from pymavlink.dialects.v20 import common as M
from sim.actions import frd_to_ned, horizontal_setpoint, vertical_setpoint
from sim.camera import CameraModel
from sim.config import ConfigError
from sim.dynamics import VelocityLoop
from sim.env import resolve_mission
from sim.mission import Mission
from sim.observe import Observer
from sim.task import FAILURE_REWARD, SUCCESS_REWARD, STEP_PENALTY
from sitl_bridge.fence import box_items
from sitl_bridge.geo import MapProjection
from sitl_bridge.ports import free_port_blocks
from sitl_bridge.px4 import VELOCITY_XY_Z_YAW_RATE_MASK, VELOCITY_YAW_RATE_MASK, FlightMode, mode_name
from sitl_bridge.server import speed_label

REPO = Path(__file__).resolve().parent.parent
SHIPPED_MODEL = REPO / "models" / "jnn2d" / "best.pt"
"""The default network: JNN-2D, the one of the three shipped models that delivers on D1, D2 and D3 best."""


EMBEDDED_SETTLE_M = 0.02
"""Against the embedded bridge the take-off counts as settled within 2 cm and 2 cm/s (its acceleration
noise keeps the vehicle moving by about that much) ..."""
EMBEDDED_SETTLE_QUIET_M = 0.001
"""... and with the noise off within 1 mm and 1 mm/s, so that offboard starts where the environment's
reset does: with the vertical actions nothing holds the altitude, and a 2 cm residual changed a
near-tied decision after 7 steps."""


@dataclass(frozen=True)
class FlyConfig:
    telemetry_timeout_s: float = 2.0
    """Wall seconds without any MAVLink message before the flight is abandoned."""
    camera_timeout_s: float = 2.0
    """Wall seconds without a depth frame (in offboard) before the flight is abandoned."""
    connect_timeout_s: float = 30.0
    takeoff_timeout_s: float = 120.0
    """Sim... and wall seconds allowed for take-off and settling (the vehicle clock may run fast)."""
    land: bool = True
    """Land at the end (the delivery); an evaluation episode ends at the outcome instead."""
    settle_alt_m: float = 0.05
    settle_speed_mps: float = 0.05
    """After take-off the agent starts once altitude and speed are this close to a hover at the cruise
    altitude. The embedded bridge uses 2 cm and 2 cm/s, so that flights start from the same state the
    environments start from (a hover at the cruise altitude) to about a centimetre."""


@dataclass
class FlightResult:
    outcome: str  # success | collision | geofence | timeout | failsafe | error | interrupted
    reason: str
    steps: int = 0
    episode_return: float = 0.0
    flight_time_s: float = 0.0
    path_length_m: float = 0.0
    wall_s: float = 0.0
    landed: bool = False
    path_ned: list = field(default_factory=list)
    decisions: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.outcome == "success"

    def line(self, mission: str) -> str:
        lat = [d["latency_ms"] for d in self.decisions]
        timing = f", decisions {np.median(lat):.1f} ms (max {max(lat):.1f}) after their frames" if lat else ""
        return (f"{mission}: {self.outcome} ({self.reason}) in {self.steps} steps, {self.flight_time_s:.1f} s of flight, "
                f"path {self.path_length_m:.1f} m, return {self.episode_return:.2f}, wall {self.wall_s:.1f} s"
                f"{timing}{', landed' if self.landed else ''}")


class FlightEnded(Exception):
    def __init__(self, outcome: str, reason: str):
        super().__init__(reason)
        self.outcome, self.reason = outcome, reason


class Flight:
    """One delivery flight of ``net`` on ``mission`` through ``link`` and ``camera``."""

    def __init__(self, mission: Mission, net, meta: dict, link: VehicleLink, camera: DepthCamera,
                 config: FlyConfig = FlyConfig(), log=print, flight_log=None):
        self.m, self.net, self.meta = mission, net, meta
        self.link, self.camera, self.cfg, self.log = link, camera, config, log
        self.flight_log = flight_log
        self.projection = MapProjection(mission.home.lat_deg, mission.home.lon_deg)
        self.loop = VelocityLoop()
        self.cam_model = CameraModel(max_range_m=mission.depth_max_m)
        opts = env_options(meta)
        self.observer = Observer(opts["state"], self.cam_model, mission.geofence, 1, opts["frame_stack"],
                                 opts["observe_setpoint"], self.loop.MPC_XY_VEL_MAX,
                                 observe_bearing=opts["observe_bearing"])
        self.goal_ned = np.array([[mission.destination.north_m, mission.destination.east_m, -mission.cruise_alt_m]])
        self.offset_ned = np.zeros(3)  # mission frame = autopilot local frame + offset
        self.result = FlightResult("error", "not flown")
        self.event: tuple[str, str] | None = None
        self.in_offboard = False
        self.t0_ms: int | None = None
        self.mask = None  # no setpoint of our own yet: frames are answered with "hold where you are"
        self.action, self.setpoint_log = None, None
        link.on_message = self._on_message
        link.attach_camera(camera, self._answer)

    # ------------------------------------------------------------------ telemetry watch
    def mission_pos(self, local) -> np.ndarray:
        return np.array([local.x, local.y, local.z], dtype=np.float64) + self.offset_ned

    def _on_message(self, msg) -> None:
        t = msg.get_type()
        if t == "STATUSTEXT":
            self.log(f"autopilot: {msg.text}")
            if self.in_offboard and self.event is None:
                text = msg.text.lower()
                if "geofence" in text:
                    self.event = ("geofence", f"autopilot: {msg.text}")
                elif "collision" in text or "terminated" in text:
                    self.event = ("collision", f"autopilot: {msg.text}")
                elif "failsafe" in text:
                    self.event = ("failsafe", f"autopilot: {msg.text}")
        elif t == "LOCAL_POSITION_NED" and self.in_offboard:
            pos = self.mission_pos(msg)
            self.result.path_ned.append(pos.tolist())
            if self.event is None:
                self.event = self._check(pos)
            if self.flight_log:
                tel = self.link.telemetry
                self.flight_log.write(json.dumps({
                    "time_boot_ms": msg.time_boot_ms, "pos_ned": [round(v, 4) for v in pos],
                    "vel_ned": [round(msg.vx, 4), round(msg.vy, 4), round(msg.vz, 4)],
                    "yaw_rad": round(tel.attitude.yaw, 5) if tel.attitude else None,
                    "mode": mode_name(tel.mode), "action": self.action, "setpoint": self.setpoint_log}) + "\n")
        elif t == "HEARTBEAT" and self.in_offboard and self.event is None and msg.get_srcComponent() == 1:
            if not msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                self.event = ("collision", "the vehicle disarmed in flight")
            elif msg.custom_mode != FlightMode.OFFBOARD:
                self.event = ("failsafe", f"the autopilot left offboard for {mode_name(msg.custom_mode)}")

    def _check(self, pos: np.ndarray):
        """The environment's terminal events, on every position the autopilot reports."""
        m, f = self.m, self.m.geofence
        if math.hypot(pos[0] - m.destination.north_m, pos[1] - m.destination.east_m) <= m.goal_radius_m:
            return ("success", "reached the destination")
        alt = -pos[2]
        if not (f.north_min_m <= pos[0] <= f.north_max_m and f.east_min_m <= pos[1] <= f.east_max_m
                and f.alt_min_m <= alt <= f.alt_max_m):
            return ("geofence", f"left the mission's fence at ({pos[0]:.1f}, {pos[1]:.1f}, alt {alt:.1f})")
        return None

    # ------------------------------------------------------------------ the flight
    def run(self) -> FlightResult:
        wall0 = time.monotonic()
        try:
            self._fly()
        except FlightEnded as e:
            self.result.outcome, self.result.reason = e.outcome, e.reason
        except CommandRefused as e:
            self.result.outcome, self.result.reason = "error", str(e)
        except LinkError as e:
            self.result.outcome, self.result.reason = "error", str(e)
        except KeyboardInterrupt:
            self.result.outcome, self.result.reason = "interrupted", "Ctrl-C"
        finally:
            self.in_offboard = False
            self._safe_end()
            self.result.wall_s = time.monotonic() - wall0
            p = np.asarray(self.result.path_ned)
            if len(p) > 1:
                self.result.path_length_m = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        return self.result

    def _fly(self) -> None:
        link, m, cfg = self.link, self.m, self.cfg
        # 1. connect and wait for health
        link.wait_autopilot(cfg.connect_timeout_s)
        self.log(f"connected to system {link.target_system} on {link.url}")
        link.wait_health(cfg.connect_timeout_s)
        link.request_message(M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        link.until(lambda: link.telemetry.origin, 5.0, "GPS_GLOBAL_ORIGIN")
        o = link.telemetry.origin
        n, e = self.projection.project(o.latitude * 1e-7, o.longitude * 1e-7)
        self.offset_ned = np.array([n, e, -(o.altitude * 1e-3 - m.home.alt_m)])
        # 2. the geo-fence: upload, read back
        f = m.geofence
        items = box_items(self.projection, f.north_min_m, f.north_max_m, f.east_min_m, f.east_max_m)
        link.upload_fence(items)
        back = link.download_fence()
        if [(i.command, i.x, i.y) for i in back] != [(i.command, i.x, i.y) for i in items]:
            raise LinkError("the fence read back from the autopilot differs from the one uploaded")
        self.log(f"geo-fence uploaded and verified ({len(items)} vertices)")
        # 3. arm and take off to the cruise altitude; wait until it holds still
        link.arm()
        link.takeoff(m.home.alt_m + m.cruise_alt_m)
        self.log(f"taking off to {m.cruise_alt_m:g} m")
        z_cruise = -m.cruise_alt_m - self.offset_ned[2]  # in the autopilot's local frame

        def settled():
            tel = link.telemetry
            if tel.mode != FlightMode.HOLD or tel.local is None:
                return False
            v = math.sqrt(tel.local.vx ** 2 + tel.local.vy ** 2 + tel.local.vz ** 2)
            return abs(tel.local.z - z_cruise) < cfg.settle_alt_m and v < cfg.settle_speed_mps
        link.until(settled, cfg.takeoff_timeout_s, "take-off to the cruise altitude")
        # 4. first setpoint, then offboard
        yaw0 = link.telemetry.attitude.yaw
        self.heading0 = np.array([yaw0])
        self.vel_sp_frd = np.zeros((1, 3))
        self.mask, self.z_sp, self.vel_sp, self.yaw_rate_sp = self._hover(z_cruise)
        self._send(0)  # not an answer to a frame (stamped 0): the answer follows the mode switch
        link.set_mode(FlightMode.OFFBOARD)
        self.in_offboard = True
        self.log("offboard: the agent has control")
        # 5. the agent's loop, on the vehicle's clock
        self._agent_loop()

    def _hover(self, z_cruise: float):
        if self.meta["actions"] == "horizontal":
            return VELOCITY_XY_Z_YAW_RATE_MASK, z_cruise, np.zeros(3), 0.0
        return VELOCITY_YAW_RATE_MASK, 0.0, np.zeros(3), 0.0

    def _send(self, time_boot_ms: int) -> None:
        self.link.send_setpoint(self.mask, self.z_sp, self.vel_sp, self.yaw_rate_sp, time_boot_ms)

    def _answer(self, frames) -> None:
        """Answer every frame with the setpoint in force (before offboard: hold where it is)."""
        for frame in frames:
            if self.mask is None:
                local = self.link.telemetry.local
                z = local.z if local is not None else 0.0
                self.link.send_setpoint(VELOCITY_XY_Z_YAW_RATE_MASK, z, np.zeros(3), 0.0, frame.time_boot_us // 1000)
            else:
                self._send(frame.time_boot_us // 1000)

    def _agent_loop(self) -> None:
        link, cam, m, cfg = self.link, self.camera, self.m, self.cfg
        step_ms = int(round(m.step_s * 1000))
        next_ms = None
        d_prev = None
        start_ms = link.telemetry.local.time_boot_ms  # frames from before offboard are only answered
        cam.last_frame_wall = time.monotonic()
        while True:
            link.wait(0.05)  # answers the frames acted on below
            now = time.monotonic()
            if now - link.telemetry.last_rx_wall > cfg.telemetry_timeout_s:
                raise FlightEnded("error", f"no telemetry for {cfg.telemetry_timeout_s:g} s")
            if now - cam.last_frame_wall > cfg.camera_timeout_s:
                raise FlightEnded("error", f"no depth frame for {cfg.camera_timeout_s:g} s")
            for frame in link.pending:
                t_ms = frame.time_boot_us // 1000
                if self.event is not None:
                    self._finish()
                if next_ms is None and t_ms >= start_ms:
                    next_ms = t_ms
                    self.t0_ms = t_ms
                if next_ms is not None and t_ms >= next_ms:
                    tel = link.telemetry  # up to this frame: the bridge holds its clock until we answer
                    pos, yaw = self.mission_pos(tel.local), float(tel.attitude.yaw)
                    d_now = math.hypot(self.goal_ned[0, 0] - pos[0], self.goal_ned[0, 1] - pos[1])
                    if d_prev is not None:
                        self.result.episode_return += STEP_PENALTY + (d_prev - d_now)
                    d_prev = d_now
                    if self.result.steps >= m.time_limit_steps:
                        raise FlightEnded("timeout", f"time limit of {m.time_limit_steps} steps")
                    self._decide(frame, pos, yaw, t_ms)
                    next_ms += step_ms

    def _decide(self, frame, pos: np.ndarray, yaw: float, t_ms: int) -> None:
        pos_b, yaw_b = pos[None, :], np.array([yaw])
        fresh = np.array([self.result.steps == 0])
        self.observer.push(frame.depth_m[None], pos_b, yaw_b, self.goal_ned, fresh, self.vel_sp_frd)
        action = int(greedy_actions(self.net, self.observer.obs())[0])
        if self.meta["actions"] == "horizontal":
            vel, yaw_rate = horizontal_setpoint(np.array([action]), yaw_b, self.m.step_s)
            self.vel_sp, self.yaw_rate_sp = vel[0], float(yaw_rate[0])
        else:
            lp = self.loop
            self.vel_sp_frd = vertical_setpoint(np.array([action]), self.vel_sp_frd, lp.MPC_XY_VEL_MAX,
                                                lp.MPC_Z_VEL_MAX_UP, lp.MPC_Z_VEL_MAX_DN)
            self.vel_sp, self.yaw_rate_sp = frd_to_ned(self.vel_sp_frd, self.heading0)[0], 0.0
        self.action = action
        self.setpoint_log = [round(float(v), 4) for v in self.vel_sp] + [round(self.yaw_rate_sp, 5)]
        self.result.steps += 1
        latency_ms = (time.monotonic() - frame.received_s) * 1000.0  # frame in -> setpoint chosen
        self.result.decisions.append({"time_boot_ms": t_ms, "pos_ned": pos.tolist(), "yaw_rad": yaw, "action": action,
                                      "latency_ms": round(latency_ms, 3)})

    def _finish(self) -> None:
        outcome, reason = self.event
        # the terminal step's reward replaces its progress term, as in training
        self.result.episode_return += SUCCESS_REWARD if outcome == "success" else (
            FAILURE_REWARD if outcome in ("collision", "geofence") else 0.0)
        if self.t0_ms is not None and self.link.telemetry.local is not None:
            self.result.flight_time_s = (self.link.telemetry.local.time_boot_ms - self.t0_ms) / 1000.0
        raise FlightEnded(outcome, reason)

    def _safe_end(self) -> None:
        """Land (at the destination on success; hold first otherwise) and wait for the disarm."""
        link = self.link
        try:
            tel = link.telemetry
            if tel.heartbeat is None or not tel.armed:
                return
            if (self.result.outcome != "success" or not self.cfg.land) and tel.mode not in (FlightMode.HOLD,
                                                                                            FlightMode.LAND):
                try:
                    link.set_mode(FlightMode.HOLD)  # the agent lets go of the vehicle
                except (CommandRefused, LinkError) as e:
                    self.log(f"hold: {e}")
            if not self.cfg.land:
                return
            link.land()
            self.log("landing")
            link.until(lambda: not link.telemetry.armed, self.cfg.takeoff_timeout_s, "landing and disarm")
            self.result.landed = True
        except (CommandRefused, LinkError, KeyboardInterrupt) as e:
            self.log(f"could not land: {e}")


# ---------------------------------------------------------------------- the embedded bridge
def bridge_config(mission: str, speed: float = math.inf, seed: int = 0, noise: bool = True, vehicles: int = 1,
                  dynamics: str = "reduced", lockstep: bool = True):
    """A bridge on free loopback ports, in lockstep with its companion by default."""
    from sitl_bridge.server import BridgeConfig
    off, off_bind, gcs, gcs_bind, cam = free_port_blocks(5, vehicles)
    return BridgeConfig(mission=mission, speed=speed, seed=seed, noise=noise, vehicles=vehicles,
                        dynamics=dynamics, lockstep=lockstep, offboard_port=off, offboard_bind_port=off_bind,
                        gcs_port=gcs, gcs_bind_port=gcs_bind, camera_port=cam)


def _bridge_child(config, ready, stop) -> None:
    import threading

    from sitl_bridge.server import Bridge
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C, then stops us
    bridge = Bridge(config, stop_event=stop)
    threading.Thread(target=lambda: (bridge.ready.wait(), ready.set()), daemon=True).start()
    bridge.run()
    if bridge.lockstep_timeouts:
        print(f"sitl_bridge: the companion missed {bridge.lockstep_timeouts} lockstep frame(s); those flights "
              f"are not repeatable", file=sys.stderr)


class EmbeddedBridge:
    """``sitl_bridge`` in a child process (its own interpreter, so the agent and the simulator do not
    share a GIL), stopped when the ``with`` block ends."""

    def __init__(self, config):
        ctx = mp.get_context("spawn")
        self.config = config
        self._ready, self._stop = ctx.Event(), ctx.Event()
        self.proc = ctx.Process(target=_bridge_child, args=(config, self._ready, self._stop), daemon=True,
                                name="sitl_bridge")

    def __enter__(self) -> "EmbeddedBridge":
        self.proc.start()
        if not self._ready.wait(120.0) or not self.proc.is_alive():
            self.__exit__()
            raise LinkError("the embedded sitl_bridge did not start")
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self.proc.join(10.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(5.0)

    @property
    def connect_url(self) -> str:
        return f"udpin://127.0.0.1:{self.config.offboard_port}"

    @property
    def camera_url(self) -> str:
        return f"udp://127.0.0.1:{self.config.camera_port}"


# ---------------------------------------------------------------------- records and the CLI
def write_record(out: Path, mission: Mission, result: FlightResult, world=None) -> None:
    """result.json and the trajectory over the map (the simulator's drawing code)."""
    summary = {k: v for k, v in vars(result).items() if k not in ("path_ned",)}
    summary["mission"] = mission.name
    atomic_write(out / "result.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=1)))
    if world is None or len(result.path_ned) < 2:
        return
    from sim.draw import map_figure, save
    path = np.asarray(result.path_ned)
    fig = map_figure(world, mission, paths=[path], outcomes=[result.outcome],
                     title=f"{mission.name} over MAVLink: {result.outcome}, return {result.episode_return:.1f}")
    save(fig, out / "trajectory.png")


def fly(mission, model: str | Path | None = None, connect: str | None = None, camera: str | None = None,
        out: str | Path | None = None, speed: float = math.inf, seed: int = 0, noise: bool = True,
        dynamics: str = "reduced", config: FlyConfig = FlyConfig(), log=print, plot: bool = True) -> FlightResult:
    """Fly one delivery; with no ``connect`` against an embedded bridge. Writes the record into ``out``."""
    m = resolve_mission(mission)
    torch.set_num_threads(1)
    net, meta = load_model(model or SHIPPED_MODEL)
    out = Path(out) if out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    bridge = None
    if connect is None:
        bridge = EmbeddedBridge(bridge_config(m, speed, seed, noise, dynamics=dynamics))
        bridge.__enter__()
        connect, camera = bridge.connect_url, camera or bridge.camera_url
        settle = EMBEDDED_SETTLE_M if noise else EMBEDDED_SETTLE_QUIET_M
        config = replace(config, settle_alt_m=min(config.settle_alt_m, settle),
                         settle_speed_mps=min(config.settle_speed_mps, settle))
        log(f"embedded sitl_bridge: {connect}, camera {camera}, speed {speed_label(speed)}, lockstep")
    flight_log = open(out / "flight.jsonl", "w") if out else None
    link = cam = None
    try:
        link = VehicleLink(connect, tlog=str(out / "flight.tlog") if out else None)
        cam = DepthCamera(camera or "udp://0.0.0.0:5600")
        result = Flight(m, net, meta, link, cam, config, log=log, flight_log=flight_log).run()
    finally:
        for closer in (flight_log, link, cam):
            if closer is not None:
                closer.close()
        if bridge is not None:
            bridge.__exit__()
    if out:
        world = None
        if plot:
            from sim.world import load_world
            world = load_world(m.world, keep_clear_ne_m=((m.start.north_m, m.start.east_m),
                                                          (m.destination.north_m, m.destination.east_m)))
        write_record(out, m, result, world)
    return result


def fly_many(mission: Mission, net, meta: dict, first_seed: int, count: int, speed: float = math.inf,
             noise: bool = True, dynamics: str = "reduced",
             config: FlyConfig = FlyConfig(land=False, settle_alt_m=0.02, settle_speed_mps=0.02)) -> list[FlightResult]:
    """``count`` flights at once: one embedded bridge with ``count`` vehicles (vehicle i seeded
    ``first_seed + i``), one agent thread per vehicle, all in lockstep with the bridge's clock."""
    import threading
    results: list[FlightResult | None] = [None] * count
    with EmbeddedBridge(bridge_config(mission, speed, first_seed, noise, vehicles=count, dynamics=dynamics)) as b:
        c = b.config

        def one(i: int) -> None:
            link = VehicleLink(f"udpin://127.0.0.1:{c.offboard_port + i}")
            cam = DepthCamera(f"udp://127.0.0.1:{c.camera_port + i}")
            try:
                results[i] = Flight(mission, net, meta, link, cam, config, log=lambda text: None).run()
            finally:
                link.close()
                cam.close()
        threads = [threading.Thread(target=one, args=(i,), daemon=True) for i in range(count)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    return [r if r is not None else FlightResult("error", "the flight thread failed") for r in results]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agent.fly", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mission", default="missions/D1.yaml", help="mission YAML (default %(default)s)")
    p.add_argument("--connect", default=None,
                   help="autopilot MAVLink URL, e.g. udpin://0.0.0.0:14540; default: start an embedded sitl_bridge")
    p.add_argument("--camera", default=None, help="depth stream URL (default: the bridge's, udp://0.0.0.0:5600)")
    p.add_argument("--model", default=None, help="network file (default: the shipped model for the mission)")
    p.add_argument("--out", default=None, help="folder for the flight record (default runs/fly/MISSION)")
    p.add_argument("--speed", default="max", help="embedded bridge: sim-time factor or 'max' (default max)")
    p.add_argument("--seed", type=int, default=0, help="embedded bridge: seed of the start jitter and noise")
    p.add_argument("--no-noise", dest="noise", action="store_false", help="embedded bridge: no noise")
    p.add_argument("--dynamics", choices=("reduced", "jsbsim"), default="reduced", help="embedded bridge dynamics")
    p.add_argument("--no-plot", dest="plot", action="store_false", help="do not draw the trajectory")
    args = p.parse_args(argv)
    speed = math.inf if args.speed in ("max", "inf") else float(args.speed)
    try:
        mission = resolve_mission(args.mission)
    except ConfigError as e:
        print(f"agent.fly: {e}", file=sys.stderr)
        return 2
    out = Path(args.out or REPO / "runs" / "fly" / mission.name)
    try:
        result = fly(args.mission, args.model, args.connect, args.camera, out, speed, args.seed, args.noise,
                     args.dynamics, plot=args.plot)
    except (ValueError, OSError, LinkError) as e:
        print(f"agent.fly: {e}", file=sys.stderr)
        return 2
    print(result.line(mission.name))
    print(f"flight record: {out}/ (result.json, flight.jsonl, flight.tlog{', trajectory.png' if args.plot else ''})")
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
