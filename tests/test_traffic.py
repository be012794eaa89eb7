"""Moving obstacles (``sim.traffic``, a mission's ``traffic`` block): seen by the camera, met by the drone, the
same for the same seed."""

from __future__ import annotations

import numpy as np
import pytest

from sim.camera import CameraModel, render_depth
from sim.mission import MissionError, Traffic
from sim.mission_loader import load_mission
from sim.traffic import (
    CAR,
    CAR_SIZE_M,
    DRONE,
    PERSON,
    place_traffic,
    plan_traffic,
    traffic_positions,
    with_traffic,
)
from sim.world import LABEL_ID
from sim.world_loader import load_world

STREET = "name: one street\nstreets: [{name: Long Street, from_m: [0, 0], to_m: [100, 0], width_m: 8}]\n"


def _street(tmp_path):
    path = tmp_path / "street.yaml"
    path.write_text(STREET)
    return path, load_world(str(path))


def test_cars_drive_their_lanes_to_the_end_and_back_the_same_for_the_same_key(tmp_path):
    _, world = _street(tmp_path)
    plan = plan_traffic(world, Traffic(cars=5, people=3), key=7)
    assert len(plan) == 8 and plan.is_car.sum() == 5
    track = np.array([traffic_positions(plan, t) for t in np.arange(0.0, 120.0, 0.5)])  # (T, M, 2)
    assert np.all((track[..., 0] >= -1e-9) & (track[..., 0] <= 100.0 + 1e-9))  # along the street, never beyond
    lanes = np.abs(track[:, plan.is_car, 1])
    assert np.allclose(lanes, 2.0)  # a quarter of the width from the centre line
    assert np.allclose(np.abs(track[:, ~plan.is_car, 1]), 4.0 - 0.8)  # people: the edges
    speed = np.linalg.norm(np.diff(track, axis=0), axis=2) / 0.5
    assert np.all(speed.max(axis=0)[plan.is_car] <= 6.0 + 1e-6) and np.all(speed.max(axis=0)[plan.is_car] >= 2.0 - 1e-6)
    again = plan_traffic(world, Traffic(cars=5, people=3), key=7)
    assert np.array_equal(traffic_positions(again, 33.3), traffic_positions(plan, 33.3))
    other = plan_traffic(world, Traffic(cars=5, people=3), key=8)
    assert not np.allclose(traffic_positions(other, 33.3), traffic_positions(plan, 33.3))


def test_the_camera_sees_a_car_pass_and_the_world_keeps_its_fixed_objects(tmp_path):
    """A camera 1 m up on the kerb, looking across the street: the car's side fills its middle column while the
    car passes in front of it, and the street is empty there before and after."""
    _, world = _street(tmp_path)
    plan = plan_traffic(world, Traffic(cars=1, car_speed_mps=(4.0, 4.0)), key=3)
    moving = with_traffic(world, plan)
    rows = slice(world.size, moving.size)
    assert moving.size == world.size + 1 and moving.label[-1] == LABEL_ID["car"]
    lane_e = traffic_positions(plan, 0.0)[0, 1]
    eye_e = -6.0 if lane_e > 0 else 6.0
    pos, yaw = np.array([[50.0, eye_e, -1.0]]), np.array([np.pi / 2 if eye_e < 0 else -np.pi / 2])
    camera = CameraModel()
    seen = []
    for t in np.arange(0.0, 60.0, 0.25):
        place_traffic(moving, rows, plan, t)
        depth = render_depth(moving, pos, yaw, camera)[0]
        car_n = traffic_positions(plan, t)[0, 0]
        seen.append((abs(car_n - 50.0), float(depth[camera.band_rows // 2, camera.width // 2])))
    side = abs(lane_e - eye_e) - CAR_SIZE_M[1] / 2
    in_front = [d for off, d in seen if off < 1.0]
    away = [d for off, d in seen if off > 10.0]
    assert in_front and away
    assert all(d == pytest.approx(side, abs=0.05) for d in in_front), (side, in_front)
    assert all(d > side + 2.0 for d in away)
    assert np.array_equal(moving.params[: world.size], world.params)  # the fixed world is untouched


def test_in_the_environment_a_drone_low_in_a_lane_meets_a_car_the_same_way_for_the_same_seed(tmp_path):
    """A mission flown 1.2 m up (under a car's roof) along the lane of a street with cars: the episode ends in a
    collision, at the same step for the same seed; without the traffic it does not."""
    from sim.env import DeliveryVecEnv
    path, _ = _street(tmp_path)
    mission = tmp_path / "m.yaml"
    mission.write_text(f"name: lane\nworld: {path.name}\nstart: {{north_m: 5, east_m: 2, yaw_deg: 0}}\n"
                       "destination: {north_m: 95, east_m: 2}\ncruise_alt_m: 1.2\ntime_limit_steps: 60\n"
                       "geofence: {north_min_m: -10, north_max_m: 110, east_min_m: -10, east_max_m: 10, "
                       "alt_min_m: 0.5, alt_max_m: 12}\ntraffic: {cars: 4, car_speed_mps: [3, 6]}\n")

    def episodes(path_, seed):
        env = DeliveryVecEnv(num_envs=3, mission=str(path_), state="jnn3d", actions="horizontal")
        env.reset(seed=seed)
        ends = [None] * 3
        for step in range(60):
            _, _, term, trunc, info = env.step(np.ones(3, dtype=np.int64))  # straight on along the lane
            for i in np.flatnonzero((term | trunc) & np.array([e is None for e in ends])):
                ends[i] = (step, info["outcome"][i])
            if all(e is not None for e in ends):
                break
        return ends
    first = episodes(mission, 11)
    assert any(outcome == "collision" for _, outcome in first), first
    assert episodes(mission, 11) == first
    calm = tmp_path / "calm.yaml"
    calm.write_text(mission.read_text().replace("traffic: {cars: 4, car_speed_mps: [3, 6]}", ""))
    assert all(outcome != "collision" for _, outcome in episodes(calm, 11))


def test_drones_fly_down_the_streets_at_their_heights_and_leave_the_cars_and_people_where_they_were(tmp_path):
    """Other delivery drones (``traffic: {drones: N}``): each within a quarter of the street's width of its centre
    line, at a height within ``drone_alt_m``, at a speed within ``drone_speed_mps``, the same for the same key; a
    mission's cars and people are where they were without them. The camera at a drone's height, looking down the
    street from 10 m behind it, sees its body at its range; and the world labels it ``drone`` (what a collision hit)."""
    _, world = _street(tmp_path)
    plain = plan_traffic(world, Traffic(cars=2, people=2), key=5)
    plan = plan_traffic(world, Traffic(cars=2, people=2, drones=6, drone_speed_mps=(1.0, 3.0),
                                       drone_alt_m=(4.0, 6.0)), key=5)
    assert len(plan) == 10 and list(plan.mover) == [CAR] * 2 + [PERSON] * 2 + [DRONE] * 6
    assert np.array_equal(traffic_positions(plan, 12.5)[:4], traffic_positions(plain, 12.5))
    drones = plan.mover == DRONE
    track = np.array([traffic_positions(plan, t) for t in np.arange(0.0, 200.0, 0.5)])[:, drones]
    assert np.all(np.abs(track[..., 1]) <= 2.0 + 1e-9) and np.ptp(track[0, :, 1]) > 0.0  # within the middle half
    speed = np.linalg.norm(np.diff(track, axis=0), axis=2) / 0.5
    assert np.all((speed.max(axis=0) <= 3.0 + 1e-6) & (speed.max(axis=0) >= 1.0 - 1e-6))
    assert np.all((plan.alt_m[drones] >= 4.0) & (plan.alt_m[drones] <= 6.0)) and np.all(plan.alt_m[~drones] == 0.0)
    moving = with_traffic(world, plan)
    assert list(moving.label[world.size:]) == [LABEL_ID["car"]] * 2 + [LABEL_ID["person"]] * 2 + [LABEL_ID["drone"]] * 6
    one = plan_traffic(world, Traffic(drones=1, drone_speed_mps=(2.0, 2.0), drone_alt_m=(5.0, 5.0)), key=9)
    seen = with_traffic(world, one, 10.0)
    (north, east), = traffic_positions(one, 10.0)
    camera = CameraModel()
    depth = render_depth(seen, np.array([[north + 10.0, east, -5.0]]), np.array([np.pi]), camera)[0]
    assert float(depth[camera.band_rows // 2, camera.width // 2]) == pytest.approx(10.0 - 0.5, abs=0.1)  # its nose
    assert float(render_depth(world, np.array([[north + 10.0, east, -5.0]]), np.array([np.pi]), camera)[0][
        camera.band_rows // 2, camera.width // 2]) > 15.0  # without it: the empty street


def test_in_the_environment_a_drone_flown_down_a_street_of_drones_hits_one_and_says_so(tmp_path):
    """Straight down a street at the cruise altitude among other drones at that height: episodes end in collisions
    with what the environment names ``drone`` (``collided_with``; a suite counts them apart), the same for the same
    seed."""
    from sim.env import DeliveryVecEnv
    path, _ = _street(tmp_path)
    mission = tmp_path / "m.yaml"
    mission.write_text(f"name: lane\nworld: {path.name}\nstart: {{north_m: 5, east_m: 0, yaw_deg: 0}}\n"
                       "destination: {north_m: 95, east_m: 0}\ncruise_alt_m: 5\ntime_limit_steps: 60\n"
                       "geofence: {north_min_m: -10, north_max_m: 110, east_min_m: -10, east_max_m: 10, "
                       "alt_min_m: 0.5, alt_max_m: 12}\ntraffic: {drones: 8, drone_alt_m: [5, 5]}\n")

    def hits(seed):
        env = DeliveryVecEnv(num_envs=4, mission=str(mission), state="jnn3d", actions="horizontal")
        env.reset(seed=seed)
        ends = [None] * 4
        for step in range(60):
            _, _, term, trunc, info = env.step(np.ones(4, dtype=np.int64))
            for i in np.flatnonzero((term | trunc) & np.array([e is None for e in ends])):
                ends[i] = (step, info["outcome"][i], info["collided_with"][i])
            if all(e is not None for e in ends):
                break
        return ends
    first = hits(3)
    assert any(outcome == "collision" and what == "drone" for _, outcome, what in first), first
    assert hits(3) == first


def test_a_traffic_block_is_checked(tmp_path):
    path = tmp_path / "m.yaml"
    for bad, field in (("{cars: -1}", "traffic.cars"), ("{walk_speed_mps: [2, 1]}", "traffic.walk_speed_mps"),
                       ("{bikes: 2}", "bikes"), ("{drones: 201}", "traffic.drones"),
                       ("{drone_alt_m: [0, 5]}", "traffic.drone_alt_m")):
        path.write_text(f"name: T\ndestination: {{north_m: 30, east_m: 0}}\ntraffic: {bad}\n")
        with pytest.raises(MissionError, match=field):
            load_mission(path)


def test_the_bridge_moves_its_traffic_on_its_own_clock(tmp_path):
    """``sitl_bridge`` with a mission that has traffic: the movers are in the world its camera and collision
    check use, each where the plan puts it at the bridge's time."""
    import time

    from sitl_bridge import Bridge
    from sitl_bridge.ports import loopback_config
    path, _ = _street(tmp_path)
    mission = tmp_path / "m.yaml"
    mission.write_text(f"name: lane\nworld: {path.name}\nstart: {{north_m: 5, east_m: -6, yaw_deg: 0}}\n"
                       "destination: {north_m: 95, east_m: -6}\n"
                       "geofence: {north_min_m: -10, north_max_m: 110, east_min_m: -10, east_max_m: 10, "
                       "alt_min_m: 0.5, alt_max_m: 12}\ntraffic: {cars: 3, people: 2}\n")
    cfg = loopback_config(mission=str(mission), speed=8.0, noise=False)
    with Bridge(cfg) as bridge:
        plan, rows = bridge.traffic
        assert len(plan) == 5 and rows.stop == bridge.world.size
        first = bridge.world.params[rows, :2].copy()
        time.sleep(1.0)
    now = bridge.world.params[rows, :2]  # stopped: the last tick placed them half a tick before its end
    assert not np.allclose(first, now)
    assert np.allclose(now, traffic_positions(plan, (bridge.now_us - bridge.tick_us / 2) / 1e6))
