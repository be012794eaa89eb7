"""Task pools: each vehicle of a batch on its own task -- a procedural world, a start on its streets, an address."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.addresses import addresses_of
from sim.camera import render_depth
from sim.config import ConfigError
from sim.dynamics import EVENT_COLLISION, Setpoint, VehicleState, VelocityLoop, fly
from sim.env import DeliveryVecEnv
from sim.geometry import nearest_obstacle
from sim.mission_loader import resolve_mission
from sim.observe import build_scalars
from sim.tasks import START_CLEARANCE_M, TaskPool, parse_world_range, parse_worlds, pool_world
from sim.world import stack_worlds
from sim.world_loader import load_mission_world, load_world

POOL = TaskPool(worlds="procedural:0-19", distance_m=(20.0, 80.0))


def test_each_vehicle_of_a_stack_sees_and_hits_its_own_world_alone():
    built_in, generated = load_world("neighborhood"), load_world("procedural:5")
    stack, spans = stack_worlds([built_in, generated])
    assert spans.tolist() == [[0, built_in.size], [built_in.size, built_in.size + generated.size]]
    pos = np.array([[0.0, 0.0, -5.0], [0.0, 0.0, -5.0], [60.0, -20.0, -5.0], [60.0, -20.0, -5.0]])
    yaw = np.array([0.0, 0.0, 1.5, 1.5])
    span = spans[[0, 1, 0, 1]]
    stacked = render_depth(stack, pos, yaw, span=span)
    for n, world in enumerate([built_in, generated, built_in, generated]):
        np.testing.assert_array_equal(stacked[n], render_depth(world, pos[n:n + 1], yaw[n:n + 1])[0])
    assert not np.array_equal(stacked[0], stacked[1])  # the two worlds do differ here

    # a vehicle flying into a house of one world collides there and flies on in the other
    house = generated.spec.houses[0]
    start = np.array([[house.north_m, house.east_m - house.width_m / 2 - 3.0, -2.0]] * 2)
    state = VehicleState.hovering(start, np.zeros(2))
    push = Setpoint(np.tile([0.0, 3.0, 0.0], (2, 1)), np.zeros(2), np.full(2, -2.0), np.ones(2, dtype=bool))
    far = np.array([-1e4, -1e4, -1e4, 1e4, 1e4, 1e4])
    event, _, _ = fly(state, push, 2.0, VelocityLoop(), stack, active=np.ones(2, bool), wind_ned=np.zeros(3),
                      radius_m=0.4, fence_ned=far, span=spans[[1, 0]])
    alone, _, _ = fly(VehicleState.hovering(start[:1], np.zeros(1)), Setpoint(push.vel_ned[:1], push.yaw_rate_rps[:1],
                      push.z_ned[:1], push.z_hold[:1]), 2.0, VelocityLoop(), built_in, active=np.ones(1, bool),
                      wind_ned=np.zeros(3), radius_m=0.4, fence_ned=far)
    assert event[0] == EVENT_COLLISION
    assert event[1] == alone[0]


def test_a_span_outside_the_world_is_refused():
    world = load_world("procedural:1")
    with pytest.raises(ValueError, match="span rows"):
        render_depth(world, np.zeros((1, 3)) - 5.0, np.zeros(1), span=np.array([[0, world.size + 1]]))
    with pytest.raises(ValueError, match=r"span must be \(1, 2\)"):
        render_depth(world, np.zeros((1, 3)) - 5.0, np.zeros(1), span=np.array([0, world.size]))


@pytest.mark.parametrize("ref", [f"procedural:{seed}" for seed in range(0, 40, 3)]
                         + [f"town:{seed}" for seed in range(1, 60, 4)])
def test_tasks_start_clear_on_a_street_and_deliver_to_an_address_inside_their_fence(ref):
    base = resolve_mission("D1")
    rng = np.random.default_rng(int(ref.split(":")[1]))
    pool = TaskPool(worlds=ref, distance_m=(20.0, 150.0))
    for _ in range(5):
        task = pool.draw(base, rng)
        world = load_mission_world(task)
        assert task.world == ref
        address = next(a for a in addresses_of(world) if a.name == task.destination.address)
        assert (address.north_m, address.east_m) == (task.destination.north_m, task.destination.east_m)
        d = math.hypot(task.destination.north_m - task.start.north_m, task.destination.east_m - task.start.east_m)
        assert 20.0 <= d <= 150.0
        clearance, _ = nearest_obstacle(world.kind, world.params, task.start.north_m, task.start.east_m,
                                        -base.cruise_alt_m)
        assert clearance > START_CLEARANCE_M
        on_street = [s for s in world.spec.streets
                     if _distance_to_segment((task.start.north_m, task.start.east_m),
                                             s.from_m, s.to_m) <= s.width_m / 2]
        assert on_street, f"start {task.start} is on no street"
        fence = task.geofence
        assert fence.contains(task.start.north_m, task.start.east_m, base.cruise_alt_m)
        assert fence.contains(task.destination.north_m, task.destination.east_m)
        for h in world.spec.houses:
            assert fence.contains(h.north_m, h.east_m)


def _distance_to_segment(p, a, b) -> float:
    p, a, b = (np.asarray(x, float) for x in (p, a, b))
    s = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(a + s * (b - a) - p))


def test_the_same_seed_draws_the_same_tasks_and_vehicle_zero_replays_the_single_env():
    def run(n):
        env = DeliveryVecEnv(n, "D1", state="jnn2d", tasks=POOL)
        obs, info = env.reset(seed=11)
        names, images = [info["task"][0]], [obs["image"][0]]
        for _ in range(60):
            obs, *_, info = env.step(np.full(n, 1))  # always forward: episodes end and restart
            names.append(info["task"][0])
            images.append(obs["image"][0])
        return names, np.stack(images)

    single, batch = run(1), run(3)
    assert single[0] == batch[0]
    np.testing.assert_array_equal(single[1], batch[1])
    assert len(set(single[0])) > 1, "a new episode draws a new task"
    assert run(1)[0] == single[0]


def test_each_vehicle_observes_its_own_goal_and_fence():
    env = DeliveryVecEnv(4, "D1", state="jnn2d", tasks=POOL)
    obs, info = env.reset(seed=3)
    assert len(set(info["task"])) == 4
    for i, task in enumerate(env.missions):
        goal = np.array([[task.destination.north_m, task.destination.east_m, -task.cruise_alt_m]])
        want = build_scalars("jnn2d", env.vehicle.pos_ned[i:i + 1], env.vehicle.yaw_rad[i:i + 1], goal,
                             task.geofence.box_ned())
        np.testing.assert_allclose(obs["scalars"][i], want[0], atol=1e-6)
        assert env.judge.goal_ned[i].tolist() == goal[0].tolist()


def test_an_episode_of_a_pool_ends_as_the_world_and_fence_say():
    env = DeliveryVecEnv(2, "D1", state="jnn2d", tasks=POOL, noise=False)
    env.reset(seed=0)
    seen = set()
    for _ in range(300):
        _, reward, term, trunc, info = env.step(np.full(2, 1))
        for i in np.flatnonzero(term | trunc):
            seen.add(info["outcome"][i])
            assert reward[i] in (100.0, -100.0) or trunc[i]
    assert seen & {"collision", "geofence"}, seen


def test_the_world_range_and_the_pool_are_checked():
    assert parse_world_range("procedural:3-5").seeds == range(3, 6)
    assert parse_world_range("procedural:7").refs == ("procedural:7",)
    towns = parse_world_range("town:10-12")
    assert (towns.family, towns.refs) == ("town", ("town:10", "town:11", "town:12"))
    assert towns.overlap(parse_world_range("town:12-40")) == [12]
    assert towns.overlap(parse_world_range("procedural:0-99")) == []  # another family: other worlds
    for bad in ("procedural:5-3", "neighborhood", "procedural:a-b", "procedural:-3", "city:1-3", "town:"):
        with pytest.raises(ConfigError, match="expected FAMILY:A-B"):
            parse_world_range(bad)
    with pytest.raises(ConfigError) as err:
        TaskPool(distance_m=(50.0, 20.0))
    assert err.value.field == "distance_m"
    with pytest.raises(ConfigError) as err:
        TaskPool(worlds="procedural:9-1")
    assert err.value.field == "worlds"


def test_a_pool_of_both_families_draws_from_each_and_names_each_world_once():
    worlds = parse_worlds("procedural:0-1,town:0-2")
    assert len(worlds) == 5 and worlds.refs == ("procedural:0", "procedural:1", "town:0", "town:1", "town:2")
    assert worlds.overlap(parse_worlds("town:2-9")) == ["town:2"] and str(worlds) == "procedural:0-1,town:0-2"
    with pytest.raises(ConfigError, match="town:0-5 and town:3-9 share worlds"):
        TaskPool(worlds="town:0-5,town:3-9")
    pool = TaskPool(worlds="procedural:0-1,town:0-2", distance_m=(10.0, 60.0))
    rng, base = np.random.default_rng(0), resolve_mission("D1")
    drawn = {pool.draw(base, rng).world for _ in range(40)}
    assert {w.split(":")[0] for w in drawn} == {"procedural", "town"} and drawn <= set(worlds.refs)
    # the draw's order: a world's index over all the ranges first, then the task in it (one range as before)
    from sim.tasks import task_in_world
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    for _ in range(5):
        expected = task_in_world(base, worlds.ref_at(int(rng_b.integers(len(worlds)))), pool, rng_b)
        assert pool.draw(base, rng_a) == expected


def test_a_pool_world_is_made_once_and_is_the_same_for_the_same_seed():
    a = pool_world("procedural:4")
    assert pool_world("procedural:4") is a
    pool_world.cache_clear()
    b = pool_world("procedural:4")
    assert b is not a
    np.testing.assert_array_equal(a.world.params, b.world.params)
    np.testing.assert_array_equal(a.starts_ne, b.starts_ne)
    assert a.addresses == b.addresses


def test_a_batch_of_different_missions_flies_each_as_alone():
    missions = [resolve_mission(name) for name in ("D1", "D2", "D3")]
    batch = DeliveryVecEnv(3, missions, state="jnn2d")
    alone = [DeliveryVecEnv(1, m, state="jnn2d") for m in missions]
    obs, _ = batch.reset(seed=4)
    singles = [env.reset(seed=4 + i)[0] for i, env in enumerate(alone)]
    for i, one in enumerate(singles):
        np.testing.assert_array_equal(obs["image"][i], one["image"][0])
    for step in range(25):
        actions = np.array([step % 3, 1, (step + 1) % 3])
        obs, reward, *_ = batch.step(actions)
        for i, env in enumerate(alone):
            one, r, *_ = env.step(actions[i:i + 1])
            np.testing.assert_array_equal(obs["image"][i], one["image"][0])
            np.testing.assert_array_equal(obs["scalars"][i], one["scalars"][0])
            assert reward[i] == r[0]


def test_missions_of_one_batch_must_share_their_rules():
    d1 = resolve_mission("D1")
    with pytest.raises(ValueError, match="different rules"):
        DeliveryVecEnv(2, [d1, replace(d1, name="slow", step_s=0.5)], state="jnn2d")
    with pytest.raises(TypeError, match="one per vehicle"):
        DeliveryVecEnv(3, [d1, d1], state="jnn2d")
