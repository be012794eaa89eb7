"""A world as a map draws it from above: plain lists of north/east points (metres, the mission frame) for a page.

``map_of`` turns a world's objects (its ``WorldSpec``: streets, houses and buildings, woods, trees, poles, cables,
cars, garden fences) and its delivery points into JSON-ready lists, for a client that draws them itself (the
fleet's page, ``agent.page``): no map tiles, nothing fetched from anywhere. Points are ``[north_m, east_m]``, rounded
to the centimetre.
"""

from __future__ import annotations

import numpy as np

from sim.world import World, car_yaw_deg, footprint_corners_ne

DECIMALS = 2
"""Coordinates are rounded to the centimetre: enough for a map, and a town's map stays small."""


def _pt(p) -> list[float]:
    return [round(float(p[0]), DECIMALS), round(float(p[1]), DECIMALS)]


def _poly(points) -> list[list[float]]:
    return [_pt(p) for p in points]


def map_of(world: World, addresses=(), geofence=None) -> dict:
    """The map of ``world`` with ``addresses`` (``sim.addresses.Address``) and the ``geofence`` (``sim.mission``'s, or
    None): ``bounds`` ([north_min, east_min, north_max, east_max] about all of them),
    ``streets`` (name, centre line, width), ``buildings`` (outlines: the houses' footprints and the buildings'),
    ``courtyards``, ``woods``, ``trees`` ([north, east, canopy radius]), ``poles``, ``cables`` and ``fences`` (lines),
    ``cars`` (outlines), ``addresses`` (name, north, east) and ``geofence``."""
    spec = world.spec
    houses = [_poly(footprint_corners_ne((h.north_m, h.east_m), h.length_m / 2, h.width_m / 2, h.yaw_deg))
              for h in spec.houses]
    out = {
        "name": world.name, "source": spec.source,
        "streets": [{"name": s.name, "line": [_pt(s.from_m), _pt(s.to_m)], "width_m": s.width_m}
                    for s in spec.streets],
        "buildings": houses + [_poly(b.footprint_m) for b in spec.buildings],
        "courtyards": [_poly(h) for b in spec.buildings for h in b.holes_m],
        "woods": [_poly(w.footprint_m) for w in spec.woods],
        "trees": [[*_pt((t.north_m, t.east_m)), round(t.canopy_radius_m, DECIMALS)] for t in spec.trees],
        "poles": [_pt((p.north_m, p.east_m)) for p in spec.poles],
        "cables": [[_pt(c.from_m), _pt(c.to_m)] for c in spec.cables],
        "fences": [[_pt(f.from_m), _pt(f.to_m)] for f in spec.fences],
        "cars": [_poly(footprint_corners_ne((c.north_m, c.east_m), c.length_m / 2, c.width_m / 2, car_yaw_deg(c)))
                 for c in spec.cars],
        "addresses": [{"name": a.name, "north_m": round(a.north_m, DECIMALS), "east_m": round(a.east_m, DECIMALS)}
                      for a in addresses],
        "geofence": None if geofence is None else {
            "north_min_m": geofence.north_min_m, "north_max_m": geofence.north_max_m,
            "east_min_m": geofence.east_min_m, "east_max_m": geofence.east_max_m},
    }
    out["bounds"] = _bounds(world, geofence)
    return out


def _bounds(world: World, geofence) -> list[float]:
    """[north_min, east_min, north_max, east_max] about the world's objects, its streets and the fence (a 10 m square
    about the origin for an empty world)."""
    corners = [world.aabb[:, :2], world.aabb[:, 3:5]]
    corners += [np.array([s.from_m, s.to_m], float) for s in world.spec.streets]
    if geofence is not None:
        corners.append(np.array([[geofence.north_min_m, geofence.east_min_m],
                                 [geofence.north_max_m, geofence.east_max_m]]))
    every = np.concatenate(corners) if corners else np.zeros((0, 2))
    if len(every) == 0:
        return [-10.0, -10.0, 10.0, 10.0]
    return [round(float(v), DECIMALS) for v in (*every.min(axis=0), *every.max(axis=0))]
