"""agent.fly: the delivery flown over real MAVLink UDP against the bridge, and its parity with training."""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest

from agent.checkpoint import load_model
from agent.evaluation import evaluate, evaluate_over_mavlink
from agent.flight.config import SHIPPED_MODEL, FlyConfig
from agent.flight.delivery import fly
from agent.flight.flight import Flight
from agent.fly import main
from agent.policy import greedy_actions
from agent.vehicle_link import CommandRefused, DepthCamera, VehicleLink
from agent.virtual_camera import VirtualCamera
from sim.camera import CameraModel
from sim.env import DeliveryEnv
from sim.mission_loader import resolve_mission
from sim.world_loader import load_mission_world
from sitl_bridge import Bridge
from sitl_bridge.mavlink import common as M
from sitl_bridge.mavlink import mavutil
from sitl_bridge.ports import loopback_config
from sitl_bridge.px4 import FlightMode

JNN3D_MODEL = SHIPPED_MODEL.parents[1] / "jnn3d" / "best.pt"
"""The vertical actions, with the body velocity setpoint in the state."""


def quiet(text):
    pass


def in_process(mission: str, seed: int, noise: bool, model=SHIPPED_MODEL):
    net, meta = load_model(model)
    env = DeliveryEnv(mission=mission, noise=noise, task=meta.task)
    obs, info = env.reset(seed=seed)
    path, actions, ret = [info["pos_ned"].copy()], [], 0.0
    while True:
        a = int(greedy_actions(net, {k: v[None] for k, v in obs.items()})[0])
        actions.append(a)
        obs, r, term, trunc, info = env.step(a)
        ret += r
        path.append(info["pos_ned"].copy())
        if term or trunc:
            return info["outcome"], actions, np.array(path), ret


@pytest.mark.parametrize("mission", ["missions/D1.yaml", "missions/D3.yaml"])
def test_same_model_mission_seed_in_process_and_over_mavlink(mission):
    outcome, actions, path, ret = in_process(mission, seed=0, noise=False)
    flight = fly(mission, speed=math.inf, seed=0, noise=False, log=quiet, plot=False)
    assert flight.outcome == outcome == "success"
    assert [d["action"] for d in flight.decisions] == actions
    over = np.array([d["pos_ned"] for d in flight.decisions])
    gap = np.linalg.norm(over - path[:len(over)], axis=1)
    assert gap.max() < 1.0, gap  # in practice about 2 cm: the take-off's residual at the first step
    assert flight.episode_return == pytest.approx(ret, abs=1.0)
    assert flight.landed  # the delivery: it landed at the destination and disarmed


def test_vertical_actions_fly_the_same_delivery_over_mavlink():
    """JNN-3D: body velocity setpoints, nothing holding the altitude, the setpoint and the goal's bearing in
    the state. With the noise off the flight over MAVLink is the in-process episode (measured with the
    shipped model: all 57 actions equal, 2 mm apart at most, returns equal to 1e-6). A model whose greedy
    choice is a near-tie somewhere can flip it on the millimetres between the two simulations (the
    previous JNN-3D did at step 15); then the routes differ by metres and this test needs loosening."""
    outcome, actions, path, ret = in_process("missions/D1.yaml", seed=0, noise=False, model=JNN3D_MODEL)
    flight = fly("missions/D1.yaml", model=JNN3D_MODEL, speed=math.inf, seed=0, noise=False, log=quiet, plot=False)
    assert flight.outcome == outcome == "success"
    assert [d["action"] for d in flight.decisions] == actions
    gap = np.linalg.norm(np.array([d["pos_ned"] for d in flight.decisions]) - path[:len(actions)], axis=1)
    assert gap.max() < 0.05, gap
    assert flight.episode_return == pytest.approx(ret, abs=0.01)
    assert flight.landed


def test_same_seed_same_flight_over_mavlink():
    a, b = (fly("missions/D1.yaml", speed=math.inf, seed=3, noise=True, log=quiet, plot=False) for _ in range(2))
    assert a.outcome == b.outcome
    def strip(f):
        return [{k: v for k, v in d.items() if k != "latency_ms"} for d in f.decisions]
    # bit for bit: the lockstep bridge makes it repeatable (unless a command was resent or a frame missed)
    assert strip(a) == strip(b), [(f.resends, f.lockstep_misses) for f in (a, b)]
    assert a.episode_return == b.episode_return


def test_readme_command_writes_the_record(tmp_path, capsys):
    assert main(["--mission", "missions/D1.yaml", "--out", str(tmp_path)]) == 0
    line = capsys.readouterr().out
    assert "D1: success" in line and "landed" in line
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["outcome"] == "success" and result["steps"] > 30
    rows = [json.loads(r) for r in (tmp_path / "flight.jsonl").read_text().splitlines()]
    assert len(rows) > 500 and {"time_boot_ms", "pos_ned", "vel_ned", "action", "setpoint", "mode"} <= set(rows[0])
    assert rows[-1]["mode"] == "OFFBOARD" and rows[0]["time_boot_ms"] < rows[-1]["time_boot_ms"]
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000
    log = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
    seen, stamps = set(), []
    while (msg := log.recv_match()) is not None:
        seen.add(msg.get_type())
        stamps.append(msg._timestamp)
    # stamped in vehicle time: the log spans the flight (tens of seconds), not the wall time it took at max speed
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] >= result["flight_time_s"] > 20.0
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG", "COMMAND_ACK",
            "MISSION_ITEM_INT"} <= seen  # both directions
    # pymavlink's own log tools read it as a PX4 flight: the time in OFFBOARD is the agent's flight, the distance
    # travelled (GPS) is the path flown
    import re
    import subprocess
    import sys
    def tool(name):
        return subprocess.run([sys.executable, "-m", f"pymavlink.tools.{name}", str(tmp_path / "flight.tlog")],
                              cwd=tmp_path, capture_output=True, text=True, timeout=120).stdout
    h, m_, s_ = map(int, re.search(r"OFFBOARD\s+(\d+):(\d+):(\d+)", tool("mavflightmodes")).groups())
    assert abs(3600 * h + 60 * m_ + s_ - result["flight_time_s"]) <= 1.0
    travelled = float(re.search(r"Total distance travelled: ([0-9.]+) meters", tool("mavflighttime")).group(1))
    assert travelled == pytest.approx(result["path_length_m"], rel=0.1)


def test_lost_camera_holds_lands_and_reports():
    # COM_OF_LOSS_T 10 s (2 s of wall time at 5x): the agent's own camera timeout (1 s) must come first,
    # however long a loaded machine stalls its first decisions
    cfg = loopback_config(speed=5.0, noise=False, params={"COM_OF_LOSS_T": 10.0})
    net, meta = load_model(SHIPPED_MODEL)
    with Bridge(cfg) as bridge:
        ap = bridge.autopilots[0]

        def cut_camera():  # once the agent has control, the camera's frames stop arriving
            while ap.mode != FlightMode.OFFBOARD:
                time.sleep(0.01)
            time.sleep(0.5)
            bridge.camera_peers[0] = ("127.0.0.1", 9)
        threading.Thread(target=cut_camera, daemon=True).start()
        link = VehicleLink(f"udpin://127.0.0.1:{cfg.offboard_port}")
        cam = DepthCamera(f"udp://127.0.0.1:{cfg.camera_port}")
        try:
            result = Flight(resolve_mission(cfg.mission), net, meta, link, cam,
                            FlyConfig(camera_timeout_s=1.0), log=quiet).run()
        finally:
            link.close()
            cam.close()
        assert result.outcome == "error" and "no depth frame" in result.reason
        assert result.landed and not ap.armed and ap.pos[2] == 0.0
        assert 0 < result.steps < 20


def test_refused_command_names_the_autopilots_result():
    cfg = loopback_config(speed=5.0, noise=False)
    with Bridge(cfg):
        link = VehicleLink(f"udpin://127.0.0.1:{cfg.offboard_port}")
        try:
            link.wait_autopilot(10)
            with pytest.raises(CommandRefused, match="MAV_CMD_NAV_TAKEOFF refused by the autopilot: MAV_RESULT_DENIED"):
                link.takeoff(10.0)  # not armed
            with pytest.raises(CommandRefused, match="switch to OFFBOARD.*TEMPORARILY_REJECTED"):
                link.set_mode(FlightMode.OFFBOARD)  # no setpoints yet
        finally:
            link.close()


def test_evaluation_over_mavlink_matches_in_process():
    net, meta = load_model(SHIPPED_MODEL)
    mission = resolve_mission("missions/D2.yaml")
    local = evaluate(net, meta, mission, episodes=2, seed=10)
    remote = evaluate_over_mavlink(net, meta, mission, episodes=2, seed=10, batch=2, progress=False)
    assert remote["episodes"] == 2 and set(remote) >= {"success_rate", "mean_return", "max_return", "min_return",
                                                         "outcomes", "best_possible_return"}
    assert remote["best_possible_return"] == local["best_possible_return"]
    assert remote["outcome_per_episode"] == local["outcome_per_episode"], remote["reasons"]


def test_evaluation_over_mavlink_with_virtual_cameras():
    """``agent.evaluate --over-mavlink --camera virtual``: the vehicles' agents render their own depth, the
    bridge sends none; on D3 (seeds 10 and 11) the episodes end as in-process."""
    net, meta = load_model(SHIPPED_MODEL)
    mission = resolve_mission("missions/D3.yaml")
    local = evaluate(net, meta, mission, episodes=2, seed=10)
    remote = evaluate_over_mavlink(net, meta, mission, episodes=2, seed=10, batch=2, progress=False,
                                   virtual_camera=True)
    assert remote["outcome_per_episode"] == local["outcome_per_episode"], remote["reasons"]


def test_speed_changes_wall_time_not_the_flight():
    """--speed 20 against --speed 2 (a flight of ~80 s in ~40 s): the same physics and the same outcome."""
    flights = {s: fly("missions/D2.yaml", speed=s, seed=1, noise=True, log=quiet, plot=False,
                      config=FlyConfig(land=False)) for s in (2.0, 20.0)}
    slow, fast = flights[2.0], flights[20.0]
    assert slow.outcome == fast.outcome, [(f.outcome, f.reason, f.resends, f.lockstep_misses) for f in (slow, fast)]
    # the same decisions; the positions agree to millimetres, not bit for bit: the
    # take-off before offboard is not in lockstep, and when its command lands in vehicle time depends on the
    # wall clock's jitter times the speed (CI saw 4 mm at the first decision)
    assert [d["action"] for d in slow.decisions] == [d["action"] for d in fast.decisions], \
        [(f.resends, f.lockstep_misses) for f in (slow, fast)]
    gap = max(np.linalg.norm(np.subtract(a["pos_ned"], b["pos_ned"])) for a, b in zip(slow.decisions, fast.decisions))
    assert gap < 0.05 and slow.episode_return == pytest.approx(fast.episode_return, abs=0.5), gap


def test_ctrl_c_lands_the_vehicle(tmp_path):
    import signal
    import subprocess
    import sys
    # as at a terminal: a test run started in the background (``cmd &``) inherits SIGINT ignored, and a
    # Python started with SIGINT ignored never raises KeyboardInterrupt
    proc = subprocess.Popen([sys.executable, "-u", "-m", "agent.fly", "--mission", "missions/D1.yaml", "--speed", "4",
                             "--no-plot", "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if "the agent has control" in line:
            time.sleep(1.0)
            proc.send_signal(signal.SIGINT)
            break
    out, _ = proc.communicate(timeout=120)
    text = "".join(lines) + out
    assert proc.returncode == 1, text
    assert "D1: interrupted (Ctrl-C)" in text and "landed" in text.splitlines()[-2], text
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["outcome"] == "interrupted" and result["landed"]


def test_a_flight_killed_in_the_air_is_landed_by_the_failsafe_and_its_record_says_so(tmp_path):
    """agent.fly against ``sitl_bridge serve`` (as against a PX4), killed with SIGKILL in offboard: the
    autopilot's offboard-loss failsafe holds and then lands the vehicle, and the record left behind says
    the flight never ended (``in_flight``), with whole lines of what it flew."""
    import signal
    import subprocess
    import sys

    from sitl_bridge.testing.gcs import drain
    from sitl_bridge.testing.process import ServeProcess, serve_ports

    off, gcs_port, cam = serve_ports()
    with ServeProcess("--speed", "8", "--offboard-port", str(off), "--gcs-port", str(gcs_port),
                      "--camera-port", str(cam)) as serve:
        assert serve.ready.wait(60.0), serve.output()
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=246)
        proc = subprocess.Popen([sys.executable, "-u", "-m", "agent.fly", "--connect", f"udpin://127.0.0.1:{off}",
                                 "--camera", f"udp://127.0.0.1:{cam}", "--no-plot", "--out", str(tmp_path)],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            lines = []
            for line in proc.stdout:
                lines.append(line)
                if "the agent has control" in line:
                    time.sleep(1.5)
                    proc.kill()
                    break
            proc.wait(30)
            assert proc.returncode == -signal.SIGKILL, "".join(lines)
            drain(gcs)  # what piled up unread during the flight
            texts, landed, armed, seen_armed = [], False, True, False
            end = time.monotonic() + 60.0
            while (armed or not landed) and time.monotonic() < end:  # what the ground station sees now
                m = gcs.recv_match(type=["STATUSTEXT", "EXTENDED_SYS_STATE", "HEARTBEAT"], blocking=True, timeout=0.5)
                if m is None or m.get_srcSystem() != 1:
                    continue
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
                elif m.get_type() == "EXTENDED_SYS_STATE":
                    landed = m.landed_state == M.MAV_LANDED_STATE_ON_GROUND
                else:
                    armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                    seen_armed |= armed
            assert seen_armed, "the vehicle was not in the air when the flight was killed"
            assert landed and not armed, (texts, serve.output()[-2000:])
            assert any(t.startswith("Failsafe") for t in texts), texts
        finally:
            gcs.close()
            if proc.poll() is None:
                proc.kill()
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["outcome"] == "in_flight" and result["mission"] == "D1"
    rows = [json.loads(line) for line in (tmp_path / "flight.jsonl").read_text().splitlines()]
    assert any(r["mode"] == "OFFBOARD" for r in rows), rows[-3:]
    assert rows[-1]["pos_ned"][2] < -1.0  # the last thing it knew: in the air


def test_actions_are_decoded_within_the_autopilots_speed_limits():
    """The decoder clips to the lower of the autopilot's MPC_XY_VEL_MAX (read over the parameter protocol)
    and the limit the network was trained with, so what the agent believes it asked for is what is flown."""
    import io
    from dataclasses import replace

    cfg = loopback_config(speed=math.inf, lockstep=True, noise=False, params={"MPC_XY_VEL_MAX": 2.0})
    net, meta = load_model(JNN3D_MODEL)
    said, log = [], io.StringIO()
    with Bridge(cfg):
        link = VehicleLink(f"udpin://127.0.0.1:{cfg.offboard_port}")
        cam = DepthCamera(f"udp://127.0.0.1:{cfg.camera_port}")
        try:
            flight = Flight(replace(resolve_mission(cfg.mission), time_limit_steps=12), net, meta, link, cam,
                            FlyConfig(land=False, settle_alt_m=0.001, settle_speed_mps=0.001), log=said.append,
                            flight_log=log)
            result = flight.run()
        finally:
            link.close()
            cam.close()
    assert result.outcome == "timeout" and result.steps == 12
    assert flight.pilot.decoder.loop.MPC_XY_VEL_MAX == 2.0 and flight.pilot.decoder.loop.MPC_Z_VEL_MAX_UP == 3.0
    assert any("MPC_XY_VEL_MAX is 2 m/s, the network was trained at 5 m/s" in line for line in said)
    setpoints = [json.loads(line)["setpoint"] for line in log.getvalue().splitlines()]
    speeds = [math.hypot(sp[0], sp[1]) for sp in setpoints if sp is not None]
    assert speeds and max(speeds) <= 2.0 + 1e-6


class _Forward:
    """A network that always flies forward (the horizontal set's action 1), whatever it sees (``agent.policy``'s
    interface)."""

    def q_values(self, obs):
        return np.tile(np.float32([0.0, 1.0, 0.0]), (len(obs["image"]), 1))


SYS_STATUS = mavutil.mavlink.MAVLINK_MSG_ID_SYS_STATUS


def _fence_always_healthy(encode):
    """A SYS_STATUS encoder that never reports the geofence breached (as an autopilot that does not say)."""
    def sys_status(mav):
        msg = encode(mav)
        msg.onboard_control_sensors_health |= mavutil.mavlink.MAV_SYS_STATUS_GEOFENCE
        return msg
    return sys_status


HOUSE_AHEAD = "houses: [{north_m: 16, east_m: 0, length_m: 4, width_m: 12, height_m: 10}]"
FENCE_AHEAD = ("geofence: {north_min_m: -10, north_max_m: 12, east_min_m: -20, east_max_m: 20, "
               "alt_min_m: 1, alt_max_m: 12}")


@pytest.mark.parametrize("world, fence, outcome, fence_health", [
    ("", FENCE_AHEAD, "geofence", True), ("", FENCE_AHEAD, "geofence", False), (HOUSE_AHEAD, "", "collision", True)])
def test_the_flight_ends_on_mavlink_and_the_camera_stream_alone(tmp_path, world, fence, outcome, fence_health):
    """Flying straight north into the fence (north 12 m) or into a house (its wall at 14 m) with every
    STATUSTEXT of the autopilot suppressed: the outcome comes from standard MAVLink (positions, SYS_STATUS's
    geofence health, modes) or the camera stream's collision flag, never from the autopilot's wording.
    Without the geofence health bit (``fence_health`` False, as an autopilot that does not report it), the
    switch to hold at the fence is the autopilot's geofence."""
    (tmp_path / "w.yaml").write_text(f"name: w\n{world}\n")
    (tmp_path / "m.yaml").write_text("name: N\nworld: w.yaml\ndestination: {north_m: 8.0, east_m: -8.0}\n"
                                     f"time_limit_steps: 15\n{fence}\n")
    cfg = loopback_config(mission=str(tmp_path / "m.yaml"), speed=math.inf, lockstep=True, noise=False)
    _, meta = load_model(SHIPPED_MODEL)
    with Bridge(cfg) as bridge:
        texts = []
        for ap in bridge.autopilots:
            ap.statustext = lambda severity, text: texts.append(text)  # said, but never sent
            if not fence_health:
                encoders = ap.telemetry.encoders
                encoders[SYS_STATUS] = _fence_always_healthy(encoders[SYS_STATUS])
        link = VehicleLink(f"udpin://127.0.0.1:{cfg.offboard_port}")
        cam = DepthCamera(f"udp://127.0.0.1:{cfg.camera_port}")
        try:
            result = Flight(resolve_mission(cfg.mission), _Forward(), meta, link, cam, FlyConfig(land=False),
                            log=quiet).run()
        finally:
            link.close()
            cam.close()
    assert result.outcome == outcome, result.reason
    if outcome == "geofence":
        assert ("SYS_STATUS" in result.reason) == fence_health, result.reason
    said = "Geofence" if outcome == "geofence" else "Collision"
    assert any(said in t for t in texts), texts  # the bridge did say it
    assert not link.telemetry.statustexts  # and none of it reached the agent
    north = max(p[0] for p in result.path_ned)
    # towards the line and held short of it (the autopilot predicts the breach), or up to the wall at 14 m
    assert (6.0 < north < 12.0) if outcome == "geofence" else (12.0 < north < 14.0), north


def test_a_virtual_camera_delivers_as_the_stream_does():
    """D1 with the depth rendered by the agent from the pose the autopilot reports, against a bridge that
    sends no stream (as a real PX4 has none): the in-process episode's actions and outcome, as the stream's
    flight has them (``test_same_model_mission_seed_in_process_and_over_mavlink``)."""
    outcome, actions, path, ret = in_process("missions/D1.yaml", seed=0, noise=False)
    flight = fly("missions/D1.yaml", camera="virtual", speed=math.inf, seed=0, noise=False, log=quiet, plot=False,
                 config=FlyConfig(land=False))
    assert flight.outcome == outcome == "success", flight.reason
    assert [d["action"] for d in flight.decisions] == actions and flight.lockstep_misses == 0
    gap = np.linalg.norm(np.array([d["pos_ned"] for d in flight.decisions]) - path[:len(actions)], axis=1)
    assert gap.max() < 1.0, gap
    assert flight.episode_return == pytest.approx(ret, abs=1.0)


def test_a_virtual_house_over_an_empty_field_ends_the_flight_as_a_collision(tmp_path):
    """The autopilot flies over an empty field; the agent's camera sees (and meets) a house that only its
    virtual world has: the flight ends as a collision there, with the vehicle unharmed."""
    (tmp_path / "field.yaml").write_text("name: field\n")
    (tmp_path / "street.yaml").write_text(f"name: street\n{HOUSE_AHEAD}\n")
    mission = "name: N\nworld: {}\ndestination: {{north_m: 8.0, east_m: -8.0}}\ntime_limit_steps: 15\n"
    (tmp_path / "field_m.yaml").write_text(mission.format("field.yaml"))
    (tmp_path / "street_m.yaml").write_text(mission.format("street.yaml"))
    cfg = loopback_config(mission=str(tmp_path / "field_m.yaml"), speed=math.inf, lockstep=True, noise=False,
                          camera_stream=False)
    street = resolve_mission(tmp_path / "street_m.yaml")
    _, meta = load_model(SHIPPED_MODEL)
    with Bridge(cfg) as bridge:
        link = VehicleLink(f"udpin://127.0.0.1:{cfg.offboard_port}")
        cam = VirtualCamera(link, load_mission_world(street), CameraModel(max_range_m=street.depth_max_m))
        try:
            result = Flight(street, _Forward(), meta, link, cam, FlyConfig(land=False), log=quiet).run()
        finally:
            link.close()
        assert not bridge.autopilots[0].crashed and bridge.autopilots[0].armed  # nothing real was hit
    assert result.outcome == "collision" and "virtual world" in result.reason, result.reason
    assert 12.5 < max(p[0] for p in result.path_ned) < 14.5  # at the virtual wall (14 m)


def test_a_failed_flight_can_hold_in_the_air_and_the_next_flight_starts_from_there():
    """``FlyConfig(land_failed=False)``: a flight that times out leaves the vehicle holding in the air, armed;
    the next flight, finding it in the air, skips arming and take-off and flies from where it holds (as
    ``agent.serve`` brings a failed delivery home)."""
    from dataclasses import replace

    from sim.mission import Destination, Start
    cfg = loopback_config(speed=math.inf, lockstep=True, noise=False)
    net, meta = load_model(SHIPPED_MODEL)
    d1 = resolve_mission(cfg.mission)
    said = []
    with Bridge(cfg):
        link = VehicleLink(f"udpin://127.0.0.1:{cfg.offboard_port}")
        cam = DepthCamera(f"udp://127.0.0.1:{cfg.camera_port}")
        try:
            quiet_settle = dict(settle_alt_m=0.001, settle_speed_mps=0.001)
            failed = Flight(replace(d1, time_limit_steps=5), net, meta, link, cam,
                            FlyConfig(land_failed=False, **quiet_settle), log=said.append).run()
            held = link.telemetry
            assert failed.outcome == "timeout" and failed.holding and not failed.landed
            link.until(lambda: held.mode == FlightMode.HOLD, 5.0, "the vehicle in hold")
            assert held.armed and -held.local.z > 4.0, held.local
            where = failed.path_ned[-1]
            back = replace(d1, name="back", start=Start(where[0], where[1], 0.0),
                           destination=Destination(d1.start.north_m, d1.start.east_m))
            home = Flight(back, net, meta, link, cam, FlyConfig(**quiet_settle), log=said.append).run()
        finally:
            link.close()
            cam.close()
    assert home.outcome == "success" and home.landed, home.reason
    assert any("in the air already" in line for line in said) and sum("taking off" in line for line in said) == 1
    assert sum("Armed by external command" in line for line in said) == 1, said  # armed once, for both flights


def test_a_flight_holds_for_traffic_up_high_and_comes_back_down_before_its_agent_decides_again():
    """``Flight(traffic=...)``, as a fleet's dispatcher gives way (``agent.fleet.Fleet.advise``): asked at each
    decision, a hold at 8.5 m for six of them climbs the vehicle there, deciding nothing and counting no step of the
    time limit; released, it comes down to the cruise altitude before the agent decides again, and delivers. The
    traffic is told when the agent's loop ends."""
    cfg = loopback_config(speed=math.inf, lockstep=True, noise=False)
    net, meta = load_model(SHIPPED_MODEL)
    asked = []

    def traffic(pos_ned):
        asked.append(None if pos_ned is None else np.array(pos_ned))
        return 8.5 if 3 <= len(asked) <= 8 else None
    said = []
    with Bridge(cfg):
        link = VehicleLink(f"udpin://127.0.0.1:{cfg.offboard_port}")
        cam = DepthCamera(f"udp://127.0.0.1:{cfg.camera_port}")
        try:
            result = Flight(resolve_mission(cfg.mission), net, meta, link, cam,
                            FlyConfig(settle_alt_m=0.001, settle_speed_mps=0.001), log=said.append,
                            traffic=traffic).run()
        finally:
            link.close()
            cam.close()
    assert result.outcome == "success" and result.landed, result.reason
    assert asked[-1] is None and all(p is not None for p in asked[:-1])
    alts = [-p[2] for p in asked[:-1]]
    assert max(alts[2:9]) > 7.5, alts[:12]  # it climbed while it held
    assert result.held_for_traffic > 6 and "holding for traffic at 8.5 m" in said  # and held on the way down
    assert all(-d["pos_ned"][2] < 5.0 + 0.5 for d in result.decisions), [d["pos_ned"] for d in result.decisions]
    assert result.steps == len(result.decisions) == len(asked) - 1 - result.held_for_traffic


def test_a_vehicle_that_never_becomes_armable_is_said_why():
    """``wait_health`` timing out names what its telemetry says: the health bits that fail, the autopilot's system
    state and mode, its last STATUSTEXT (a companion started beside a crashed vehicle says so)."""
    from agent.vehicle_link import LinkError
    link = VehicleLink("udpin://127.0.0.1:0")
    try:
        t = link.telemetry
        t.sys_status = link.mav.sys_status_encode(0, 0, M.MAV_SYS_STATUS_SENSOR_GPS, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0)
        t.heartbeat = link.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                                M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(FlightMode.LAND),
                                                M.MAV_STATE_EMERGENCY, 3)
        t.statustexts.append((M.MAV_SEVERITY_CRITICAL, "Crash detected"))
        with pytest.raises(LinkError) as e:
            link.wait_health(0.2)
        said = str(e.value)
        assert "pre-arm check not healthy" in said and "GPS" not in said and "no LOCAL_POSITION_NED" in said, said
        assert "system status MAV_STATE_EMERGENCY, mode LAND" in said and "'Crash detected'" in said, said
    finally:
        link.close()
