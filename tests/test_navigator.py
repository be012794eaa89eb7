"""Navigation (``agent.navigator``): a map of what the drone has seen, and waypoints round it once it stalls."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agent.checkpoint import ModelMeta, load_model
from agent.evaluation import evaluate
from agent.flight.pilot import Pilot
from agent.navigator import STEREO, Navigation, Navigator, navigation_for, retarget
from agent.shield import CollisionPrevention
from agent.testing.lockstep import guided_greedy, pilot_beside_env
from sim.camera import CameraModel, render_depth
from sim.env import DeliveryVecEnv
from sim.mission import Destination, Geofence, Mission, Start
from sim.mission_loader import resolve_mission
from sim.observe import Observer
from sim.task import TaskSpec
from sim.tasks import TaskPool
from sim.world_loader import load_world

CAMERA = CameraModel()
TASK = TaskSpec(state="jnn3d", actions="horizontal", observe_bearing=True)
FENCE = Geofence(north_min_m=-50, north_max_m=60, east_min_m=-50, east_max_m=50)


class BearingFollower:
    """A policy that steers by the goal's bearing alone: forward when the goal lies within 15 degrees of the
    heading, else a turn toward it (forward its second choice). ``agent.policy``'s interface."""

    def q_values(self, obs):
        cos, sin = obs["scalars"][:, -2], obs["scalars"][:, -1]
        ahead = cos > math.cos(math.radians(15.0))
        q = np.zeros((len(cos), 3), dtype=np.float32)
        q[:, 1] = np.where(ahead, 3.0, 2.0)  # forward
        q[:, 0] = np.where(~ahead & (sin < 0), 3.0, 1.0)  # left
        q[:, 2] = np.where(~ahead & (sin >= 0), 3.0, 1.0)  # right
        return q


def wall_world(tmp_path, width_m: float = 24.0):
    """An empty field but for a house ``width_m`` wide (east-west) whose south wall stands 10 m north of (0, 0)."""
    path = tmp_path / f"wall{width_m:g}.yaml"
    path.write_text(f"name: wall\nhouses: [{{north_m: 13, east_m: 0, length_m: 6, "
                    f"width_m: {width_m}, height_m: 12}}]\n")
    return path


def wall_mission(tmp_path, time_limit_steps: int = 120) -> Mission:
    """The wall between the start and the destination, 30 m north."""
    return Mission(name="W", world=str(wall_world(tmp_path)), start=Start(0.0, 0.0, 0.0),
                   destination=Destination(30.0, 0.0), geofence=FENCE, time_limit_steps=time_limit_steps)


def meta() -> ModelMeta:
    return ModelMeta(task=TASK, n_actions=3, image_shape=(4, 20, 100), n_scalars=12)


def test_it_marks_what_stands_at_flight_level_and_nothing_below_or_beyond_its_range(tmp_path):
    """A wall 10 m ahead is marked along its face; a shed 3.5 m high in front of it (the drone at 5 m) and a wall
    18 m ahead (beyond the 15 m it trusts) are not."""
    pos, yaw = np.array([0.0, 0.0, -5.0]), 0.0
    for spec, row in (("houses: [{north_m: 13, east_m: 0, length_m: 6, width_m: 24, height_m: 12}]", 10),
                      ("houses: [{north_m: 5, east_m: 0, length_m: 2, width_m: 4, height_m: 3.5}]", None),
                      ("houses: [{north_m: 21, east_m: 0, length_m: 6, width_m: 24, height_m: 12}]", None)):
        path = tmp_path / "w.yaml"
        path.write_text(f"name: w\n{spec}\n")
        depth = render_depth(load_world(str(path)), pos[None], np.array([yaw]), CAMERA)[0]
        nav = Navigator(FENCE.box_ned(), np.array([30.0, 0.0, -5.0]), CAMERA)
        nav.mark(depth, pos, yaw)
        i, j = np.nonzero(nav.seen)
        if row is None:
            assert i.size == 0, spec
        else:
            north = nav.n0 + (i + 0.5) * nav.nav.cell_m
            east = nav.e0 + (j + 0.5) * nav.nav.cell_m
            assert np.all(np.abs(north - row) <= 1.0), spec
            assert east.min() < -8.0 and east.max() > 8.0  # the 90 degree view spans +-10 m at 10 m
            assert nav.blocked.sum() > nav.seen.sum()  # grown by inflate_m


def test_the_goal_is_shown_until_the_drone_stalls_then_a_way_round_what_it_saw(tmp_path):
    """Coming nearer the goal, the drone is shown the goal itself; hovering before the wall, after ``patience_steps``
    decisions it is shown a waypoint off to a side of the wall, at least ``lead_m`` ahead, and the way round."""
    world = load_world(str(wall_world(tmp_path)))
    goal = np.array([30.0, 0.0, -5.0])
    nav = Navigator(FENCE.box_ned(), goal, CAMERA, Navigation(patience_steps=10))
    shown = []
    for k in range(16):
        pos = np.array([min(2.5 * k, 5.0), 0.0, -5.0])  # 2.5 m nearer each decision, then held at 5 m
        depth = render_depth(world, pos[None], np.zeros(1), CAMERA)[0]
        shown.append(nav.update(depth, pos, 0.0))
    assert all(np.array_equal(g, goal) for g in shown[:12])  # the 10th decision without progress is the 12th
    assert not np.array_equal(shown[12], goal)
    assert nav.engaged and nav.waypoint_ne is not None
    way = nav.waypoint_ne - np.array([5.0, 0.0])
    assert np.hypot(*way) >= nav.nav.lead_m - 1e-9
    assert abs(way[1]) > 5.0  # toward one end of the wall (its ends at +-12 m east), not through it
    assert np.array_equal(shown[-1][:2], nav.waypoint_ne) and shown[-1][2] == goal[2]


def test_a_waypoint_far_off_the_heading_is_turned_to_first(tmp_path):
    """Engaged behind the wall and facing away from the way round, the drone may only turn toward the waypoint; facing
    it, everything is allowed again."""
    world = load_world(str(wall_world(tmp_path)))
    nav = Navigator(FENCE.box_ned(), np.array([30.0, 0.0, -5.0]), CAMERA, Navigation(patience_steps=0, turn_deg=60.0))
    pos = np.array([5.0, 0.0, -5.0])
    nav.update(render_depth(world, pos[None], np.zeros(1), CAMERA)[0], pos, 0.0)
    side = math.atan2(nav.waypoint_ne[1] - pos[1], nav.waypoint_ne[0] - pos[0])  # the waypoint's bearing
    for yaw, allowed in ((side, [True, True, True]), (side + math.radians(90), [True, False, False]),
                         (side - math.radians(90), [False, False, True])):
        nav.update(np.full((CAMERA.band_rows, CAMERA.width), CAMERA.max_range_m), pos, yaw)
        assert nav.allowed().tolist() == allowed, math.degrees(yaw - side)


def test_the_plan_keeps_inside_the_fence_but_lets_a_drone_near_it_leave(tmp_path):
    """The fence's 3 m margin is kept out of the plan from the start (and nothing else is); a drone standing in the
    margin, the wall ahead and the goal in the margin too, is still shown a way round."""
    nav = Navigator(FENCE.box_ned(), np.array([30.0, 0.0, -5.0]), CAMERA, Navigation(patience_steps=0))
    assert nav.edge[:3].all() and nav.edge[-3:].all() and nav.edge[:, :3].all() and nav.edge[:, -3:].all()
    assert not nav.edge[3:-3, 3:-3].any() and not nav.blocked.any()
    assert not Navigator(FENCE.box_ned(), nav.goal_ned, CAMERA, Navigation(fence_margin_m=0.0)).edge.any()
    path = tmp_path / "w.yaml"
    path.write_text("name: w\nhouses: [{north_m: 13, east_m: -30, length_m: 6, width_m: 40, height_m: 12}]\n")
    pos = np.array([5.0, -48.5, -5.0])  # 1.5 m from the fence's west side
    nav = Navigator(FENCE.box_ned(), np.array([30.0, -48.5, -5.0]), CAMERA, Navigation(patience_steps=0))
    nav.update(render_depth(load_world(str(path)), pos[None], np.zeros(1), CAMERA)[0], pos, 0.0)
    assert nav.seen.any() and nav.waypoint_ne is not None and nav.waypoint_ne[1] > pos[1]  # east, away from it


def test_a_gap_along_the_fence_is_taken_only_when_no_other_way_is_known(tmp_path):
    """A wall across the field but for a 4 m gap at the fence's east side and a 6 m gap at its west: from east of the
    middle the plan goes round by the east gap without the fence's margin, by the west gap with it."""
    path = tmp_path / "w.yaml"
    path.write_text("name: w\nhouses: [{north_m: 13, east_m: 1, length_m: 6, width_m: 90, height_m: 12}]\n")
    world, goal = load_world(str(path)), np.array([30.0, 30.0, -5.0])
    east = {}
    for margin in (0.0, 3.0):
        nav = Navigator(FENCE.box_ned(), goal, CAMERA, Navigation(fence_margin_m=margin))
        for e in range(-40, 45, 4):  # having flown along the wall, facing it
            pos = np.array([2.0, float(e), -5.0])
            nav.mark(render_depth(world, pos[None], np.zeros(1), CAMERA)[0], pos, 0.0)
        east[margin] = nav.plan(np.array([5.0, 30.0, -5.0]))[1]
    assert east[0.0] > 30.0 and east[3.0] < 30.0, east


def test_without_a_gnss_fix_nothing_is_marked(tmp_path):
    """In an outage the known position is the last fix's: a frame marked from it would put the wall off where it is."""
    world = load_world(str(wall_world(tmp_path)))
    pos = np.array([5.0, 0.0, -5.0])
    nav = Navigator(FENCE.box_ned(), np.array([30.0, 0.0, -5.0]), CAMERA)
    nav.update(render_depth(world, pos[None], np.zeros(1), CAMERA)[0], pos, 0.0, fix=False)
    assert not nav.seen.any()
    nav.update(render_depth(world, pos[None], np.zeros(1), CAMERA)[0], pos, 0.0)
    assert nav.seen.any()


def test_an_open_field_shows_the_goal_however_long_it_takes():
    nav = Navigator(FENCE.box_ned(), np.array([30.0, 0.0, -5.0]), CAMERA, Navigation(patience_steps=0))
    empty = np.full((CAMERA.band_rows, CAMERA.width), CAMERA.max_range_m)
    for _ in range(5):
        assert np.array_equal(nav.update(empty, np.zeros(3), 0.0), nav.goal_ned) and nav.waypoint_ne is None


def test_retarget_gives_the_observation_made_for_the_shown_goal(tmp_path):
    """The environment's observation made for its goal, retargeted to another, equals the Observer's for that other
    goal (the scalars: offsets, distance, fence, bearing)."""
    m = wall_mission(tmp_path)
    env = DeliveryVecEnv(num_envs=2, mission=m, task=TASK, noise=False)
    obs, info = env.reset(seed=3)
    other = np.array([[4.0, -20.0, -5.0], [-10.0, 25.0, -6.0]])
    mine = Observer(TASK, env.camera, m.geofence, 2)
    depth = obs["image"][:, -1] * env.camera.max_range_m
    mine.push(depth, env.known_pos_ned, info["yaw_rad"], other, np.ones(2, dtype=bool), np.zeros((2, 3)))
    got = retarget(obs, TASK, env.known_pos_ned, info["yaw_rad"], other, env.observer.fence_ned)
    np.testing.assert_allclose(got["scalars"], mine.obs()["scalars"], atol=1e-6)
    assert got["image"] is obs["image"] and not np.allclose(got["scalars"], obs["scalars"])
    with pytest.raises(ValueError, match="state jnn3d"):
        retarget(obs, TaskSpec(state="jnn2d"), env.known_pos_ned, info["yaw_rad"], other, env.observer.fence_ned)


def test_a_policy_that_steers_by_the_bearing_is_walled_in_without_it_and_delivers_with_it(tmp_path):
    """The wall across the way to the goal: steering by the goal's bearing under the shield, the drone stops short
    of it and turns to and fro until the time runs out; with the navigator it goes round an end and delivers."""
    m = wall_mission(tmp_path, time_limit_steps=80)
    shield = CollisionPrevention()
    bare = evaluate(BearingFollower(), meta(), m, episodes=2, seed=0, prevention=shield)
    guided_ = evaluate(BearingFollower(), meta(), m, episodes=2, seed=0, prevention=shield, navigation=Navigation())
    assert bare["outcomes"]["timeout"] == 2
    assert guided_["outcomes"]["success"] == 2
    assert guided_["navigation"]["patience_steps"] == 10 and bare["navigation"] is None


def test_the_flight_code_navigates_as_the_environment_does(repo_root):
    """The shipped generalist in procedural worlds it never saw, shield and navigator on: the Pilot (agent.fly's
    decisions) takes, step by step, the action agent.evaluate takes, and is shown waypoints on the way."""
    net, meta_ = load_model(repo_root / "models" / "generalist" / "last.pt")
    shield, navigation = CollisionPrevention(), Navigation()
    navigated = 0
    for seed in (1, 4, 6):
        task = TaskPool(worlds="procedural:10000-10049").draw(resolve_mission("D1"), np.random.default_rng(seed))
        env = DeliveryVecEnv(1, task, meta_.task, noise=False)
        pilot = Pilot(env.mission, net, meta_.task, prevention=shield, navigation=navigation)
        mine = [Navigator(env.observer.fence_ned[0], env.judge.goal_ned[0], env.camera, navigation)]
        flown, expected = pilot_beside_env(env, pilot, seed, 120, guided_greedy(net, meta_.task, shield, mine))
        assert flown == expected
        navigated += pilot.navigated
    assert navigated > 0


def test_a_cell_seen_in_one_frame_only_waits_for_a_second_with_confirm_frames(tmp_path):
    """With ``confirm_frames`` 2 (the stereo camera's setting) a wall seen once is not yet marked; seen again, it is."""
    world = load_world(str(wall_world(tmp_path)))
    pos = np.array([5.0, 0.0, -5.0])
    depth = render_depth(world, pos[None], np.zeros(1), CAMERA)[0]
    nav = Navigator(FENCE.box_ned(), np.array([30.0, 0.0, -5.0]), CAMERA, STEREO)
    nav.mark(depth, pos, 0.0)
    once = nav.hits > 0
    assert STEREO.confirm_frames == 2 and not nav.seen.any() and once.any()
    nav.mark(depth, pos, 0.0)
    assert np.array_equal(nav.seen, once)  # the same frame again: every cell it showed is now marked


def test_the_command_lines_default_is_on_for_the_generalists_state():
    assert navigation_for(TASK, None) == Navigation()
    assert navigation_for(TASK, None, "stereo") == navigation_for(TASK, True, "stereo_fit") == STEREO
    assert navigation_for(TaskSpec(state="cnn"), None) is None
    assert navigation_for(TASK, False) is None
    with pytest.raises(ValueError, match="--navigation needs a policy whose goal is in its scalars"):
        navigation_for(TaskSpec(state="jnn2d"), True)
    with pytest.raises(ValueError, match="patience_steps"):
        Navigation(patience_steps=-1)
    with pytest.raises(ValueError, match="confirm_frames"):
        Navigation(confirm_frames=0)
    assert replace(Navigation(), lead_m=5.0).lead_m == 5.0


def test_a_drawn_worlds_houses_are_its_map_only_when_asked():
    """``map_drawn``: the houses of procedural:3 are marked from take-off (cells over a house's footprint at
    flight level); without it a drawn world starts with nothing marked."""
    fence = np.array([-20.0, -70.0, -30.0, 190.0, 20.0, 0.0])
    goal = np.array([60.0, -20.0, -5.0])
    plain = Navigator(fence, goal, CAMERA, Navigation(), "procedural:3")
    mapped = Navigator(fence, goal, CAMERA, Navigation(map_drawn=True), "procedural:3")
    assert not plain.seen.any() and not plain.mapped
    assert mapped.mapped and mapped.engaged
    house = load_world("procedural:3").spec.houses[0]
    assert mapped.seen[mapped.cell(house.north_m, house.east_m)]
