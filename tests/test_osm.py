"""Real places: OpenStreetMap extracts read into worlds (``sim.osm``), their addresses (``sim.addresses``), their
projection (``sim.geodesy``) and what a mission in one gets (``sim.mission_loader``).

The extracts are real (``tests/data/osm/README.md`` says where each came from). The references here do not use
``sim.osm``: a building is counted straight from the XML, heights are read off the tags by hand, the projection
is checked against PROJ (``pyproj``), and depth against a ray march through the footprints (crossing number over
the outline and its courtyards: no triangles).
"""

from __future__ import annotations

import bz2
import gzip
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numba as nb
import numpy as np
import pytest

from sim.addresses import CLEARANCE_M, address_named, addresses_of, find_building_addresses
from sim.camera import CameraModel, render_depth
from sim.geodesy import MapProjection
from sim.geometry import nearest_obstacle, segment_clearance
from sim.mission import MissionError
from sim.mission_loader import load_mission
from sim.osm import ATTRIBUTION, LEVEL_M, ROOF_M, TYPE_HEIGHT_M, LoadReport, OsmError, building_height, load_osm
from sim.world import compile_world, dump_world_spec, load_world_spec
from sim.world_loader import load_world

DATA = Path(__file__).parent / "data" / "osm"
KIRCHBERG, OAKLAND, ABERDEEN = DATA / "kirchberg.osm", DATA / "west-oakland.osm.bz2", DATA / "aberdeen.osm.gz"
EXTRACTS = (KIRCHBERG, OAKLAND, ABERDEEN)


def _xml(path: Path):
    opener = gzip.open if path.name.endswith(".gz") else bz2.open if path.name.endswith(".bz2") else open
    with opener(path, "rb") as f:
        return ET.parse(f).getroot()


def complete_buildings(path: Path) -> int:
    """Buildings in the file whose geometry it holds whole: closed ways tagged building / building:part whose nodes
    are all there, and multipolygon buildings whose member ways and their nodes are all there."""
    root = _xml(path)
    nodes = {n.get("id") for n in root.iter("node")}
    ways = {w.get("id"): [nd.get("ref") for nd in w.iter("nd")] for w in root.iter("way")}

    def building(el) -> bool:
        tags = {t.get("k"): t.get("v") for t in el.iter("tag")}
        return tags.get("building", "no") != "no" or tags.get("building:part", "no") != "no"

    count = sum(1 for w in root.iter("way") if building(w) and ways[w.get("id")][0] == ways[w.get("id")][-1]
                and len(ways[w.get("id")]) >= 4 and all(r in nodes for r in ways[w.get("id")]))
    for rel in root.iter("relation"):
        tags = {t.get("k"): t.get("v") for t in rel.iter("tag")}
        if tags.get("type") != "multipolygon" or not building(rel):
            continue
        members = [m.get("ref") for m in rel.iter("member") if m.get("type") == "way"]
        if all(w in ways and all(r in nodes for r in ways[w]) for w in members):
            count += 1  # one outer ring each, in these extracts
    return count


@pytest.fixture(scope="module")
def loaded():
    return {p.name: load_osm(p) for p in EXTRACTS}


# ---------------------------------------------------------------------------------------------
# What is read
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", EXTRACTS, ids=lambda p: p.name)
def test_every_complete_building_of_a_real_extract_is_a_prism_or_an_invalid_outline_named(loaded, path):
    spec, report = loaded[path.name]
    assert report.buildings == len(spec.buildings) > 10
    assert len(spec.buildings) + len(report.invalid) == complete_buildings(path)
    assert all("not simple" in why or "no area" in why or "twice" in why for _, why in report.invalid)
    assert sum(report.heights.values()) == len(spec.buildings)
    assert spec.source.startswith(ATTRIBUTION) and path.name in spec.source
    assert spec.streets and all(s.name for s in spec.streets)
    world = compile_world(spec)
    assert np.count_nonzero(world.label == 0) >= len(spec.buildings)  # every building is there, as houses


LEFT_OUT = {"275490781": "its outline crosses itself", "275490779": "one node: cut by the extract"}
"""Kirchberg's two building ways that are no prism (both addressed, both with building:levels)."""


def test_the_counts_of_kirchberg_are_what_its_xml_holds(loaded):
    """osmnx's test extract of Kirchberg an der Iller: 32 closed building ways (one with an outline crossing itself),
    a building way of one node, a multipolygon building whose member ways are not in the file (osmnx added a Berlin
    relation to it), 14 addressed on their ways and one by a node inside."""
    spec, report = loaded[KIRCHBERG.name]
    assert (report.buildings, len(report.invalid), report.open_ways, report.missing) == (31, 1, 1, 1)
    assert report.invalid[0][0] == "way 275490781"
    assert report.addressed == 15 and report.address_points_used == 1
    assert spec.origin_deg == (48.136, 10.0695)  # the middle of its <bounds>


def test_heights_follow_the_rule_tag_by_tag(loaded):
    root = _xml(KIRCHBERG)
    spec, report = loaded[KIRCHBERG.name]
    by_levels = 0
    for way in root.iter("way"):
        tags = {t.get("k"): t.get("v") for t in way.iter("tag")}
        if tags.get("building", "no") == "no" or "building:levels" not in tags or way.get("id") in LEFT_OUT:
            continue
        expected = float(tags["building:levels"]) * LEVEL_M + (0.0 if tags.get("roof:shape") == "flat" else ROOF_M)
        assert building_height(tags, LoadReport("x"))[:2] == (expected, 0.0)
        by_levels += 1
    assert by_levels == report.heights["levels"] == 8
    houses = [b for b in spec.buildings if b.height_m == TYPE_HEIGHT_M["house"]]
    assert report.heights["type"] == 23 and houses


@pytest.mark.parametrize("tags, expected", [
    ({"building": "yes", "height": "12"}, (12.0, 0.0, "height")),
    ({"building": "yes", "height": "12.5 m", "building:levels": "9"}, (12.5, 0.0, "height")),
    ({"building": "yes", "height": "40 ft"}, (12.192, 0.0, "height")),
    ({"building": "yes", "height": "40'"}, (12.192, 0.0, "height")),
    ({"building": "yes", "height": "tall", "building:levels": "2"}, (8.0, 0.0, "levels")),
    ({"building": "yes", "building:levels": "3", "roof:shape": "flat"}, (9.0, 0.0, "levels")),
    ({"building": "yes", "building:levels": "2", "roof:levels": "1"}, (9.0, 0.0, "levels")),
    ({"building": "yes", "building:levels": "2", "roof:height": "3.5"}, (9.5, 0.0, "levels")),
    ({"building": "garage"}, (3.0, 0.0, "type")),
    ({"building": "church"}, (20.0, 0.0, "type")),
    ({"building": "yes"}, (8.0, 0.0, "type")),
    ({"building:part": "yes", "height": "30", "min_height": "10"}, (30.0, 10.0, "height")),
    ({"building:part": "yes", "building:levels": "4", "building:min_level": "2", "roof:shape": "flat"},
     (12.0, 6.0, "levels")),
    ({"building": "yes", "height": "5", "min_height": "7"}, (5.0, 0.0, "height")),
], ids=lambda v: str(v)[:40])
def test_the_height_rule_on_tags_a_real_map_uses(tags, expected):
    """Corner cases of the rule, tags written here (not from a file)."""
    report = LoadReport("tags")
    assert building_height(tags, report) == expected
    if tags.get("height") == "tall":
        assert report.bad_tags["height"] == 1


def test_a_courtyard_of_a_real_multipolygon_is_open_to_the_sky(loaded):
    """Marischal College, Aberdeen (relation 5135449): its courtyard is free, its wings are not."""
    spec, report = loaded[ABERDEEN.name]
    assert report.relation_buildings == 1 and report.holes == 1
    college = next(b for b in spec.buildings if b.holes_m)
    world = compile_world(spec)
    hole = np.asarray(college.holes_m[0])
    middle = hole.mean(axis=0)
    assert nearest_obstacle(world.kind, world.params, middle[0], middle[1], -3.0)[0] > 1.0
    wing = (np.asarray(college.footprint_m[0]) + np.asarray(college.footprint_m[1])) / 2
    inward = np.asarray(college.footprint_m).mean(axis=0) - wing
    inside = wing + 0.5 * inward / np.linalg.norm(inward)
    assert nearest_obstacle(world.kind, world.params, inside[0], inside[1], -3.0)[0] < 0.0


def test_a_real_world_goes_through_a_world_file_unchanged(loaded, tmp_path):
    spec, _ = loaded[ABERDEEN.name]
    path = tmp_path / "aberdeen.yaml"
    path.write_text(dump_world_spec(spec), encoding="utf-8")
    again = load_world_spec(path)
    assert again.origin_deg == spec.origin_deg and again.source == spec.source
    assert len(again.buildings) == len(spec.buildings) and again.buildings[-1].holes_m
    w1, w2 = compile_world(spec), compile_world(again)
    assert np.array_equal(w1.kind, w2.kind) and np.allclose(w1.params, w2.params, atol=1e-3)


# ---------------------------------------------------------------------------------------------
# Addresses
# ---------------------------------------------------------------------------------------------


def test_addresses_are_the_maps_and_their_points_are_clear(loaded):
    spec, report = loaded[KIRCHBERG.name]
    world = compile_world(spec)
    found, unaddressed, duplicates = find_building_addresses(world)
    tagged = {(w.find("tag[@k='addr:housenumber']").get("v"), w.find("tag[@k='addr:street']").get("v"))
              for w in _xml(KIRCHBERG).iter("way") if w.find("tag[@k='addr:housenumber']") is not None
              and w.find("tag[@k='addr:street']") is not None and w.get("id") not in LEFT_OUT}
    names = {a.name for a in found}
    assert {f"{n} {s}" for n, s in tagged} <= names | {f"{b.housenumber} {b.street}" for b in
                                                       (spec.buildings[i] for i in unaddressed)}
    assert len(found) == 15 and duplicates == 0
    assert "9 Goethestraße" in names
    for a in found:
        b = spec.buildings[a.building]
        assert a.name == f"{b.housenumber} {b.street}" and a.house == -1
        column, _ = segment_clearance(world.kind, world.params, np.array([a.north_m, a.east_m, 0.0]),
                                      np.array([a.north_m, a.east_m, -5.0]), 0.1)
        approach, _ = segment_clearance(world.kind, world.params, np.array([a.north_m, a.east_m, -5.0]),
                                        np.array([*a.street_ne, -5.0]), 0.1)
        assert column > CLEARANCE_M - 0.1 and approach > CLEARANCE_M - 0.1
        # the point faces its building: the building is the nearest object, a couple of metres away
        d = math.hypot(a.north_m - np.mean([p[0] for p in b.footprint_m]), a.east_m - np.mean([p[1] for p in
                                                                                              b.footprint_m]))
        assert d < 40.0
    assert address_named(world, "9 goethestraße").name == "9 Goethestraße"


def test_an_address_on_a_node_inside_a_building_names_that_building(loaded):
    """Aberdeen's addresses are mostly nodes inside their buildings."""
    spec, report = loaded[ABERDEEN.name]
    assert report.address_points_used == 20 and report.address_points_outside == 21
    root = _xml(ABERDEEN)
    projection = MapProjection(*spec.origin_deg)
    points = {}
    for n in root.iter("node"):
        tags = {t.get("k"): t.get("v") for t in n.iter("tag")}
        if "addr:housenumber" in tags and "addr:street" in tags and "building" not in tags:
            points[f"{tags['addr:housenumber']} {tags['addr:street']}"] = projection.project(
                float(n.get("lat")), float(n.get("lon")))
    world = compile_world(spec)
    found = [a for a in addresses_of(world) if a.name in points]
    assert len(found) >= 15
    for a in found:
        footprint = np.asarray(spec.buildings[a.building].footprint_m)
        assert _inside(footprint, *points[a.name]) or np.min(np.hypot(*(footprint - points[a.name]).T)) < 0.01


def test_an_address_the_extract_lacks_is_refused_with_five_it_has(tmp_path):
    mission = tmp_path / "m.yaml"
    mission.write_text(f"name: x\nworld: osm:{KIRCHBERG}\ndestination: {{address: 99 Nowhere Street}}\n")
    with pytest.raises(MissionError) as e:
        load_mission(mission)
    assert "destination.address" in str(e.value) and "99 Nowhere Street" in str(e.value)
    assert str(e.value).count("Straße'") + str(e.value).count("straße'") == 5


# ---------------------------------------------------------------------------------------------
# The projection and a mission in a real place
# ---------------------------------------------------------------------------------------------


def test_the_projection_agrees_with_proj_within_a_tenth_of_a_millimetre_over_a_kilometre():
    pyproj = pytest.importorskip("pyproj")
    rng = np.random.default_rng(3)
    for lat0, lon0 in ((48.136, 10.0695), (37.807645, -122.300415), (57.1512, -2.0979), (-33.9, 151.2)):
        p = MapProjection(lat0, lon0)
        # the same sphere (PX4's CONSTANTS_RADIUS_OF_EARTH): transverse Mercator and PX4's azimuthal equidistant
        tm = pyproj.Transformer.from_crs("EPSG:4326", f"+proj=tmerc +R=6371000 +lat_0={lat0} +lon_0={lon0} "
                                         "+x_0=0 +y_0=0 +k=1 +units=m", always_xy=True)
        bearing, dist = rng.uniform(0, 2 * math.pi, 200), rng.uniform(0, 1000.0, 200)
        lat, lon = zip(*(p.reproject(d * math.cos(b), d * math.sin(b)) for b, d in zip(bearing, dist)))
        north, east = p.project_many(np.array(lat), np.array(lon))
        x, y = tm.transform(np.array(lon), np.array(lat))
        assert np.max(np.hypot(north - y, east - x)) < 1e-4
        assert np.allclose(np.hypot(north, east), dist, atol=1e-6)  # and it returns what reproject gave
        # against the WGS-84 ellipsoid the sphere is off by a few parts in a thousand of the distance (PX4's too)
        wgs = pyproj.Transformer.from_crs("EPSG:4326", f"+proj=tmerc +ellps=WGS84 +lat_0={lat0} +lon_0={lon0} "
                                          "+x_0=0 +y_0=0 +k=1 +units=m", always_xy=True)
        x, y = wgs.transform(np.array(lon), np.array(lat))
        assert np.max(np.hypot(north - y, east - x) / np.maximum(dist, 1.0)) < 4e-3


def test_a_mission_in_a_real_place_gets_its_home_its_pad_and_its_fence(tmp_path):
    mission = tmp_path / "m.yaml"
    mission.write_text(f"name: x\nworld: osm:{KIRCHBERG}\ndestination: {{address: 9 Goethestraße}}\n")
    m = load_mission(mission)
    assert (m.home.lat_deg, m.home.lon_deg) == (48.136, 10.0695)
    world = load_world(m.world)
    assert nearest_obstacle(world.kind, world.params, m.start.north_m, m.start.east_m, -m.cruise_alt_m)[0] > 1.5
    assert m.geofence.contains(m.destination.north_m, m.destination.east_m)
    lat, lon = MapProjection(m.home.lat_deg, m.home.lon_deg).reproject(m.destination.north_m, m.destination.east_m)
    assert abs(lat - 48.136) < 0.002 and abs(lon - 10.0695) < 0.003  # on the real street
    mission.write_text(f"name: x\nworld: osm:{KIRCHBERG}\nhome: {{lat_deg: 48.0, lon_deg: 10.0}}\n"
                       "destination: {address: 9 Goethestraße}\n")
    with pytest.raises(MissionError, match=r"home: .*lat_deg 48.136, lon_deg 10.0695"):
        load_mission(mission)


# ---------------------------------------------------------------------------------------------
# Depth through real footprints against a ray march
# ---------------------------------------------------------------------------------------------


@nb.njit(cache=False)
def _march(edges, owner, heights, o, dirs, step, max_t, out):
    """First sample t = k * step where o + t d is inside a building: an odd number of its rings' edges (outline and
    courtyards, ``edges`` (E, 4) of building ``owner``) cross the ray from the point towards +north, and z within its
    heights."""
    nb_ = heights.shape[0]
    for r in range(dirs.shape[0]):
        out[r] = np.inf
        k = 0
        while k * step <= max_t:
            t = k * step
            x, y, z = o[0] + t * dirs[r, 0], o[1] + t * dirs[r, 1], o[2] + t * dirs[r, 2]
            parity = np.zeros(nb_, np.bool_)
            for i in range(edges.shape[0]):
                an, ae, bn, be = edges[i, 0], edges[i, 1], edges[i, 2], edges[i, 3]
                if (ae > y) != (be > y) and x < an + (y - ae) * (bn - an) / (be - ae):
                    parity[owner[i]] = not parity[owner[i]]
            hit = False
            for b in range(nb_):
                if parity[b] and heights[b, 0] <= z <= heights[b, 1]:
                    hit = True
            if hit:
                out[r] = t
                break
            k += 1


def _inside(poly, n, e) -> bool:
    inside = False
    for i in range(len(poly)):
        (an, ae), (bn, be) = poly[i - 1], poly[i]
        if (ae > e) != (be > e) and n < an + (e - ae) * (bn - an) / (be - ae):
            inside = not inside
    return inside


def test_depth_in_a_real_place_matches_a_ray_march_through_its_footprints(loaded):
    """From the courtyard of Marischal College and the streets around it: every pixel as the march finds it."""
    spec, _ = loaded[ABERDEEN.name]
    college = next(b for b in spec.buildings if b.holes_m)
    centre = np.asarray(college.holes_m[0]).mean(axis=0)
    near = [b for b in spec.buildings if np.min(np.hypot(*(np.asarray(b.footprint_m) - centre).T)) < 120.0]
    world = compile_world(type(spec)(name="near", buildings=tuple(near)))
    edges, owner = [], []
    for k, b in enumerate(near):
        for ring in (b.footprint_m, *b.holes_m):
            for i in range(len(ring)):
                edges.append((*ring[i - 1], *ring[i]))
                owner.append(k)
    edges, owner = np.array(edges, float), np.array(owner, np.int64)
    heights = np.array([[-b.height_m, -b.min_height_m] for b in near])
    cam = CameraModel()
    rng = np.random.default_rng(8)
    poses = [(centre[0], centre[1], -3.0)] + [(centre[0] + dn, centre[1] + de, -rng.uniform(2.0, 12.0))
                                              for dn, de in rng.uniform(-60.0, 60.0, size=(40, 2))]
    poses = [p for p in poses if nearest_obstacle(world.kind, world.params, *p)[0] > 0.3][:8]
    assert len(poses) >= 6
    pos, yaw = np.array(poses), rng.uniform(-math.pi, math.pi, len(poses))
    got = render_depth(world, pos, yaw, cam).astype(np.float64)
    u, v = cam.ray_offsets()
    step = 0.01
    for n, (o, psi) in enumerate(zip(pos, yaw)):
        fwd, right = np.array([math.cos(psi), math.sin(psi), 0.0]), np.array([-math.sin(psi), math.cos(psi), 0.0])
        dirs = (fwd + u[None, :, None] * right + v[:, None, None] * np.array([0.0, 0.0, 1.0])).reshape(-1, 3)
        t = np.empty(dirs.shape[0])
        _march(edges, owner, heights, o, dirs, step, cam.max_range_m, t)
        with np.errstate(divide="ignore"):
            ground = np.where(dirs[:, 2] > 0.0, -o[2] / dirs[:, 2], np.inf)
        ref = np.minimum(np.minimum(t, ground), cam.max_range_m).reshape(v.size, u.size)
        err = got[n] - ref
        assert np.all((err <= 1e-4) & (err >= -step - 1e-4)), (n, np.abs(err).max())
    assert np.mean(got < cam.max_range_m - 0.5) > 0.2


def test_inside_a_real_building_is_a_collision_and_outside_is_not_against_point_in_polygon(loaded):
    """The collision check (``nearest_obstacle``: < 0 inside) against the crossing number over each building's outline
    and courtyards, at random points around Marischal College and its neighbours, at and above their roofs."""
    spec, _ = loaded[ABERDEEN.name]
    college = next(b for b in spec.buildings if b.holes_m)
    centre = np.asarray(college.holes_m[0]).mean(axis=0)
    near = [b for b in spec.buildings if np.min(np.hypot(*(np.asarray(b.footprint_m) - centre).T)) < 80.0]
    world = compile_world(type(spec)(name="near", buildings=tuple(near)))
    rng = np.random.default_rng(6)
    inside = 0
    for n, e, alt in zip(*(centre + rng.uniform(-70.0, 70.0, size=(3000, 2))).T, rng.uniform(0.5, 12.0, 3000)):
        truth = any(_inside(b.footprint_m, n, e) and not any(_inside(h, n, e) for h in b.holes_m)
                    and b.min_height_m < alt < b.height_m for b in near)
        d = nearest_obstacle(world.kind, world.params, n, e, -alt)[0]
        assert (d < 0.0) == truth or abs(d) < 1e-6, (n, e, alt, d)
        inside += truth
    assert 300 < inside < 2700


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------


def test_a_file_that_is_not_xml_is_refused_naming_it(tmp_path):
    bad = tmp_path / "notes.osm"
    bad.write_text("this is not xml")
    with pytest.raises(OsmError, match=r"notes\.osm: is not XML"):
        load_osm(bad)


def test_xml_that_is_not_osm_is_refused_naming_its_root(tmp_path):
    gpx = tmp_path / "track.osm"
    gpx.write_text("<?xml version='1.0'?><gpx version='1.1'><trk/></gpx>")
    with pytest.raises(OsmError, match=r"track\.osm: is not OpenStreetMap XML: its root element is <gpx>"):
        load_osm(gpx)


def test_an_extract_with_no_buildings_is_refused(tmp_path):
    """Hand-made corner case: a real extract's streets with its buildings taken out."""
    root = _xml(KIRCHBERG)
    for el in list(root.iter("way")) + list(root.iter("relation")):
        if el.find("tag[@k='building']") is not None:
            root.remove(el)
    path = tmp_path / "streets-only.osm"
    ET.ElementTree(root).write(path)
    with pytest.raises(OsmError, match=r"streets-only\.osm: has no buildings"):
        load_osm(path)


def test_buildings_lacking_their_nodes_are_counted_and_an_error_when_most_are(tmp_path):
    """Hand-made corner case: a real extract with the nodes of some buildings taken out."""
    root = _xml(KIRCHBERG)
    outlines = [[nd.get("ref") for nd in w.iter("nd")] for w in root.iter("way")
                if w.find("tag[@k='building']") is not None and w.get("id") not in LEFT_OUT]
    for cut, name in ((3, "some"), (25, "most")):
        tree = _xml(KIRCHBERG)
        drop = {outline[0] for outline in outlines[:cut]}
        for n in list(tree.iter("node")):
            if n.get("id") in drop:
                tree.remove(n)
        path = tmp_path / f"{name}.osm"
        ET.ElementTree(tree).write(path)
        if name == "some":
            spec, report = load_osm(path)
            # the relation, the three, and neighbours sharing a dropped corner node
            assert report.missing >= 1 + 3 and len(spec.buildings) + report.missing == 31 + 1
        else:
            with pytest.raises(OsmError, match=r"most\.osm: lacks the nodes of most of its buildings"):
                load_osm(path)


def test_an_extract_too_large_is_refused_unless_allowed():
    with pytest.raises(OsmError, match=r"aberdeen\.osm\.gz: is 8\d\d m x 59\d m \(north x east\) across; "
                                       r".* up to 500 m"):
        load_osm(ABERDEEN, max_extent_m=500.0)
    assert load_osm(ABERDEEN, max_extent_m=900.0)[1].buildings == 132


def test_a_missing_file_and_a_pbf_are_refused_with_what_to_do(tmp_path):
    with pytest.raises(OsmError, match="no such file"):
        load_osm(tmp_path / "absent.osm")
    pbf = tmp_path / "place.osm.pbf"
    pbf.write_bytes(b"\x00\x00\x00\x0d")
    with pytest.raises(OsmError, match="osmium cat"):
        load_osm(pbf)


def test_an_osm_world_in_a_mission_with_a_bad_extract_names_the_mission_and_the_extract(tmp_path):
    bad = tmp_path / "broken.osm"
    bad.write_text("<osm><node id='1' lat='x' lon='2'/></osm>")
    mission = tmp_path / "m.yaml"
    mission.write_text("name: x\nworld: osm:broken.osm\ndestination: {address: 1 A Street}\n")
    with pytest.raises(MissionError) as e:
        load_mission(mission)
    assert "m.yaml" in str(e.value) and "broken.osm" in str(e.value)


# ---------------------------------------------------------------------------------------------
# Real places in suites and pools
# ---------------------------------------------------------------------------------------------


def test_a_folder_of_extracts_is_a_suite_of_real_places_and_one_in_the_pool_is_refused():
    from agent.suite import check_held_out, suite_tasks
    from sim.config import ConfigError
    from sim.mission_loader import resolve_mission
    from sim.tasks import parse_worlds
    worlds = parse_worlds(f"osm:{DATA}")
    assert [r.split("/")[-1] for r in worlds.refs] == ["aberdeen.osm.gz", "kirchberg.osm", "west-oakland.osm.bz2"]
    with pytest.raises(ConfigError, match="no such file or folder"):
        parse_worlds("osm:nowhere/at/all.osm")
    with pytest.raises(ConfigError, match="named twice"):
        parse_worlds(f"osm:{KIRCHBERG},osm:{KIRCHBERG}")
    base = resolve_mission("D1")
    kirchberg = parse_worlds(f"osm:{KIRCHBERG}")
    tasks = suite_tasks(base, kirchberg, 3, seed=5)
    again = suite_tasks(base, parse_worlds(f"procedural:0,osm:{KIRCHBERG}"), 3, seed=5)[3:]
    assert tasks == again  # a place's tasks do not depend on what else the suite holds
    for t in tasks:
        assert (t.home.lat_deg, t.home.lon_deg) == (48.136, 10.0695) and t.destination.address
    meta = SimpleNamespace(config={"tasks": {"worlds": f"procedural:0-9,osm:{KIRCHBERG}"}})  # what it reads of a model
    with pytest.raises(ConfigError, match="kirchberg.osm is in the model's training pool"):
        check_held_out(kirchberg, meta, "the model")


# ---------------------------------------------------------------------------------------------
# The navigator with a real place's map
# ---------------------------------------------------------------------------------------------


def test_in_a_real_place_the_navigator_starts_with_its_buildings_and_plans_round_them(tmp_path):
    from agent.navigator import Navigation, Navigator, map_cells
    mission = tmp_path / "m.yaml"
    mission.write_text(f"name: x\nworld: osm:{KIRCHBERG}\ndestination: {{address: 20 Schwendier Weg}}\n")
    m = load_mission(mission)
    spec = load_world(m.world).spec
    buildings = compile_world(type(spec)(name="buildings", buildings=spec.buildings))  # the map's part of the world
    fence = m.geofence.box_ned()
    goal = np.array([m.destination.north_m, m.destination.east_m, -m.cruise_alt_m])
    nav = Navigator(fence, goal, CameraModel(), Navigation(), m.world)
    assert nav.mapped and nav.engaged
    # every cell whose centre stands in a building at 5 m is marked, and no cell 2 m or more from one
    n = nav.n0 + (np.arange(nav.shape[0]) + 0.5)
    e = nav.e0 + (np.arange(nav.shape[1]) + 0.5)
    rng = np.random.default_rng(1)
    inside = outside = 0
    for i, j in zip(rng.integers(0, nav.shape[0], 3000), rng.integers(0, nav.shape[1], 3000)):
        d = nearest_obstacle(buildings.kind, buildings.params, n[i], e[j], -5.0)[0]
        if any(_inside(b.footprint_m, n[i], e[j]) and b.height_m > 5.0 for b in spec.buildings):
            assert nav.seen[i, j], (i, j)
            inside += 1
        elif d > 2.0:
            assert not nav.seen[i, j], (i, j, d)
            outside += 1
    assert inside > 50 and outside > 1000
    # from the pad the line to the goal crosses buildings: the first decision already shows a way round them
    start = np.array([m.start.north_m, m.start.east_m, -m.cruise_alt_m])
    nav.update(np.full((CameraModel().band_rows, CameraModel().width), 20.0), start, 0.0)
    assert nav.waypoint_ne is not None
    assert map_cells("procedural:3", 5.0, nav.n0, nav.e0, nav.shape, 1.0) is None
    drawn = Navigator(fence, goal, CameraModel(), Navigation(), "procedural:3")
    assert not drawn.mapped and not drawn.engaged  # a drawn world: as before, no map
    blind = Navigator(fence, goal, CameraModel(), Navigation(use_map=False), m.world)
    assert not blind.mapped and not blind.seen.any()


def test_the_flight_code_navigates_a_real_place_with_its_map_as_the_environment_does():
    """In a real place the Pilot (agent.fly's decisions) starts with the map as agent.evaluate's navigator does, and
    takes, step by step, the action agent.evaluate takes."""
    from agent.checkpoint import load_model
    from agent.flight.pilot import Pilot
    from agent.navigator import Navigation, Navigator
    from agent.shield import CollisionPrevention
    from agent.testing.lockstep import guided_greedy, pilot_beside_env
    from sim.env import DeliveryVecEnv
    from sim.mission_loader import resolve_mission
    from sim.tasks import TaskPool
    net, meta = load_model(Path(__file__).resolve().parents[1] / "models" / "generalist" / "last.pt")
    shield, navigation = CollisionPrevention(), Navigation()
    navigated = 0
    for seed in (2, 5):
        task = TaskPool(worlds=f"osm:{KIRCHBERG}").draw(resolve_mission("D1"), np.random.default_rng(seed))
        env = DeliveryVecEnv(1, task, meta.task, noise=False)
        pilot = Pilot(env.mission, net, meta.task, prevention=shield, navigation=navigation)
        mine = [Navigator(env.observer.fence_ned[0], env.judge.goal_ned[0], env.camera, navigation, env.mission.world)]
        assert pilot.navigator.mapped and mine[0].mapped
        flown, expected = pilot_beside_env(env, pilot, seed, 120, guided_greedy(net, meta.task, shield, mine))
        assert flown == expected
        navigated += pilot.navigated
    assert navigated > 0


def test_a_drone_stalled_with_the_way_known_presses_on_where_the_shield_lets_it(tmp_path):
    from agent.navigator import FORWARD, LEFT, Navigation, Navigator, steered
    mission = tmp_path / "m.yaml"
    mission.write_text(f"name: x\nworld: osm:{KIRCHBERG}\ndestination: {{address: 20 Schwendier Weg}}\n")
    m = load_mission(mission)
    goal = np.array([m.destination.north_m, m.destination.east_m, -m.cruise_alt_m])
    start = np.array([m.start.north_m, m.start.east_m, -m.cruise_alt_m])
    nothing = np.full((CameraModel().band_rows, CameraModel().width), 20.0)
    for press, expected in ((3, FORWARD), (0, None)):
        nav = Navigator(m.geofence.box_ned(), goal, CameraModel(), Navigation(map_press_steps=press), m.world)
        nav.update(nothing, start, 0.0)
        wp = nav.waypoint_ne
        yaw = math.atan2(wp[1] - start[1], wp[0] - start[0])  # facing the waypoint: no turn is asked for
        held = [nav.update(nothing, start, yaw) is not None and nav.turn for _ in range(4)]
        assert held[:2] == [None, None] and held[3] == expected, held  # the 3rd decision without progress on
    hold_forward = np.array([[False, True, False]])
    assert np.array_equal(steered(None, hold_forward), hold_forward)
    assert np.array_equal(steered(np.array([[True, False, True]]), hold_forward), [[True, False, True]])
    left_only = np.eye(3, dtype=bool)[[LEFT]]
    assert np.array_equal(steered(np.array([[True, True, True]]), left_only), left_only)
