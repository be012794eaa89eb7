"""Cut a window out of an OpenStreetMap extract, as ``osmium extract --strategy complete_ways`` does: every node
inside the box, every way with a node inside (with all its nodes), every relation with a member kept (its member
ways and their nodes too, so its multipolygons stay whole); a ``<bounds>`` element for the box, and a comment
saying where the data came from. For making evaluation places from larger extracts; the data stays ODbL.

    python bench/osm_cut.py IN.osm.gz OUT.osm --bbox MINLAT,MINLON,MAXLAT,MAXLON --source "repo path commit"
"""

from __future__ import annotations

import argparse
import bz2
import gzip
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path


def _open(path: Path):
    if path.name.endswith(".gz"):
        return gzip.open(path)
    if path.name.endswith(".bz2"):
        return bz2.open(path)
    return open(path, "rb")


def cut(src: Path, dst: Path, bbox: tuple[float, float, float, float], source: str) -> dict:
    """Write the window ``bbox`` (min lat, min lon, max lat, max lon) of ``src`` to ``dst`` atomically; counts."""
    root = ET.parse(_open(src)).getroot()
    lat0, lon0, lat1, lon1 = bbox
    nodes = {el.get("id"): el for el in root.iter("node")}
    ways = {el.get("id"): el for el in root.iter("way")}
    inside = {i for i, el in nodes.items() if el.get("lat") is not None
              and lat0 <= float(el.get("lat")) <= lat1 and lon0 <= float(el.get("lon")) <= lon1}
    kept_ways = {i for i, el in ways.items() if any(nd.get("ref") in inside for nd in el.iter("nd"))}
    kept_relations = []
    for rel in root.iter("relation"):
        members = list(rel.iter("member"))
        if any((m.get("type") == "way" and m.get("ref") in kept_ways) or
               (m.get("type") == "node" and m.get("ref") in inside) for m in members):
            kept_relations.append(rel)
            if rel.find("tag[@k='type'][@v='multipolygon']") is not None:
                kept_ways |= {m.get("ref") for m in members if m.get("type") == "way" and m.get("ref") in ways}
    kept_nodes = set(inside)
    for i in kept_ways:
        kept_nodes |= {nd.get("ref") for nd in ways[i].iter("nd")}
    out = ET.Element("osm", {"version": "0.6", "generator": "doorstep bench/osm_cut.py"})
    out.append(ET.Comment(f" Cut from {source}, bbox {lat0},{lon0},{lat1},{lon1}. "
                          "Data (c) OpenStreetMap contributors, ODbL 1.0 (https://www.openstreetmap.org/copyright). "))
    ET.SubElement(out, "bounds", {"minlat": str(lat0), "minlon": str(lon0), "maxlat": str(lat1),
                                  "maxlon": str(lon1)})
    for i, el in nodes.items():
        if i in kept_nodes:
            out.append(el)
    for i, el in ways.items():
        if i in kept_ways:
            out.append(el)
    for rel in kept_relations:
        out.append(rel)
    ET.indent(out, space=" ")
    fd, tmp = tempfile.mkstemp(dir=dst.parent, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        ET.ElementTree(out).write(f, encoding="utf-8", xml_declaration=True)
    os.replace(tmp, dst)
    return {"nodes": len(kept_nodes), "ways": len(kept_ways), "relations": len(kept_relations)}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("src", type=Path)
    p.add_argument("dst", type=Path)
    p.add_argument("--bbox", required=True, help="MINLAT,MINLON,MAXLAT,MAXLON")
    p.add_argument("--source", required=True, help="where SRC came from (repository, path, commit)")
    a = p.parse_args(argv)
    bbox = tuple(float(x) for x in a.bbox.split(","))
    if len(bbox) != 4:
        p.error("--bbox: expected MINLAT,MINLON,MAXLAT,MAXLON")
    print(cut(a.src, a.dst, bbox, a.source))


if __name__ == "__main__":
    main()
