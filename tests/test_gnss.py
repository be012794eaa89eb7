"""GNSS error (``sim.gnss``, a mission's ``gnss`` block): what the drone knows of where it is, in the environments,
over MAVLink, and what the flight code does when the fix is lost."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.gnss import FIX_PERIOD_S, GnssTrack, gnss_keys, random_outages
from sim.mission import Gnss, MissionError, Outage
from sim.mission_loader import load_mission, resolve_mission

KEYS = gnss_keys(np.arange(1, 201, dtype=np.uint64))


def _errors(spec: Gnss, keys=KEYS, seconds: float = 60.0) -> np.ndarray:
    """(fixes, vehicles, 3) known minus true positions of still vehicles at the origin, every fix."""
    track = GnssTrack(spec, keys)
    truth = np.zeros((len(keys), 3))
    return np.array([track.measure(truth, np.full(len(keys), k * FIX_PERIOD_S))[0]
                     for k in range(int(seconds / FIX_PERIOD_S))])


def test_the_error_has_the_spread_the_mission_gives_and_the_same_key_gives_the_same_error():
    spec = Gnss(horizontal_std_m=0.5, vertical_std_m=0.8, bias_std_m=1.5, bias_tau_s=30.0)
    err = _errors(spec)
    bias_and_noise = math.hypot(0.5, 1.5)  # the bias is stationary from the first fix
    assert err[:, :, 0].std() == pytest.approx(bias_and_noise, rel=0.1)
    assert err[:, :, 2].std() == pytest.approx(math.hypot(0.8, 0.75), rel=0.1)
    step = np.diff(err[:, :, 0], axis=0)  # fix to fix: the white noise (the bias hardly moves in 0.2 s)
    assert step.std() == pytest.approx(math.sqrt(2) * 0.5, rel=0.1)
    assert np.array_equal(err, _errors(spec))  # the same keys, the same errors
    other = _errors(spec, gnss_keys(np.arange(1001, 1201, dtype=np.uint64)))
    assert not np.allclose(err, other)
    # stepped in bigger strides (one environment step a second) it meets the same fixes
    track = GnssTrack(spec, KEYS)
    once = track.measure(np.zeros((len(KEYS), 3)), np.full(len(KEYS), 10.0))[0]
    assert np.array_equal(once, err[int(round(10.0 / FIX_PERIOD_S))])


def test_in_an_outage_the_position_holds_its_last_value_and_there_is_no_fix():
    spec = Gnss(horizontal_std_m=0.3, outages=(Outage(2.0, 1.5),))
    track = GnssTrack(spec, KEYS[:2])
    seen = []
    for k in range(25):
        t = k * FIX_PERIOD_S
        truth = np.array([[t * 4.0, 0.0, -5.0]] * 2)  # flying north at 4 m/s
        pos, fix = track.measure(truth, np.full(2, t))
        seen.append((t, pos[0, 0], fix[0]))
    before = [p for t, p, f in seen if t < 2.0][-1]
    during = [(p, f) for t, p, f in seen if 2.0 <= t < 3.5]
    assert during and all(p == before and not f for p, f in during)
    after = [(p, f) for t, p, f in seen if t >= 3.5]
    assert all(f for _, f in after) and after[0][0] > before + 4.0


def test_random_outages_come_at_their_rate_from_the_key_alone():
    spec = Gnss(outage_rate_per_min=2.0, outage_duration_s=(1.0, 3.0))
    drawn = [random_outages(spec, int(k), 600.0) for k in KEYS]
    per_minute = np.mean([len(d) for d in drawn]) / 10.0
    assert 1.6 < per_minute < 2.2  # a gap of 30 s on average plus the outage itself
    assert all(1.0 <= d <= 3.0 for one in drawn for _, d in one)
    assert drawn == [random_outages(spec, int(k), 600.0) for k in KEYS]


def test_a_mission_gnss_block_is_checked(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("name: G\ndestination: {north_m: 30, east_m: 0}\n"
                    "gnss: {horizontal_std_m: 0.4, bias_std_m: 1.0, outages: [{start_s: 5, duration_s: 2}]}\n")
    m = load_mission(path)
    assert m.gnss.outages == (Outage(5.0, 2.0),) and m.gnss.active
    for bad, field in (("{horizontal_std_m: -1}", "gnss.horizontal_std_m"),
                       ("{outages: [{start_s: 1, duration_s: 0}]}", "duration_s"),
                       ("{outage_duration_s: [3, 1]}", "gnss.outage_duration_s"), ("{drift: 1}", "drift")):
        path.write_text(f"name: G\ndestination: {{north_m: 30, east_m: 0}}\ngnss: {bad}\n")
        with pytest.raises(MissionError, match=field):
            load_mission(path)


def test_the_environment_observes_the_known_position_and_judges_the_true_one():
    """With an outage from 3 s to 7 s the observation's position holds while the vehicle flies on; the judge's
    (``info["pos_ned"]``) is the truth throughout, and the known height is the true one (the barometer's)."""
    from sim.env import DeliveryVecEnv
    base = resolve_mission("missions/D1.yaml")
    mission = dataclasses.replace(base, gnss=Gnss(horizontal_std_m=0.3, bias_std_m=1.0, outages=(Outage(3.0, 4.0),)))
    env = DeliveryVecEnv(num_envs=2, mission=mission, state="jnn3d", actions="horizontal")
    env.reset(seed=3)
    rows = []
    for _ in range(9):
        _, _, _, _, info = env.step(np.ones(2, dtype=np.int64))  # forward
        rows.append((info["pos_ned"][0].copy(), env.known_pos_ned[0].copy()))
    truths, known = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    assert np.array_equal(known[:, 2], truths[:, 2])
    held = known[3:6]  # steps 4, 5, 6: flight times 4-6 s, inside the outage
    assert np.all(held[:, :2] == known[2, :2]) and np.linalg.norm(truths[5, :2] - truths[2, :2]) > 6.0
    assert 0.1 < np.linalg.norm(known[0, :2] - truths[0, :2]) < 6.0  # an error, of about the bias
    quiet = DeliveryVecEnv(num_envs=2, mission=base, state="jnn3d", actions="horizontal")
    quiet.reset(seed=3)
    quiet.step(np.ones(2, dtype=np.int64))
    assert np.array_equal(quiet.known_pos_ned, quiet.vehicle.pos_ned)  # no gnss block: the truth


# ---------------------------------------------------------------------- over MAVLink
OUTAGE_MISSION = ("name: G\ndestination: {north_m: 137.0, east_m: -48.0}\n"
                  "gnss: {horizontal_std_m: 0.2, bias_std_m: 1.0, outages: [{start_s: 30, duration_s: 6}]}\n")


def test_over_mavlink_an_outage_shows_in_gps_raw_int_and_the_flight_lands_with_the_reason(tmp_path):
    """The generalist flies D1 with a GNSS bias and an outage of 6 s, 30 s after arming: the autopilot reports
    the error in its positions (LOCAL_POSITION_NED off the truth, its height the truth's) and accuracy in
    GPS_RAW_INT; at the outage GPS_RAW_INT says NO_FIX (fix type 1) at once; the agent holds, and after
    ``GNSS_LOSS_LIMIT_S`` the flight ends with that reason and the vehicle lands where it is. (Landing where it
    is lands on whatever is below: with the outage at 25 s that landing crashed.)"""
    from agent.checkpoint import load_model
    from agent.flight.config import SHIPPED_MODEL, FlyConfig
    from agent.flight.flight import GNSS_LOSS_LIMIT_S, Flight
    from agent.vehicle_link import DepthCamera, VehicleLink
    from sitl_bridge import Bridge
    from sitl_bridge.ports import loopback_config
    (tmp_path / "m.yaml").write_text(OUTAGE_MISSION)
    cfg = loopback_config(mission=str(tmp_path / "m.yaml"), speed=math.inf, lockstep=True, noise=False)
    net, meta = load_model(SHIPPED_MODEL)
    raw = []
    with Bridge(cfg) as bridge:
        ap = bridge.autopilots[0]
        link = VehicleLink(f"udpin://127.0.0.1:{cfg.offboard_port}")
        cam = DepthCamera(f"udp://127.0.0.1:{cfg.camera_port}")

        def watch(msg):
            if msg.get_type() == "GPS_RAW_INT":
                raw.append((msg.time_usec, msg.fix_type, msg.h_acc))
        try:
            flight = Flight(resolve_mission(cfg.mission), net, meta, link, cam, FlyConfig(), log=lambda text: None)
            seen = flight._on_message

            def both(msg):
                watch(msg)
                seen(msg)
            link.on_message = both
            result = flight.run()
        finally:
            link.close()
            cam.close()
        armed_us = ap.armed_us
        known_end, true_end = ap.pos.copy(), ap.true_pos.copy()
    assert result.outcome == "failsafe" and "no GNSS fix" in result.reason and result.landed, result.reason
    lost = [t for t, fix, _ in raw if fix == 1]
    assert lost and (lost[0] - armed_us) / 1e6 == pytest.approx(30.0, abs=0.25)  # at once
    ended_s = result.flight_time_s
    assert ended_s > 0 and GNSS_LOSS_LIMIT_S <= (raw[-1][0] - lost[0]) / 1e6
    assert result.held_without_fix >= 3  # the steps of the outage before the flight ended
    assert all(h == round(math.hypot(0.2, 1.0) * 1000) for _, fix, h in raw if fix == 3)
    assert known_end[2] == true_end[2]  # the height the autopilot knows is the barometer's: the truth
    assert 0.1 < np.linalg.norm(known_end[:2] - true_end[:2]) < 5.0  # north and east carry the error


def test_over_mavlink_a_short_outage_is_ridden_out_holding_where_it_is(tmp_path):
    """An outage of 3 s, shorter than ``GNSS_LOSS_LIMIT_S``: the agent decides nothing while the fix is lost, holds
    the vehicle, and delivers once it is back."""
    from agent.checkpoint import load_model
    from agent.flight.config import SHIPPED_MODEL
    from agent.flight.embedded import fly_many
    from agent.flight.flight import GNSS_LOSS_LIMIT_S
    (tmp_path / "m.yaml").write_text(OUTAGE_MISSION.replace("duration_s: 6", "duration_s: 3"))
    assert 3.0 < GNSS_LOSS_LIMIT_S
    net, meta = load_model(SHIPPED_MODEL)
    result = fly_many(resolve_mission(tmp_path / "m.yaml"), net, meta, 0, 1, noise=False)[0]
    assert result.outcome == "success", result.reason
    assert result.held_without_fix >= 2  # steps of 1 s within the 3 s outage
    t_ms = np.array([d["time_boot_ms"] for d in result.decisions])
    assert np.diff(t_ms).max() >= 1000 * (result.held_without_fix + 1) - 1  # no decision in the outage
