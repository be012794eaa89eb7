"""Tasks drawn from a pool of worlds: where a generalist's episode starts and where it delivers.

A ``TaskPool`` (a training config's ``tasks:`` block) declares generated worlds (``procedural:A-B``,
``town:A-B``, or such ranges joined by commas; ``sim.world_loader.GENERATED``) and the distances to deliver
over. An episode's task is drawn from the vehicle's own generator, in one fixed order
(``TaskPool.draw``): a world of the pool (each as likely); a pair of a start -- a point on one of the
world's streets, clear of every object at the cruise altitude -- and a destination -- one of the
world's addresses (``sim.addresses``) -- whose horizontal distance lies within ``distance_m``; and a
heading, uniform over the circle. The fence is the world's bounds (its houses and streets) widened by
``fence_margin_m``, between the base mission's fence altitudes.

A task is a ``Mission``: the base mission (its rules: step, cruise altitude, goal radius, time limit,
wind, noise) with the task's world, start, destination and fence, so the environment, the judge and
the bridge fly it as they fly any mission. Worlds are generated on first use and kept
(``pool_world``, a bounded cache): the same seed gives the same world.
"""

from __future__ import annotations

import dataclasses
import functools
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sim.addresses import Address, addresses_of
from sim.config import ConfigError
from sim.geometry import nearest_obstacle, segment_clearance
from sim.mission import Destination, Geofence, Home, Mission, Start
from sim.osm import extract_name
from sim.world import World, compile_world, footprint_corners_ne
from sim.world_loader import (
    GENERATED,
    OSM,
    OSM_SUFFIXES,
    generated_ref,
    generated_spec,
    load_world,
    osm_ref,
    osm_world,
)

START_SPACING_M = 2.0
"""Start candidates lie every this many metres along each street's centre line and its two lanes."""
START_CLEARANCE_M = 2.0
"""A start is this far at least from every object at the cruise altitude (the start jitter, 0.5 m by
default, and the drone's 0.4 m radius fit well inside)."""
PAD_CLEARANCE_M = 1.5
"""A home pad's column, from the ground to the cruise altitude, keeps this far from every object (an address's
clearance: the drone's 0.4 m radius and its landing drift fit inside)."""
WORLD_CACHE = 2048
"""Pool worlds kept generated (about 20 ms to make one again)."""


@dataclass(frozen=True)
class WorldRange:
    """Generated worlds ``family:first`` to ``family:last`` (both included): a pool or a suite."""

    family: str
    first: int
    last: int

    @property
    def seeds(self) -> range:
        return range(self.first, self.last + 1)

    @property
    def refs(self) -> tuple[str, ...]:
        """The worlds' names, ``family:seed``, in seed order."""
        return tuple(f"{self.family}:{seed}" for seed in self.seeds)

    def __len__(self) -> int:
        return self.last - self.first + 1

    def __str__(self) -> str:
        return f"{self.family}:{self.first}" + (f"-{self.last}" if self.last != self.first else "")

    def overlap(self, other: WorldRange) -> list[int]:
        """The seeds of ``self`` that ``other`` holds too (none across families)."""
        if self.family != other.family:
            return []
        return [seed for seed in self.seeds if other.first <= seed <= other.last]


def parse_world_range(text: str, field: str = "worlds") -> WorldRange:
    """``FAMILY:A-B`` (A <= B, both included) or ``FAMILY:A``, FAMILY one of ``sim.world_loader.GENERATED``
    (``procedural``, ``town``) -> the worlds; ConfigError naming ``field`` otherwise."""
    families = " or ".join(GENERATED)
    expected = (f"expected FAMILY:A-B (FAMILY {families}; world seeds A to B, integers, A <= B) or FAMILY:A, "
                f"got {text!r}")
    if not isinstance(text, str):
        raise ConfigError(field, expected)
    family, colon, rest = text.partition(":")
    if not colon or family not in GENERATED:
        raise ConfigError(field, expected)
    lo, sep, hi = rest.partition("-")
    if not lo.isdigit() or (sep and not hi.isdigit()):
        raise ConfigError(field, expected)
    first, last = int(lo), int(hi) if sep else int(lo)
    if last < first:
        raise ConfigError(field, expected)
    return WorldRange(family, first, last)


@dataclass(frozen=True)
class WorldSet:
    """Worlds of one or more ranges, ``procedural:0-999,town:0-999``, and real places, ``osm:PATH`` (an extract, or a
    folder of them): a pool, a suite, validation worlds."""

    ranges: tuple[WorldRange, ...]
    places: tuple[str, ...] = ()
    """Real places' world names, ``osm:PATH`` (one per extract, after the ranges' worlds)."""

    def __len__(self) -> int:
        return sum(len(r) for r in self.ranges) + len(self.places)

    def __str__(self) -> str:
        return ",".join([str(r) for r in self.ranges] + list(self.places))

    def ref_at(self, index: int) -> str:
        """The ``index``-th world, ranges in order, then the places."""
        for r in self.ranges:
            if index < len(r):
                return f"{r.family}:{r.first + index}"
            index -= len(r)
        return self.places[index]

    @property
    def refs(self) -> tuple[str, ...]:
        return tuple(ref for r in self.ranges for ref in r.refs) + self.places

    def overlap(self, other: WorldSet) -> list[str]:
        """The worlds of ``self`` that ``other`` holds too, in order (a real place by its extract's file name)."""
        theirs = {place_name(p) for p in other.places}
        return ([f"{r.family}:{seed}" for r in self.ranges for o in other.ranges for seed in r.overlap(o)]
                + [p for p in self.places if place_name(p) in theirs])

    def last_seed(self, family: str) -> int | None:
        """The highest seed of ``family`` in the set (None if the family is not in it)."""
        return max((r.last for r in self.ranges if r.family == family), default=None)


def place_name(ref: str) -> str:
    """A real place's name: its extract's (``osm:data/krems.osm.gz`` -> ``krems``, ``sim.osm.extract_name``)."""
    return extract_name(osm_ref(ref))


def world_key(ref: str) -> int:
    """An integer naming a world for seeding its draws: a generated world's seed, a real place's name's CRC-32 (so
    the draws do not depend on where its file lies)."""
    found = generated_ref(ref)
    return found[1] if found is not None else zlib.crc32(place_name(ref).encode())


def parse_places(text: str, field: str = "worlds") -> tuple[str, ...]:
    """``osm:PATH`` -> the real places it names: the extract, or each extract in the folder (sorted by name);
    ConfigError naming ``field`` for a path that is neither."""
    path = Path(osm_ref(text))
    if path.is_dir():
        found = sorted(p for p in path.iterdir() if p.name.endswith(OSM_SUFFIXES))
        if not found:
            raise ConfigError(field, f"{path} holds no OpenStreetMap extracts ({', '.join(OSM_SUFFIXES)})")
        return tuple(f"{OSM}:{p}" for p in found)
    if not path.is_file():
        raise ConfigError(field, f"expected osm:FILE or osm:FOLDER of extracts ({', '.join(OSM_SUFFIXES)}), "
                                 f"got {text!r}: no such file or folder")
    return (f"{OSM}:{path}",)


def parse_worlds(text: str, field: str = "worlds") -> WorldSet:
    """``FAMILY:A-B``, ``osm:PATH`` (an extract or a folder of them) or several of them joined by commas
    (``procedural:0-999,town:0-999``); ConfigError naming ``field`` otherwise, or when two of them share a world."""
    if not isinstance(text, str) or not text.strip():
        return WorldSet((parse_world_range(text, field),))  # its error
    parts = [part.strip() for part in text.split(",")]
    places = tuple(p for part in parts if part.startswith(f"{OSM}:") for p in parse_places(part, field))
    worlds = WorldSet(tuple(parse_world_range(part, field) for part in parts if not part.startswith(f"{OSM}:")),
                      places)
    for i, r in enumerate(worlds.ranges):
        for o in worlds.ranges[i + 1:]:
            if r.overlap(o):
                raise ConfigError(field, f"{r} and {o} share worlds (each world once)")
    names = [place_name(p) for p in places]
    if len(set(names)) != len(names):
        twice = next(n for n in names if names.count(n) > 1)
        raise ConfigError(field, f"the real place {twice!r} is named twice (each world once)")
    return worlds


@dataclass(frozen=True)
class TaskPool:
    """Where a generalist trains: a pool of procedural worlds, starts on their streets, destinations at their
    addresses. Valid on construction."""

    worlds: str = "procedural:0-999"
    """The worlds, ``FAMILY:A-B`` (both included) -- ``procedural`` (one street plan) or ``town`` (plans drawn
    too) -- or real places, ``osm:PATH`` (an extract or a folder of them), or several of these joined by commas,
    ``procedural:0-999,town:0-999`` (each world as likely)."""
    distance_m: tuple[float, float] = (20.0, 150.0)
    """[min, max] horizontal distance from the start to the destination, metres."""
    fence_margin_m: float = 5.0
    """The fence is the world's bounds widened by this, metres."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        parse_worlds(self.worlds)
        lo, hi = self.distance_m
        if not 0.0 <= lo < hi:
            raise ConfigError("distance_m", f"expected [min, max] with 0 <= min < max, got {list(self.distance_m)}")
        if self.fence_margin_m < 0.0:
            raise ConfigError("fence_margin_m", f"must be >= 0 (got {self.fence_margin_m})")

    @property
    def world_set(self) -> WorldSet:
        return parse_worlds(self.worlds)

    def draw(self, base: Mission, rng: np.random.Generator) -> Mission:
        """One task from ``rng`` (see the module docstring for the order of the draws)."""
        worlds = self.world_set
        return task_in_world(base, worlds.ref_at(int(rng.integers(len(worlds)))), self, rng)


class PoolWorld(NamedTuple):
    """A pool world and what tasks need of it, made once."""

    world: World
    addresses: tuple[Address, ...]
    starts_ne: np.ndarray
    """(K, 2) start candidates, north/east metres: on the streets, clear at the cruise altitude."""
    bounds_ne: tuple[float, float, float, float]
    """north_min, east_min, north_max, east_max of the houses and streets, metres."""


@functools.lru_cache(maxsize=WORLD_CACHE)
def pool_world(ref: str, cruise_alt_m: float = 5.0) -> PoolWorld:
    """The generated world ``ref`` (``procedural:SEED`` or ``town:SEED``) as generated (nothing cleared), or the real
    place ``osm:PATH`` as read, with its addresses and street starts. A task's flight in a generated world clears
    the columns at its start and destination (``load_mission_world``): that only removes objects, so its addresses
    and starts stay clear."""
    world = osm_world(ref) if osm_ref(ref) is not None else compile_world(generated_spec(ref))
    bounds = world_bounds(world)
    return PoolWorld(world, addresses_of(world), street_starts(world, cruise_alt_m, bounds), bounds)


def world_bounds(world: World) -> tuple[float, float, float, float]:
    """(north_min, east_min, north_max, east_max) of a world's houses, buildings and streets, metres."""
    spec = world.spec
    corners = [footprint_corners_ne((h.north_m, h.east_m), h.length_m / 2, h.width_m / 2, h.yaw_deg)
               for h in spec.houses] + [np.asarray(b.footprint_m, float) for b in spec.buildings]
    n = [float(c[:, 0].min()) for c in corners] + [float(c[:, 0].max()) for c in corners]
    e = [float(c[:, 1].min()) for c in corners] + [float(c[:, 1].max()) for c in corners]
    for street in spec.streets:
        n += [street.from_m[0], street.to_m[0]]
        e += [street.from_m[1], street.to_m[1]]
    if not n:
        raise ValueError(f"world {world.name!r} has no houses, buildings or streets to bound it")
    return min(n), min(e), max(n), max(e)


def street_starts(world: World, cruise_alt_m: float, bounds_ne) -> np.ndarray:
    """(K, 2) points along the streets (centre line and the middle of each half), every ``START_SPACING_M``,
    within ``bounds_ne``, farther than ``START_CLEARANCE_M`` from every object at the cruise altitude."""
    n0, e0, n1, e1 = bounds_ne
    points = []
    for street in world.spec.streets:
        a, b = np.asarray(street.from_m, float), np.asarray(street.to_m, float)
        length = float(np.linalg.norm(b - a))
        along = (b - a) / length
        across = np.array([-along[1], along[0]])
        for s in np.arange(0.0, length + 1e-9, START_SPACING_M):
            for lane in (-street.width_m / 4, 0.0, street.width_m / 4):
                points.append(a + s * along + lane * across)
    pts = np.asarray(points).reshape(-1, 2)
    inside = (pts[:, 0] >= n0) & (pts[:, 0] <= n1) & (pts[:, 1] >= e0) & (pts[:, 1] <= e1)
    clear = np.array([nearest_obstacle(world.kind, world.params, p[0], p[1], -cruise_alt_m)[0] > START_CLEARANCE_M
                      for p in pts])
    return np.unique(np.round(pts[inside & clear], 3), axis=0)


def pairs_within(pw: PoolWorld, base: Mission, distance_m: tuple[float, float]) -> np.ndarray:
    """(starts, addresses) bool: which start candidates of ``pw`` lie within ``distance_m`` of which addresses
    (and farther than the goal radius plus 1 m, so the episode does not begin delivered)."""
    ne = np.array([[a.north_m, a.east_m] for a in pw.addresses]).reshape(-1, 2)
    d = np.hypot(pw.starts_ne[:, None, 0] - ne[None, :, 0], pw.starts_ne[:, None, 1] - ne[None, :, 1])
    lo, hi = distance_m
    return (d >= max(lo, base.goal_radius_m + 1.0)) & (d <= hi)


def task_in_world(base: Mission, ref: str, pool: TaskPool, rng: np.random.Generator) -> Mission:
    """A task in generated world ``ref``: a (start, address) pair within ``pool.distance_m``, then a heading,
    from ``rng``. ValueError if the world has no such pair."""
    pw = pool_world(ref, base.cruise_alt_m)
    lo, hi = pool.distance_m
    pairs = np.argwhere(pairs_within(pw, base, pool.distance_m))
    if not len(pairs):
        raise ValueError(f"world {ref} has no start and address {lo:g}-{hi:g} m apart")
    s, k = pairs[int(rng.integers(len(pairs)))]
    yaw_deg = float(rng.uniform(-180.0, 180.0))
    return task_mission(base, ref, pw, pw.starts_ne[s], yaw_deg, pw.addresses[k], pool.fence_margin_m)


def task_mission(base: Mission, ref: str, pw: PoolWorld, start_ne, yaw_deg: float, address: Address,
                 fence_margin_m: float) -> Mission:
    """``base`` flying from ``start_ne`` (north, east) with heading ``yaw_deg`` to ``address`` in generated world
    ``ref``, inside the world's bounds widened by ``fence_margin_m``; in a real place, its home the place's origin
    (``sim.osm``: so latitudes and longitudes are the real ones)."""
    n0, e0, n1, e1 = pw.bounds_ne
    m = fence_margin_m
    fence = Geofence(north_min_m=n0 - m, north_max_m=n1 + m, east_min_m=e0 - m, east_max_m=e1 + m,
                     alt_min_m=base.geofence.alt_min_m, alt_max_m=base.geofence.alt_max_m)
    origin = pw.world.spec.origin_deg
    home = base.home if origin is None else Home(origin[0], origin[1], base.home.alt_m)
    mission = dataclasses.replace(
        base, name=f"{ref} {address.name}", world=ref, home=home,
        start=Start(float(start_ne[0]), float(start_ne[1]), round(yaw_deg, 3)),
        destination=Destination(address.north_m, address.east_m, address.name), geofence=fence)
    mission.validate()
    return mission


RULES = ("step_s", "cruise_alt_m", "goal_radius_m", "time_limit_steps", "depth_max_m", "camera", "gnss", "traffic",
         "wind", "noise")
"""The fields of a mission that are a batch's rules rather than a task's."""


def mission_rules(mission: Mission) -> tuple:
    """What a batch of vehicles must share: the mission's ``RULES``."""
    return tuple(getattr(mission, name) for name in RULES)


def home_pad(pw: PoolWorld, cruise_alt_m: float, name: str) -> tuple[float, float]:
    """A vehicle's home pad in the world of ``pw`` (called ``name`` in errors): the street point of its starts
    (``street_starts``, at ``cruise_alt_m``) nearest the middle of its bounds whose column, from the ground to the
    cruise altitude, keeps ``PAD_CLEARANCE_M`` from every object. ValueError if there is none."""
    world, starts, bounds = pw.world, pw.starts_ne, pw.bounds_ne
    middle = np.array([(bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2])
    for k in np.argsort(np.hypot(*(starts - middle).T), kind="stable"):
        n, e = starts[k]
        column, _ = segment_clearance(world.kind, world.params, np.array([n, e, 0.0]),
                                      np.array([n, e, -cruise_alt_m]), 0.1)
        if column > PAD_CLEARANCE_M:
            return float(n), float(e)
    raise ValueError(f"world {name} has no street point clear from the ground to {cruise_alt_m:g} m")


def based_in(base: Mission, ref: str, fence_margin_m: float | None = None) -> Mission:
    """``base`` (its rules and home) moved to world ``ref`` (a generated world, a real place or a world file), for a
    vehicle based there: its start is the home pad (``home_pad``); its fence is the world's bounds widened by
    ``fence_margin_m`` (default the task pool's), as a task's; its destination the address farthest from the pad
    (any; a service flies each order to its own). ValueError if the world has no pad or no address."""
    if generated_ref(ref) is not None or osm_ref(ref) is not None:
        pw = pool_world(ref, base.cruise_alt_m)
    else:
        world = load_world(ref)
        bounds = world_bounds(world)
        pw = PoolWorld(world, addresses_of(world), street_starts(world, base.cruise_alt_m, bounds), bounds)
    if not pw.addresses:
        raise ValueError(f"world {ref} has no addresses to deliver to")
    n, e = home_pad(pw, base.cruise_alt_m, ref)
    far = max(pw.addresses, key=lambda a: (np.hypot(a.north_m - n, a.east_m - e), a.name))
    margin = TaskPool().fence_margin_m if fence_margin_m is None else fence_margin_m
    return dataclasses.replace(task_mission(base, ref, pw, (n, e), 0.0, far, margin), name=base.name)
