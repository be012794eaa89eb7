"""OpenStreetMap extracts as worlds: real footprints, trees, lines, fences, streets and house numbers.

``load_osm(path)`` reads OSM XML (``.osm`` as openstreetmap.org exports it, or ``.osm.gz`` / ``.osm.bz2``) into a
``sim.world.WorldSpec`` and a ``LoadReport`` of what it took, what it left out and why. North/east metres are
PX4's projection (``sim.geodesy.MapProjection``) about the extract's centre -- the middle of its ``<bounds>``,
else of its nodes -- or a given origin; the spec records that origin (``origin_deg``), so a mission's ``home`` is
its latitude and longitude and an order by latitude and longitude lands on the real spot.

What becomes what:

- **Buildings**: closed ways tagged ``building`` or ``building:part`` (not ``no``) and multipolygon relations so
  tagged (outer rings stitched from their ways, inner rings as courtyards), as ``Building`` prisms of their exact
  footprints. A building some of whose nodes or member ways the file lacks is left out (counted in ``missing``);
  one whose outline is not a simple polygon too (``invalid``); a courtyard that touches its outline is filled in
  (``holes_filled``: solid is the safe side).
- **Heights** (the rule; ``heights`` counts the buildings by the step that set theirs):
  1. ``height`` (metres; ``"12"``, ``"12 m"``, ``"40 ft"``, ``"40'"``), the top of the roof;
  2. else ``building:levels`` x ``LEVEL_M`` plus the roof: ``roof:height``, else ``roof:levels`` x ``LEVEL_M``,
     else 0 for ``roof:shape=flat`` and ``ROOF_M`` for any other roof or none said;
  3. else a default by the building's type (``TYPE_HEIGHT_M``), ``OTHER_HEIGHT_M`` for any other.
  The walls start at ``min_height``, else ``building:min_level`` x ``LEVEL_M``, else on the ground.
- **Trees**: ``natural=tree`` nodes (``height`` the canopy's top, ``diameter_crown`` its width, ``circumference``
  the trunk's), ``natural=tree_row`` ways (a tree every ``TREE_ROW_SPACING_M`` unless its nodes are trees
  themselves), and ``natural=wood`` / ``landuse=forest`` areas as one canopy volume each (``Woodland``, from the
  ground to ``height`` or ``WOOD_HEIGHT_M``).
- **Lines**: ``power=line|minor_line``, ``communication=line`` and ``telecom=line`` ways: a pole at every node
  (its ``height``, else ``LINE_POLE_HEIGHT_M`` by line type) and between two poles a cable hung
  ``CABLE_DROP_M`` below their tops that sags by ``SAG_FRACTION`` of the span at its middle (a parabola drawn as
  ``CABLE_PIECES`` straight pieces). Spans with neither end within ``NEAR_M`` of the extract are left out.
- **Barriers**: ``barrier=wall|fence|hedge|retaining_wall|city_wall`` ways as thin walls, edge by edge
  (``BARRIER_M``: height and thickness by kind; a ``height`` tag wins).
- **Streets**: ``highway`` ways of the kinds in ``ROAD_WIDTH_M`` (not areas), edge by edge, cut to the
  extract's bounds: named by ``name``, else ``"way ID"``; ``width`` if tagged.
- **Addresses**: ``addr:housenumber`` and ``addr:street`` (or ``addr:place``) on a building, else on a node inside
  its outline or on it; the first such node (by id) names it, others are counted (``address_points_extra``);
  points in no building are counted too. ``sim.addresses`` puts each delivery point on the side facing its
  street.

The file is read once, whole; an extract more than ``MAX_EXTENT_M`` across is refused (``max_extent_m``
overrides). Every failure is an ``OsmError`` naming the file and what was expected.
"""

from __future__ import annotations

import bz2
import gzip
import math
import re
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.geodesy import MapProjection
from sim.polygon import footprint_problem, holes_problem, point_inside, signed_area
from sim.world import (
    Building,
    Cable,
    GardenFence,
    Pole,
    Street,
    Tree,
    Woodland,
    WorldError,
    WorldSpec,
)

ATTRIBUTION = "© OpenStreetMap contributors, ODbL"
"""What a world from OpenStreetMap must say where it is shown (https://www.openstreetmap.org/copyright)."""
MAX_EXTENT_M = 2000.0
"""The widest extract taken by default, metres (north-south or east-west)."""
LEVEL_M = 3.0
"""Height of a storey, metres."""
ROOF_M = 2.0
"""A roof's height where the levels are tagged and the roof is not flat or not said, metres."""
TYPE_HEIGHT_M = {
    "house": 8.0, "detached": 8.0, "semidetached_house": 8.0, "terrace": 8.0, "residential": 8.0,
    "farm": 8.0, "bungalow": 5.0, "static_caravan": 3.0, "cabin": 4.0, "hut": 3.0,
    "garage": 3.0, "garages": 3.0, "shed": 3.0, "carport": 3.0, "roof": 4.0, "kiosk": 3.0, "greenhouse": 3.0,
    "apartments": 14.0, "dormitory": 14.0, "hotel": 14.0, "office": 14.0, "hospital": 14.0,
    "commercial": 8.0, "retail": 8.0, "supermarket": 8.0, "industrial": 10.0, "warehouse": 10.0,
    "school": 10.0, "kindergarten": 5.0, "university": 14.0, "public": 10.0, "civic": 10.0,
    "church": 20.0, "cathedral": 30.0, "chapel": 8.0, "mosque": 15.0, "temple": 10.0,
    "barn": 8.0, "farm_auxiliary": 6.0, "stable": 6.0, "train_station": 10.0, "transportation": 8.0,
    "service": 4.0, "toilets": 3.0, "garden_house": 3.0,
}
"""A building's height by its ``building`` value where neither ``height`` nor ``building:levels`` says, metres
(two storeys and a roof for a house)."""
OTHER_HEIGHT_M = 8.0
"""The height of a building of any other type (``building=yes`` and the like), metres."""
MAX_HEIGHT_M = 500.0
"""A height tag above this (or at or below 0) is taken as a mistake and the next step of the rule used."""
TREE_ROW_SPACING_M = 6.0
WOOD_HEIGHT_M = 15.0
LINE_POLE_HEIGHT_M = {"power=line": 25.0, "power=minor_line": 9.0, "communication=line": 7.0,
                      "telecom=line": 7.0}
"""The poles' height by line type where a pole's node has no ``height``, metres (a transmission line's
towers, a distribution line's and a telephone line's poles)."""
LINE_POLE_RADIUS_M = {"power=line": 1.5, "power=minor_line": 0.15, "communication=line": 0.12,
                      "telecom=line": 0.12}
CABLE_RADIUS_M = {"power=line": 0.015, "power=minor_line": 0.01, "communication=line": 0.008,
                  "telecom=line": 0.008}
CABLE_DROP_M = 0.3
"""The cables hang this far below the poles' tops, metres."""
SAG_FRACTION = 0.02
"""A cable's sag at the middle of its span as a fraction of the span (distribution lines sag 1-3 %)."""
CABLE_PIECES = 4
NEAR_M = 50.0
"""Lines and barriers are kept where they come within this of the extract's bounds, metres."""
BARRIER_M = {"wall": (2.0, 0.3), "fence": (1.5, 0.1), "hedge": (1.5, 1.0), "retaining_wall": (1.0, 0.4),
             "city_wall": (5.0, 1.5)}
"""(height, thickness) of a barrier by kind, metres."""
ROAD_WIDTH_M = {
    "motorway": 20.0, "trunk": 14.0, "primary": 12.0, "secondary": 10.0, "tertiary": 9.0,
    "unclassified": 7.0, "residential": 7.0, "living_street": 6.0, "service": 4.0, "pedestrian": 6.0,
    "track": 3.0, "road": 7.0, "motorway_link": 8.0, "trunk_link": 8.0, "primary_link": 8.0,
    "secondary_link": 7.0, "tertiary_link": 7.0, "busway": 7.0,
}
"""The ``highway`` kinds taken as streets and their widths where no ``width`` is tagged, metres."""
MIN_SEGMENT_M = 0.5
"""A street or barrier edge shorter than this (after cutting to the bounds) is left out, metres."""


class OsmError(WorldError):
    """An OpenStreetMap extract that cannot be a world: names the file and what was expected."""

    def __init__(self, path, message: str):
        super().__init__("", f"{path}: {message}")
        self.path = str(path)


@dataclass
class LoadReport:
    """What ``load_osm`` took from an extract, what it left out and why."""

    path: str
    nodes: int = 0
    ways: int = 0
    relations: int = 0
    buildings: int = 0
    """Prisms made, ``building`` and ``building:part`` both."""
    building_parts: int = 0
    relation_buildings: int = 0
    heights: Counter = field(default_factory=Counter)
    """Buildings by the step of the height rule that set their height: ``height``, ``levels``, ``type``."""
    bad_tags: Counter = field(default_factory=Counter)
    """Tags whose value could not be read (``height``, ``building:levels``, ...) and were passed over."""
    missing: int = 0
    """Buildings left out because the file lacks some of their nodes or member ways."""
    invalid: list = field(default_factory=list)
    """(way or relation id, why) of buildings whose outline is not a simple polygon."""
    open_ways: int = 0
    holes: int = 0
    holes_filled: int = 0
    trees: int = 0
    tree_rows: int = 0
    woods: int = 0
    lines: int = 0
    poles: int = 0
    spans: int = 0
    barriers: int = 0
    streets: int = 0
    """Street ways taken (each one or more straight segments)."""
    ways_missing_nodes: int = 0
    """Non-building ways (streets, lines, barriers, woods) left out for lacking nodes."""
    addressed: int = 0
    """Buildings with an address (their own tags or a node's)."""
    address_points_used: int = 0
    address_points_extra: int = 0
    address_points_outside: int = 0
    unaddressed: int = 0
    """Buildings with no address."""

    def summary(self) -> str:
        """A few lines for a person."""
        h = ", ".join(f"{k} {v}" for k, v in sorted(self.heights.items()))
        lines = [f"{self.path}: {self.buildings} buildings ({self.building_parts} parts, {self.relation_buildings} "
                 f"from relations, {self.holes} courtyards); heights by {h or 'nothing'}",
                 f"  left out: {self.missing} buildings lacking nodes, {len(self.invalid)} invalid outlines, "
                 f"{self.open_ways} unclosed, {self.holes_filled} courtyards filled, {self.ways_missing_nodes} "
                 "other ways lacking nodes",
                 f"  {self.trees} trees ({self.tree_rows} rows), {self.woods} woods, {self.lines} lines "
                 f"({self.poles} poles, {self.spans} spans), {self.barriers} barrier edges, {self.streets} streets",
                 f"  addresses: {self.addressed} buildings ({self.address_points_used} from address points, "
                 f"{self.address_points_extra} more points in an addressed building, {self.address_points_outside}"
                 f" in no building), {self.unaddressed} buildings without one"]
        if self.bad_tags:
            lines.append("  tags passed over: " + ", ".join(f"{k} x{v}" for k, v in sorted(self.bad_tags.items())))
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Reading the file
# ---------------------------------------------------------------------------------------------


@dataclass
class _Osm:
    nodes: dict
    """id -> (lat, lon)"""
    node_tags: dict
    """id -> tags, for tagged nodes"""
    ways: dict
    """id -> (node ids, tags)"""
    relations: list
    """(id, [(type, ref, role)], tags)"""
    bounds: tuple | None
    """(minlat, minlon, maxlat, maxlon)"""


def _open(path: Path):
    name = path.name.lower()
    if name.endswith(".pbf"):
        raise OsmError(path, "is a PBF extract: convert it to OSM XML first (osmium cat FILE.osm.pbf -o FILE.osm)")
    if name.endswith(".gz"):
        return gzip.open(path)
    if name.endswith(".bz2"):
        return bz2.open(path)
    return open(path, "rb")


def _read(path: Path) -> _Osm:
    if not path.is_file():
        raise OsmError(path, "no such file (expected an OpenStreetMap extract, .osm, .osm.gz or .osm.bz2)")
    nodes, node_tags, ways, relations, bounds = {}, {}, {}, [], None
    root = None
    try:
        with _open(path) as f:
            for event, el in ET.iterparse(f, events=("start", "end")):
                if event == "start":
                    if root is None:
                        root = el.tag
                        if root != "osm":
                            raise OsmError(path, f"is not OpenStreetMap XML: its root element is <{root}>, "
                                                 "expected <osm>")
                    continue
                tag = el.tag
                if tag == "node":
                    nid = int(el.get("id"))
                    if el.get("lat") is not None:
                        nodes[nid] = (float(el.get("lat")), float(el.get("lon")))
                    tags = _tags(el)
                    if tags:
                        node_tags[nid] = tags
                    el.clear()
                elif tag == "way":
                    ways[int(el.get("id"))] = ([int(n.get("ref")) for n in el.iter("nd")], _tags(el))
                    el.clear()
                elif tag == "relation":
                    members = [(m.get("type"), int(m.get("ref")), m.get("role") or "") for m in el.iter("member")]
                    relations.append((int(el.get("id")), members, _tags(el)))
                    el.clear()
                elif tag == "bounds":
                    bounds = tuple(float(el.get(k)) for k in ("minlat", "minlon", "maxlat", "maxlon"))
    except ET.ParseError as e:
        raise OsmError(path, f"is not XML ({e}); expected OpenStreetMap XML (.osm)") from None
    except (OSError, EOFError) as e:
        raise OsmError(path, f"cannot be read ({e})") from None
    except (TypeError, ValueError) as e:
        raise OsmError(path, f"has an element without a readable id, lat, lon or ref ({e})") from None
    if root is None:
        raise OsmError(path, "is empty; expected OpenStreetMap XML (.osm)")
    return _Osm(nodes, node_tags, ways, relations, bounds)


def _tags(el) -> dict:
    return {t.get("k"): t.get("v") for t in el.iter("tag")}


_NUMBER = re.compile(r"^\s*([0-9]+(?:[.,][0-9]+)?)\s*(m|metres|meters|ft|feet|')?\s*$")


def _metres(text: str | None) -> float | None:
    """A length tag in metres ("12", "12.5 m", "40 ft", "40'"); None if it says no number."""
    if text is None:
        return None
    m = _NUMBER.match(text)
    if m is None:
        return None
    value = float(m.group(1).replace(",", "."))
    return value * 0.3048 if m.group(2) in ("ft", "feet", "'") else value


def _tagged_length(tags: dict, key: str, report: LoadReport, scale: float = 1.0) -> float | None:
    """``tags[key]`` as metres (times ``scale``, for levels), None if absent; an unreadable or implausible value
    is counted in ``report.bad_tags`` and taken as absent."""
    if key not in tags:
        return None
    value = _metres(tags[key]) if scale == 1.0 else _levels(tags[key])
    if value is None or not 0.0 <= value * scale <= MAX_HEIGHT_M:
        report.bad_tags[key] += 1
        return None
    return value * scale


def _levels(text: str) -> float | None:
    try:
        value = float(text.strip().replace(",", "."))
    except ValueError:
        return None
    return value if math.isfinite(value) else None


# ---------------------------------------------------------------------------------------------
# Heights
# ---------------------------------------------------------------------------------------------


def building_height(tags: dict, report: LoadReport) -> tuple[float, float, str]:
    """(height_m, min_height_m, the rule's step) of a building from its tags (the module docstring's rule)."""
    height = _tagged_length(tags, "height", report)
    step = "height"
    if not height:
        levels = _tagged_length(tags, "building:levels", report, LEVEL_M)
        if levels:
            roof = _tagged_length(tags, "roof:height", report)
            if roof is None:
                roof = _tagged_length(tags, "roof:levels", report, LEVEL_M)
            if roof is None:
                roof = 0.0 if tags.get("roof:shape") == "flat" else ROOF_M
            height, step = levels + roof, "levels"
        else:
            kind = tags.get("building") or tags.get("building:part") or "yes"
            height, step = TYPE_HEIGHT_M.get(kind, OTHER_HEIGHT_M), "type"
    low = _tagged_length(tags, "min_height", report)
    if low is None:
        low = _tagged_length(tags, "building:min_level", report, LEVEL_M)
    if low is None or low >= height:
        if low is not None:
            report.bad_tags["min_height"] += 1
        low = 0.0
    return round(height, 3), round(low, 3), step


# ---------------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------------


class _Frame:
    """The projection and the extract's rectangle in it."""

    def __init__(self, osm: _Osm, origin_deg, path: Path, max_extent_m: float):
        ids = np.fromiter(osm.nodes.keys(), np.int64, len(osm.nodes))
        lat = np.fromiter((v[0] for v in osm.nodes.values()), float, len(osm.nodes))
        lon = np.fromiter((v[1] for v in osm.nodes.values()), float, len(osm.nodes))
        if osm.bounds is not None:
            lat0, lon0, lat1, lon1 = osm.bounds
        elif osm.nodes:
            lat0, lon0, lat1, lon1 = lat.min(), lon.min(), lat.max(), lon.max()
        else:
            raise OsmError(path, "has no nodes; expected an extract with buildings and streets")
        centre = ((lat0 + lat1) / 2, (lon0 + lon1) / 2) if origin_deg is None else tuple(origin_deg)
        self.origin_deg = (round(float(centre[0]), 7), round(float(centre[1]), 7))
        self.projection = MapProjection(*self.origin_deg)
        n, e = self.projection.project_many([lat0, lat0, lat1, lat1], [lon0, lon1, lon0, lon1])
        self.box = (float(n.min()), float(e.min()), float(n.max()), float(e.max()))
        across = max(self.box[2] - self.box[0], self.box[3] - self.box[1])
        if across > max_extent_m:
            raise OsmError(path, f"is {self.box[2] - self.box[0]:.0f} m x {self.box[3] - self.box[1]:.0f} m "
                                 f"(north x east) across; the simulator takes extracts up to {max_extent_m:g} m "
                                 "(cut a smaller one, or raise max_extent_m)")
        n, e = self.projection.project_many(lat, lon)
        self.ne = dict(zip(ids.tolist(), zip(np.round(n, 3).tolist(), np.round(e, 3).tolist())))

    def points(self, node_ids) -> list | None:
        """North/east of the nodes, None if the file lacks any."""
        try:
            return [self.ne[i] for i in node_ids]
        except KeyError:
            return None

    def near(self, p, margin_m: float = NEAR_M) -> bool:
        n0, e0, n1, e1 = self.box
        return n0 - margin_m <= p[0] <= n1 + margin_m and e0 - margin_m <= p[1] <= e1 + margin_m

    def clip(self, a, b):
        """The part of segment a-b inside the box (Liang-Barsky), None if none."""
        n0, e0, n1, e1 = self.box
        t0, t1 = 0.0, 1.0
        dn, de = b[0] - a[0], b[1] - a[1]
        for p, q in ((-dn, a[0] - n0), (dn, n1 - a[0]), (-de, a[1] - e0), (de, e1 - a[1])):
            if p == 0.0:
                if q < 0.0:
                    return None
                continue
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                return None
        return ((round(a[0] + t0 * dn, 3), round(a[1] + t0 * de, 3)),
                (round(a[0] + t1 * dn, 3), round(a[1] + t1 * de, 3)))


def _ring(points) -> list:
    """An outline's vertices: consecutive repeats and the closing vertex dropped."""
    ring = []
    for p in points:
        if not ring or p != ring[-1]:
            ring.append(p)
    if len(ring) > 1 and ring[0] == ring[-1]:
        ring.pop()
    return ring


def _stitch(ways: list[list]) -> list[list] | None:
    """Closed rings from ways of node ids joined end to end (a multipolygon's members); None if they do not close."""
    left = [list(w) for w in ways if len(w) >= 2]
    rings = []
    while left:
        ring = left.pop(0)
        while ring[0] != ring[-1]:
            for k, w in enumerate(left):
                if w[0] == ring[-1]:
                    ring += w[1:]
                elif w[-1] == ring[-1]:
                    ring += w[::-1][1:]
                else:
                    continue
                left.pop(k)
                break
            else:
                return None
        rings.append(ring)
    return rings


# ---------------------------------------------------------------------------------------------
# Features
# ---------------------------------------------------------------------------------------------


def _is_building(tags: dict) -> bool:
    return tags.get("building", "no") != "no" or tags.get("building:part", "no") != "no"


@dataclass
class _Outline:
    """A building before its address: where it came from, its tags, outline and courtyards."""

    ref: str
    tags: dict
    ring: list
    holes: list
    node_ids: frozenset


def _outlines(osm: _Osm, frame: _Frame, report: LoadReport) -> list[_Outline]:
    found = []
    for wid, (nds, tags) in osm.ways.items():
        if not _is_building(tags):
            continue
        if len(nds) < 4 or nds[0] != nds[-1]:
            report.open_ways += 1
            continue
        pts = frame.points(nds)
        if pts is None:
            report.missing += 1
            continue
        found.append(_Outline(f"way {wid}", tags, _ring(pts), [], frozenset(nds)))
    for rid, members, tags in osm.relations:
        if tags.get("type") != "multipolygon" or not _is_building(tags):
            continue
        member_ways = [(osm.ways.get(ref), role) for kind, ref, role in members if kind == "way"]
        if any(w is None for w, _ in member_ways) or not member_ways:
            report.missing += 1
            continue
        outer = _stitch([w[0] for w, role in member_ways if role != "inner"])
        inner = _stitch([w[0] for w, role in member_ways if role == "inner"])
        rings = None if outer is None or inner is None else [frame.points(r) for r in outer + inner]
        if rings is None or any(r is None for r in rings):
            report.missing += 1
            continue
        outer_rings, inner_rings = [_ring(r) for r in rings[:len(outer)]], [_ring(r) for r in rings[len(outer):]]
        node_ids = frozenset(n for w, _ in member_ways for n in w[0])
        for k, ring in enumerate(outer_rings):
            holes = [h for h in inner_rings if h and point_inside(h[0], ring)]
            found.append(_Outline(f"relation {rid}" + (f" ring {k}" if len(outer_rings) > 1 else ""), tags, ring,
                                  holes, node_ids))
            report.relation_buildings += 1
    return found


def _buildings(osm: _Osm, frame: _Frame, report: LoadReport) -> list[Building]:
    outlines = []
    for o in _outlines(osm, frame, report):
        problem = footprint_problem(o.ring)
        if problem is not None:
            report.invalid.append((o.ref, problem))
            continue
        if o.holes and holes_problem(o.ring, o.holes) is not None:
            report.holes_filled += len(o.holes)
            o.holes = []
        outlines.append(o)
    numbers = _address_points(osm, frame, outlines, report)
    buildings = []
    for o, (number, street) in zip(outlines, numbers):
        height, low, step = building_height(o.tags, report)
        report.heights[step] += 1
        report.holes += len(o.holes)
        report.building_parts += "building:part" in o.tags and o.tags.get("building", "no") == "no"
        ring = o.ring if signed_area(o.ring) > 0.0 else o.ring[::-1]
        buildings.append(Building(tuple(ring), height, low, tuple(tuple(h) for h in o.holes), number, street))
    report.buildings = len(buildings)
    report.addressed = sum(1 for b in buildings if b.housenumber)
    report.unaddressed = len(buildings) - report.addressed
    return buildings


def _address_of(tags: dict) -> tuple[str, str] | None:
    number = (tags.get("addr:housenumber") or "").strip()
    street = (tags.get("addr:street") or tags.get("addr:place") or "").strip()
    return (number, street) if number and street else None


def _address_points(osm: _Osm, frame: _Frame, outlines: list[_Outline], report: LoadReport) -> list[tuple[str, str]]:
    """(house number, street) of each outline ("", "" for none): its own tags, else the first address node (by id)
    inside it or on it."""
    own = [_address_of(o.tags) for o in outlines]
    boxes = np.array([[min(p[0] for p in o.ring), min(p[1] for p in o.ring), max(p[0] for p in o.ring),
                       max(p[1] for p in o.ring)] for o in outlines]).reshape(-1, 4)
    taken: list = [None] * len(outlines)
    points = sorted((nid, a) for nid, tags in osm.node_tags.items()
                    if not _is_building(tags) and (a := _address_of(tags)) is not None)
    for nid, address in points:
        p = frame.ne.get(nid)
        if p is None:
            continue
        hits = np.flatnonzero((boxes[:, 0] <= p[0]) & (p[0] <= boxes[:, 2]) & (boxes[:, 1] <= p[1])
                              & (p[1] <= boxes[:, 3]))
        home = next((int(k) for k in hits if nid in outlines[k].node_ids or point_inside(p, outlines[k].ring)), None)
        if home is None:
            report.address_points_outside += 1
        elif own[home] is not None or taken[home] is not None:
            report.address_points_extra += 1
        else:
            taken[home] = address
            report.address_points_used += 1
    return [own[k] or taken[k] or ("", "") for k in range(len(outlines))]



def _trees(osm: _Osm, frame: _Frame, report: LoadReport) -> list[Tree]:
    trees = []
    for nid, tags in sorted(osm.node_tags.items()):
        if tags.get("natural") == "tree" and nid in frame.ne and frame.near(frame.ne[nid], 0.0):
            trees.append(_tree(frame.ne[nid], tags, report))
    for _wid, (nds, tags) in sorted(osm.ways.items()):
        if tags.get("natural") != "tree_row":
            continue
        pts = frame.points(nds)
        if pts is None:
            report.ways_missing_nodes += 1
            continue
        report.tree_rows += 1
        if any(osm.node_tags.get(n, {}).get("natural") == "tree" for n in nds):
            continue  # its trees are mapped one by one
        for a, b in zip(pts, pts[1:]):
            length = math.dist(a, b)
            for s in np.arange(0.0, length, TREE_ROW_SPACING_M):
                p = (round(a[0] + (b[0] - a[0]) * s / length, 3), round(a[1] + (b[1] - a[1]) * s / length, 3))
                if frame.near(p, 0.0):
                    trees.append(_tree(p, tags, report))
    report.trees = len(trees)
    return trees


def _tree(ne, tags: dict, report: LoadReport) -> Tree:
    """A tree at ``ne``: ``height`` its top (the canopy from 30 % of it, the trunk to half of it), ``diameter_crown``
    its canopy's width, ``circumference`` its trunk's girth; ``sim.world.Tree``'s defaults for what is not said."""
    kw = {}
    height = _tagged_length(tags, "height", report)
    if height and height >= 1.0:
        kw.update(canopy_top_m=height, canopy_bottom_m=round(0.3 * height, 3), trunk_height_m=round(0.5 * height, 3))
    crown = _tagged_length(tags, "diameter_crown", report)
    if crown and crown >= 0.5:
        kw["canopy_radius_m"] = round(crown / 2, 3)
    girth = _tagged_length(tags, "circumference", report)
    if girth and 0.1 <= girth <= 20.0:
        kw["trunk_radius_m"] = round(girth / (2 * math.pi), 3)
    return Tree(ne[0], ne[1], **kw)


def _woods(osm: _Osm, frame: _Frame, report: LoadReport) -> list[Woodland]:
    woods = []
    for wid, (nds, tags) in sorted(osm.ways.items()):
        if tags.get("natural") != "wood" and tags.get("landuse") != "forest":
            continue
        if len(nds) < 4 or nds[0] != nds[-1]:
            continue
        pts = frame.points(nds)
        if pts is None:
            report.ways_missing_nodes += 1
            continue
        ring = _ring(pts)
        if footprint_problem(ring) is not None:
            report.invalid.append((f"way {wid} (wood)", footprint_problem(ring)))
            continue
        height = _tagged_length(tags, "height", report) or WOOD_HEIGHT_M
        woods.append(Woodland(tuple(ring if signed_area(ring) > 0.0 else ring[::-1]), height))
    report.woods = len(woods)
    return woods


def _line_kind(tags: dict) -> str | None:
    for key, values in (("power", ("line", "minor_line")), ("communication", ("line",)), ("telecom", ("line",))):
        if tags.get(key) in values:
            return f"{key}={tags[key]}"
    return None


def _lines(osm: _Osm, frame: _Frame, report: LoadReport) -> tuple[list[Pole], list[Cable]]:
    """Poles at a line's nodes and sagging cables between them (the module docstring)."""
    poles: dict = {}
    cables = []
    for _wid, (nds, tags) in sorted(osm.ways.items()):
        kind = _line_kind(tags)
        if kind is None:
            continue
        pts = frame.points(nds)
        if pts is None:
            report.ways_missing_nodes += 1
            continue
        spans = [(i, i + 1) for i in range(len(nds) - 1)
                 if nds[i] != nds[i + 1] and (frame.near(pts[i]) or frame.near(pts[i + 1]))]
        if not spans:
            continue
        report.lines += 1
        for i, j in spans:
            for k in (i, j):
                if nds[k] not in poles:
                    height = _tagged_length(osm.node_tags.get(nds[k], {}), "height", report)
                    poles[nds[k]] = Pole(pts[k][0], pts[k][1], height if height and height > 1.0
                                         else LINE_POLE_HEIGHT_M[kind], LINE_POLE_RADIUS_M[kind])
            a, b = poles[nds[i]], poles[nds[j]]
            cables += _sagging((a.north_m, a.east_m, a.height_m - CABLE_DROP_M),
                               (b.north_m, b.east_m, b.height_m - CABLE_DROP_M), CABLE_RADIUS_M[kind])
            report.spans += 1
    report.poles = len(poles)
    return list(poles.values()), cables


def _sagging(a, b, radius_m: float) -> list[Cable]:
    """A cable from ``a`` to ``b`` ([north, east, alt] metres) hanging ``SAG_FRACTION`` of its span lower at the
    middle, a parabola as ``CABLE_PIECES`` straight pieces."""
    span = math.dist(a[:2], b[:2])
    sag = SAG_FRACTION * span
    points = []
    for k in range(CABLE_PIECES + 1):
        t = k / CABLE_PIECES
        points.append(tuple(round(a[i] + t * (b[i] - a[i]) - (4.0 * sag * t * (1.0 - t) if i == 2 else 0.0), 3)
                            for i in range(3)))
    return [Cable(p, q, radius_m) for p, q in zip(points, points[1:]) if p != q]


def _barriers(osm: _Osm, frame: _Frame, report: LoadReport) -> list[GardenFence]:
    fences = []
    for _wid, (nds, tags) in sorted(osm.ways.items()):
        kind = tags.get("barrier")
        if kind not in BARRIER_M:
            continue
        pts = frame.points(nds)
        if pts is None:
            report.ways_missing_nodes += 1
            continue
        height, thickness = BARRIER_M[kind]
        tagged = _tagged_length(tags, "height", report)
        height = tagged if tagged and tagged >= 0.3 else height
        for a, b in zip(pts, pts[1:]):
            if math.dist(a, b) >= MIN_SEGMENT_M and (frame.near(a) or frame.near(b)):
                fences.append(GardenFence(a, b, height, thickness))
    report.barriers = len(fences)
    return fences


def _streets(osm: _Osm, frame: _Frame, report: LoadReport) -> list[Street]:
    streets = []
    for wid, (nds, tags) in sorted(osm.ways.items()):
        kind = tags.get("highway")
        if kind not in ROAD_WIDTH_M or tags.get("area") == "yes":
            continue
        pts = frame.points(nds)
        if pts is None:
            report.ways_missing_nodes += 1
            continue
        name = (tags.get("name") or "").strip() or f"way {wid}"
        width = _tagged_length(tags, "width", report)
        width = width if width and width >= 2.0 else ROAD_WIDTH_M[kind]
        pieces = []
        for a, b in zip(pts, pts[1:]):
            cut = frame.clip(a, b)
            if cut is not None and math.dist(*cut) >= MIN_SEGMENT_M:
                pieces.append(Street(name, cut[0], cut[1], width))
        if pieces:
            streets += pieces
            report.streets += 1
    return streets


# ---------------------------------------------------------------------------------------------
# The world
# ---------------------------------------------------------------------------------------------


def load_osm(path: str | Path, origin_deg: tuple[float, float] | None = None,
             max_extent_m: float = MAX_EXTENT_M) -> tuple[WorldSpec, LoadReport]:
    """The extract at ``path`` as a world spec (projected about ``origin_deg``, default the extract's centre) and
    the report of what it took. ``OsmError`` naming the file for anything that is not an extract the simulator
    can fly: not XML, not OSM, no buildings, most buildings lacking their nodes, more than ``max_extent_m``
    across."""
    path = Path(path)
    osm = _read(path)
    report = LoadReport(str(path), len(osm.nodes), len(osm.ways), len(osm.relations))
    frame = _Frame(osm, origin_deg, path, max_extent_m)
    buildings = _buildings(osm, frame, report)
    if report.missing and report.missing >= len(buildings):
        raise OsmError(path, f"lacks the nodes of most of its buildings ({report.missing} of "
                             f"{report.missing + len(buildings)} incomplete); expected an extract with its ways' "
                             "nodes (as openstreetmap.org's export or osmium extract --strategy complete_ways)")
    if not buildings:
        raise OsmError(path, f"has no buildings ({report.ways} ways, {report.relations} relations; "
                             f"{len(report.invalid)} building outlines invalid): expected ways or multipolygons "
                             "tagged building=*")
    poles, cables = _lines(osm, frame, report)
    streets = _streets(osm, frame, report)
    if not streets:
        raise OsmError(path, "has no streets (ways tagged highway=residential, service, ... inside its bounds): "
                             "expected at least one, for the addresses and the starts")
    spec = WorldSpec(name=extract_name(path), streets=tuple(streets), trees=tuple(_trees(osm, frame, report)),
                     poles=tuple(poles), cables=tuple(cables), fences=tuple(_barriers(osm, frame, report)),
                     buildings=tuple(buildings), woods=tuple(_woods(osm, frame, report)),
                     origin_deg=frame.origin_deg, source=f"{ATTRIBUTION} ({path.name})")
    try:
        for group in (spec.streets, spec.trees, spec.poles, spec.cables, spec.fences, spec.buildings, spec.woods):
            for item in group:
                item.validate()
    except WorldError as e:
        raise OsmError(path, f"made an invalid {type(item).__name__} ({e})") from None
    return spec, report


def extract_name(path: str | Path) -> str:
    """An extract's name: its file name without the compression and OSM suffixes (``krems.osm.gz`` -> ``krems``)."""
    name = Path(path).name
    for suffix in (".gz", ".bz2", ".osm", ".xml"):
        name = name.removesuffix(suffix)
    return name
