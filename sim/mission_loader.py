"""Mission files: a mission YAML loaded strictly and placed in its world.

``load_mission`` reads a file into a ``sim.mission.Mission``: a mission in a generated world that gives no fence
gets its world's, a destination given by address is placed at that address's coordinates (both need the world,
hence this module above ``sim.world_loader`` and ``sim.tasks``); ``resolve_mission`` also takes the name of a
shipped mission (``D1``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from sim.addresses import address_named
from sim.config import ConfigError, load_yaml
from sim.mission import Destination, Geofence, Mission, MissionError
from sim.tasks import TaskPool, home_pad, pool_world, world_bounds
from sim.world_loader import generated_ref, load_world, osm_ref


def generated_world_fence(data):
    """A mission file's data with, for a generated world (``town:SEED``, ``procedural:SEED``) or a real place
    (``osm:PATH``) and no ``geofence`` of its own, the fence of the world's tasks: its bounds (houses, buildings
    and streets) widened by the task pool's margin, between the default fence altitudes."""
    if not isinstance(data, dict) or "geofence" in data or not isinstance(data.get("world"), str):
        return data
    if generated_ref(data["world"]) is None and osm_ref(data["world"]) is None:
        return data
    n0, e0, n1, e1 = world_bounds(load_world(data["world"]))
    m, f = TaskPool().fence_margin_m, Geofence()
    fence = {"north_min_m": round(n0 - m, 3), "north_max_m": round(n1 + m, 3), "east_min_m": round(e0 - m, 3),
             "east_max_m": round(e1 + m, 3), "alt_min_m": f.alt_min_m, "alt_max_m": f.alt_max_m}
    return {**data, "geofence": fence}


def real_place_home(data):
    """A mission file's data in a real place (``osm:PATH``): its ``home`` the place's origin (the latitude and
    longitude its map is projected about, ``sim.osm``) where it gives none, and its ``start`` the place's home pad
    (``sim.tasks.home_pad``) where it gives none. A ``home`` elsewhere is refused (ConfigError, ``home``): the map's
    north/east metres are about its origin, so a home anywhere else would put every house in the wrong place."""
    if not isinstance(data, dict) or not isinstance(data.get("world"), str) or osm_ref(data["world"]) is None:
        return data
    world = load_world(data["world"])
    lat0, lon0 = world.spec.origin_deg
    home = data.get("home")
    if home is None:
        data = {**data, "home": {"lat_deg": lat0, "lon_deg": lon0}}
    elif isinstance(home, dict) and (home.get("lat_deg") != lat0 or home.get("lon_deg") != lon0):
        raise ConfigError("home", f"a real place's home is the origin its map is projected about: lat_deg {lat0}, "
                                  f"lon_deg {lon0} (leave home out, or give these; got {home})")
    if "start" not in data:
        cruise = data.get("cruise_alt_m", Mission.__dataclass_fields__["cruise_alt_m"].default)
        n, e = home_pad(pool_world(data["world"], float(cruise)), float(cruise), data["world"])
        data = {**data, "start": {"north_m": n, "east_m": e}}
    return data


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission YAML file. Raises ``MissionError`` naming the file and the field. A mission in a
    generated world or a real place that gives no ``geofence`` gets the world's (``generated_world_fence``); one in
    a real place its home and start (``real_place_home``). A world file or an extract is found relative to the
    mission file."""
    def prepare(data):
        if isinstance(data, dict) and isinstance(data.get("world"), str):
            data = {**data, "world": _beside(data["world"], Path(path).parent)}
        return generated_world_fence(real_place_home(data))

    mission = load_yaml(Mission, path, error=MissionError, prepare=prepare)
    d = mission.destination
    if d.address is not None and (d.north_m is not None or d.east_m is not None):
        raise MissionError("destination.address", "give an address or north_m and east_m, not both", str(path))
    try:
        return place_destination(mission)
    except ConfigError as err:
        raise MissionError(err.field, err.reason, str(path)) from None


def _beside(world: str, folder: Path) -> str:
    """A mission's ``world`` entry with a relative world file or extract path made relative to ``folder``."""
    prefix = "osm:" if osm_ref(world) is not None else ""
    target = world[len(prefix):]
    if not (prefix or target.endswith((".yaml", ".yml"))) or Path(target).is_absolute():
        return world
    return prefix + str(folder / target)


def place_destination(mission: Mission) -> Mission:
    """``mission`` with a destination given by address at that address's coordinates (validated again);
    unchanged if it has coordinates. Raises ConfigError (``destination.address``) for an unknown address."""
    d = mission.destination
    if d.resolved:
        return mission
    try:
        a = address_named(load_world(mission.world), d.address)
    except KeyError as err:
        raise ConfigError("destination.address", err.args[0]) from None
    placed = dataclasses.replace(mission, destination=Destination(a.north_m, a.east_m, a.name))
    try:
        placed.validate()
    except ConfigError as err:
        raise ConfigError(err.field, f"{err.reason} (the address {a.name!r} is at north {a.north_m:g}, "
                                     f"east {a.east_m:g})") from None
    return placed


REPO_MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def resolve_mission(mission: str | Path | Mission) -> Mission:
    """A Mission, a path to a mission YAML, or the name of a shipped one (``D1``)."""
    if isinstance(mission, Mission):
        return place_destination(mission)
    path = Path(mission)
    if not path.exists() and (REPO_MISSIONS / path.name).exists():
        path = REPO_MISSIONS / path.name
    elif not path.exists() and (REPO_MISSIONS / f"{mission}.yaml").exists():
        path = REPO_MISSIONS / f"{mission}.yaml"
    return load_mission(path)
