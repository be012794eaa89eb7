"""Every world lists its delivery points: in front of a door, on the street side, with a clear approach."""

import textwrap

import numpy as np
import pytest

from sim import MissionError, load_mission
from sim.addresses import CLEARANCE_M, CRUISE_ALT_M, SETBACK_M, addresses_of
from sim.env import DeliveryVecEnv
from sim.geometry import signed_distance
from sim.show import address_lines
from sim.world import House, Street, WorldSpec, compile_world
from sim.world_loader import load_world

MISSION = """\
name: A
world: {world}
destination: {destination}
geofence: {{north_min_m: -10.0, north_max_m: 175.0, east_min_m: -65.0, east_max_m: 15.0, """ \
    """alt_min_m: 1.0, alt_max_m: 12.0}}
"""


def nearest_m(world, points: np.ndarray, within_m: float = 3.0) -> float:
    """The smallest distance from any of ``points`` (K, 3) NED to any object whose bounds come within
    ``within_m`` of them, point by point (``within_m`` where none does)."""
    lo, hi = points.min(axis=0) - within_m, points.max(axis=0) + within_m
    near = np.flatnonzero(((world.aabb[:, :3] <= hi) & (world.aabb[:, 3:] >= lo)).all(axis=1))
    return min([within_m] + [signed_distance(world.kind[i], world.params[i], *p) for i in near for p in points])


def assert_deliverable(world, a) -> None:
    """``a`` lies in front of one wall of its house (to the millimetre it is given in), between it and its street,
    and nothing comes near its column or its approach from the street (any plan: houses and streets may be
    turned off north)."""
    spec = world.spec
    h = spec.houses[a.house]
    street = next(s for s in spec.streets if s.name == a.street)
    yaw = np.radians(h.yaw_deg)
    along, across = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    rel = np.array([a.north_m - h.north_m, a.east_m - h.east_m])
    out_a, out_b = abs(rel @ along) - h.length_m / 2, abs(rel @ across) - h.width_m / 2
    assert min(out_a, out_b) < 0.0 and abs(max(out_a, out_b) - SETBACK_M) < 2e-3, (a, out_a, out_b)  # facing a wall
    s0, s1 = np.asarray(street.from_m, float), np.asarray(street.to_m, float)
    d = (s1 - s0) / np.linalg.norm(s1 - s0)
    p = np.array([a.north_m, a.east_m])
    to_street = s0 + ((p - s0) @ d) * d  # the foot on the street's centre line
    assert 0.0 <= (p - s0) @ d <= np.linalg.norm(s1 - s0), a
    assert np.hypot(*(np.asarray(a.street_ne) - to_street)) < 5e-3, a  # where a vehicle leaving it meets the street

    def off_street(q):
        return abs((q - s0)[0] * d[1] - (q - s0)[1] * d[0])

    assert off_street(p) < off_street(np.array([h.north_m, h.east_m])), a  # between the house and its street
    column = np.array([[a.north_m, a.east_m, -z] for z in np.arange(0.0, CRUISE_ALT_M + 1e-9, 0.1)])
    s = np.linspace(0.0, 1.0, 200)[:, None]
    approach = np.c_[(1 - s) * np.array([a.north_m, a.east_m]) + s * to_street, np.full(len(s), -CRUISE_ALT_M)]
    assert nearest_m(world, column) > CLEARANCE_M - 0.05, a
    assert nearest_m(world, approach) > CLEARANCE_M - 0.05, a


def test_the_builtin_neighbourhood_has_named_numbered_addresses(neighborhood):
    found = addresses_of(neighborhood)
    names = [a.name for a in found]
    assert len(found) >= 0.85 * len(neighborhood.spec.houses) and len(set(names)) == len(names)
    assert len({a.house for a in found}) == len(found)  # one per house
    for a in found:
        assert_deliverable(neighborhood, a)
    # numbered along each street from its start: odd on the left (west of a street running north), even on the right
    main = sorted((a for a in found if a.street == "Main Street"), key=lambda a: int(a.name.split()[0]))
    west_side = [a for a in main if a.east_m < -5.0]
    assert all(int(a.name.split()[0]) % 2 == 1 for a in west_side)
    assert all(int(a.name.split()[0]) % 2 == 0 for a in main if a.east_m > -5.0)
    assert [a.north_m for a in west_side] == sorted(a.north_m for a in west_side)


@pytest.mark.parametrize("ref", [f"procedural:{seed}" for seed in range(0, 40, 4)]
                         + [f"town:{seed}" for seed in range(0, 60, 3)])
def test_generated_worlds_have_deliverable_addresses(ref):
    world = load_world(ref)
    assert len(addresses_of(world)) >= 0.8 * len(world.spec.houses)
    for a in addresses_of(world):
        assert_deliverable(world, a)
    again = load_world(ref)
    assert addresses_of(again) == addresses_of(world)  # same seed, same world, same addresses


def test_a_blocked_front_slides_along_the_wall_or_has_no_address():
    street = Street("High Street", (0.0, 0.0), (100.0, 0.0), 8.0)
    house = House(north_m=20.0, east_m=12.0, length_m=10.0, width_m=8.0, height_m=6.0)
    clear = compile_world(WorldSpec("one", streets=(street,), houses=(house,)))
    (a,) = addresses_of(clear)
    assert (a.name, a.north_m, a.east_m) == ("2 High Street", 20.0, 6.0)  # east of the street: even; mid-wall
    from sim.world import Pole
    poled = compile_world(WorldSpec("pole", streets=(street,), houses=(house,), poles=(Pole(20.0, 5.0),)))
    (b,) = addresses_of(poled)
    assert b.east_m == 6.0 and abs(b.north_m - 20.0) > CLEARANCE_M  # slid past the pole on the approach
    assert_deliverable(poled, b)
    walled = compile_world(WorldSpec("fence", streets=(street,), houses=(house,), poles=tuple(
        Pole(n, 5.0) for n in np.arange(14.0, 27.0, 1.0))))
    assert addresses_of(walled) == ()  # a row of poles along the whole front: no clear approach, no address


def test_a_mission_names_its_destination_by_address(tmp_path, neighborhood):
    target = addresses_of(neighborhood)[3]
    path = tmp_path / "m.yaml"
    path.write_text(MISSION.format(world="neighborhood", destination=f"{{address: {target.name!r}}}"))
    mission = load_mission(path)
    d = mission.destination
    assert (d.north_m, d.east_m, d.address) == (target.north_m, target.east_m, target.name)
    env = DeliveryVecEnv(num_envs=2, mission=mission)
    env.reset(seed=0)
    np.testing.assert_allclose(env.judge.goal_ned[:, :2], [[target.north_m, target.east_m]] * 2)


def test_a_mission_to_an_address_in_a_generated_world_flies_to_the_house_still_standing(tmp_path):
    world = load_world("procedural:0")
    target = addresses_of(world)[4]
    path = tmp_path / "m.yaml"
    path.write_text(MISSION.format(world="procedural:0", destination=f"{{address: {target.name!r}}}"))
    flown = DeliveryVecEnv(num_envs=1, mission=load_mission(path)).world
    assert world.spec.houses[target.house] in flown.spec.houses  # not cleared away as a destination's column
    assert target in addresses_of(flown)


@pytest.mark.parametrize("destination, field, expected", [
    ("{address: '99 Nowhere Road'}", "destination.address", "no address '99 Nowhere Road' in world 'neighborhood'"),
    ("{address: '2 Main Street', north_m: 3.0}", "destination.address", "not both"),
    ("{east_m: 3.0}", "destination.north_m", "expected north_m and east_m, or an address"),
])
def test_a_bad_address_names_the_file_the_field_and_valid_names(tmp_path, destination, field, expected):
    path = tmp_path / "m.yaml"
    path.write_text(textwrap.dedent(MISSION.format(world="neighborhood", destination=destination)))
    with pytest.raises(MissionError) as err:
        load_mission(path)
    assert str(err.value).startswith(f"{path}: {field}: ") and expected in str(err.value)
    if "Nowhere" in destination:
        assert "e.g. '1 Main Street'" in str(err.value)


def test_show_lists_a_worlds_addresses():
    lines = address_lines("missions/D1.yaml", "procedural:7")
    world = load_world("procedural:7")
    assert len(lines) == len(addresses_of(world)) + 1 and lines[0].startswith(addresses_of(world)[0].name)
    assert lines[-1].startswith(f"procedural:7: {len(addresses_of(world))} addresses")


def test_show_draws_a_town_framed_by_its_bounds(tmp_path):
    from sim.show import in_world, main
    assert main(["--world", "town:4", "--out", str(tmp_path / "town.png")]) == 0
    assert (tmp_path / "town.png").stat().st_size > 20_000
    fence = in_world(load_mission("missions/D1.yaml"), "town:4").geofence
    for h in load_world("town:4").spec.houses:  # the whole town inside the frame (the fence a task there has)
        assert fence.contains(h.north_m, h.east_m)


def test_a_mission_in_a_generated_world_takes_its_fence_from_the_world_unless_it_gives_one(tmp_path):
    far = max(addresses_of(load_world("town:4")), key=lambda a: abs(a.east_m))  # outside the default fence
    path = tmp_path / "town.yaml"
    path.write_text(f"name: T\nworld: town:4\ndestination: {{address: {far.name!r}}}\n")
    mission = load_mission(path)
    assert (mission.destination.north_m, mission.destination.east_m) == (far.north_m, far.east_m)
    for h in load_world("town:4").spec.houses:
        assert mission.geofence.contains(h.north_m, h.east_m)
    given = ("geofence: {north_min_m: -20, north_max_m: 30, east_min_m: -20, east_max_m: 20, "
             "alt_min_m: 1, alt_max_m: 12}")
    path.write_text(f"name: T\nworld: town:4\ndestination: {{north_m: 20.0, east_m: 0.0}}\n{given}\n")
    assert load_mission(path).geofence.north_max_m == 30.0  # the mission's own, kept
    path.write_text("name: T\nworld: town:x\ndestination: {north_m: 20.0, east_m: 0.0}\n")
    with pytest.raises(MissionError, match="town.yaml: world: expected town:<seed"):
        load_mission(path)
