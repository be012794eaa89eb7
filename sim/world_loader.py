"""Worlds by name: what a mission's ``world`` entry names, resolved to a compiled ``sim.world.World``.

A name is a built-in world (``neighborhood``: ``sim/worlds/NAME.yaml``), a generated one (``procedural:SEED``,
``sim.worldgen``; ``town:SEED``, ``sim.towngen``), a real place (``osm:PATH``, an OpenStreetMap extract,
``sim.osm``) or a path to a world file (``.yaml``). This module knows every generator; ``sim.world`` knows none
of them.
"""

from __future__ import annotations

import functools
from pathlib import Path

from sim.osm import load_osm
from sim.towngen import generate_town
from sim.world import BUILTIN_DIR, World, WorldError, WorldSpec, compile_world, load_world_spec
from sim.worldgen import CLEAR_RADIUS_M, clear_columns, generate_neighborhood

OSM = "osm"
"""A real place's world name: ``osm:PATH`` (an extract, ``.osm``, ``.osm.gz`` or ``.osm.bz2``)."""
OSM_SUFFIXES = (".osm", ".osm.gz", ".osm.bz2")
GENERATED = ("procedural", "town")
"""Families of generated worlds, named ``FAMILY:SEED``: ``procedural`` (``sim.worldgen``: one street plan, what
stands on it drawn from the seed) and ``town`` (``sim.towngen``: the plan drawn from the seed too)."""


def generated_ref(ref: str) -> tuple[str, int] | None:
    """``(family, seed)`` of a generated world's name (``town:12``), None for any other world name; WorldError
    (field ``world``) for a generated family with a bad seed."""
    family, sep, seed = ref.partition(":")
    if not sep or family not in GENERATED:
        return None
    if not seed.isdigit():
        raise WorldError("world", f"expected {family}:<seed, an integer >= 0>, got {ref!r}")
    return family, int(seed)


def osm_ref(ref: str) -> str | None:
    """The extract's path of a real place's name (``osm:PATH``), None for any other world name; WorldError (field
    ``world``) for ``osm:`` with no path."""
    family, sep, path = ref.partition(":")
    if not sep or family != OSM:
        return None
    if not path.strip():
        raise WorldError("world", f"expected osm:PATH (an OpenStreetMap extract, {', '.join(OSM_SUFFIXES)}), "
                                  f"got {ref!r}")
    return path


@functools.lru_cache(maxsize=64)
def osm_world(ref: str) -> World:
    """The real place ``osm:PATH`` as ``sim.osm.load_osm`` reads it, compiled, once per process (a world is
    immutable; its addresses, found once, are kept with it)."""
    return compile_world(load_osm(osm_ref(ref))[0])


def load_world(ref: str, keep_clear_ne_m: tuple[tuple[float, float], ...] = ()) -> World:
    """Resolve a mission's ``world`` entry: a built-in name, ``procedural:SEED``, ``town:SEED``, ``osm:PATH`` or a
    file path.

    ``keep_clear_ne_m`` (north, east) points are kept free of objects in generated worlds
    (start and destination); they are ignored for real places and files, which are taken as written.
    """
    if generated_ref(ref) is not None:
        return compile_world(clear_columns(generated_spec(ref), keep_clear_ne_m or ((0.0, 0.0),), CLEAR_RADIUS_M))
    if osm_ref(ref) is not None:
        return osm_world(ref)
    path = Path(ref)
    if not ref.endswith((".yaml", ".yml")):
        path = BUILTIN_DIR / f"{ref}.yaml"
        if not path.exists():
            names = sorted(p.stem for p in BUILTIN_DIR.glob("*.yaml"))
            raise WorldError("world", f"unknown built-in world {ref!r} (expected one of {names}, "
                                      "procedural:SEED, town:SEED, osm:PATH or a path to a .yaml file)")
    return compile_world(load_world_spec(path))


@functools.lru_cache(maxsize=4096)
def generated_spec(ref: str) -> WorldSpec:
    """The generated world ``ref`` (``procedural:SEED`` or ``town:SEED``) as generated, nothing cleared (kept, as a
    world is drawn again and again in training)."""
    found = generated_ref(ref)
    if found is None:
        raise WorldError("world", f"expected one of {[f + ':SEED' for f in GENERATED]}, got {ref!r}")
    family, seed = found
    if family == "town":
        return generate_town(seed)
    return generate_neighborhood(seed, keep_clear_ne_m=())


def load_mission_world(mission, ref: str | None = None) -> World:
    """The world of ``mission`` (``ref`` instead of its own ``world`` entry if given), with the mission's
    start and destination kept clear of objects in a procedural world -- but for a destination that is one
    of the world's addresses: those are clear by construction, and clearing there would take away the house
    (its delivery point lies ``SETBACK_M`` = the clear radius in front of it)."""
    keep = ((mission.start.north_m, mission.start.east_m),)
    if mission.destination.address is None:
        keep += ((mission.destination.north_m, mission.destination.east_m),)
    return load_world(ref or mission.world, keep_clear_ne_m=keep)
