"""The reference path of SPL: the shortest collision-free path at cruise altitude."""

import math

import numpy as np
import pytest

from sim.planner import occupancy, shortest_path
from sim.tasks import TaskPool, pool_world
from sim.world import House, WorldSpec, compile_world

BOX = (-20.0, -30.0, 40.0, 30.0)


def test_in_open_space_the_path_is_the_straight_line():
    grid = occupancy(compile_world(WorldSpec(name="empty")), 5.0, BOX, 0.4)
    path = shortest_path(grid, (0.0, 0.0), (30.0, 20.0))
    assert path.length_m == pytest.approx(math.hypot(30.0, 20.0), abs=1e-9)
    assert len(path.points_ne) == 2


def test_around_a_wall_the_path_is_the_tangents_and_the_arcs_within_a_cell():
    # a wall across the way: north [10, 11], east [-10, 10], 6 m high; from (0, 0) to (20, 0) around an end
    wall = compile_world(WorldSpec(name="wall", houses=(House(10.5, 0.0, 1.0, 20.0, 6.0),)))
    r = 0.4
    grid = occupancy(wall, 5.0, BOX, r)
    path = shortest_path(grid, (0.0, 0.0), (20.0, 0.0))
    corner = math.hypot(10.0, 10.0)  # start to the wall's corner (10, +-10), and the corner (11, +-10) to the goal
    tangent = math.sqrt(corner ** 2 - r ** 2)
    arc = r * (math.pi / 4 + math.asin(r / corner))
    exact = 2 * tangent + 2 * arc + 1.0
    assert abs(path.length_m - exact) < 0.5, (path.length_m, exact)
    assert np.all(np.abs(path.points_ne[1:-1, 1]) >= 10.0)  # it turns beyond the wall's ends


def test_a_walled_in_goal_has_no_path_and_a_blocked_start_is_refused():
    walls = (House(10.0, 0.0, 1.0, 10.0, 6.0), House(20.0, 0.0, 1.0, 10.0, 6.0),
             House(15.0, -5.0, 11.0, 1.0, 6.0), House(15.0, 5.0, 11.0, 1.0, 6.0))
    grid = occupancy(compile_world(WorldSpec(name="pen", houses=walls)), 5.0, BOX, 0.4)
    assert shortest_path(grid, (0.0, 0.0), (15.0, 0.0)).length_m == math.inf
    with pytest.raises(ValueError, match="start .* blocked"):
        shortest_path(grid, (10.0, 0.0), (30.0, 0.0))


def test_every_task_of_a_pool_world_has_a_path_no_shorter_than_the_straight_line():
    pool = TaskPool(worlds="procedural:3", distance_m=(20.0, 150.0))
    from sim.mission_loader import resolve_mission
    base, rng = resolve_mission("D1"), np.random.default_rng(0)
    world = pool_world("procedural:3").world
    for _ in range(6):
        task = pool.draw(base, rng)
        f = task.geofence
        grid = occupancy(world, task.cruise_alt_m, (f.north_min_m, f.east_min_m, f.north_max_m, f.east_max_m), 0.4)
        start = (task.start.north_m, task.start.east_m)
        goal = (task.destination.north_m, task.destination.east_m)
        path = shortest_path(grid, start, goal)
        assert math.hypot(goal[0] - start[0], goal[1] - start[1]) - 1e-9 <= path.length_m < math.inf
