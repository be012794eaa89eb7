"""Simple polygons in the north/east plane: the footprints of buildings (``sim.world.Building``).

A footprint is a sequence of (north, east) vertices in metres, either winding, the first vertex not repeated
at the end. ``footprint_problem`` says what makes one unusable (too few vertices, a repeated vertex, a
self-intersection, no area); ``triangulate`` cuts a simple one into triangles by ear clipping, which
``sim.world.compile_world`` extrudes into ``TRIPRISM`` primitives. Pure functions of plain numbers.

Orientation: ``signed_area`` is positive when the vertices turn from north towards east (the cross product
``(b - a) x (c - a) = (b_n - a_n)(c_e - a_e) - (b_e - a_e)(c_n - a_n) > 0``); on a map drawn with north up and
east to the right that is clockwise. ``triangulate`` gives every triangle that orientation.
"""

from __future__ import annotations

import math

import numpy as np

COLLINEAR_REL = 1e-12
"""Three vertices count as collinear when their cross product is within this fraction of the product of the two
edge lengths (the sine of the turn): such a vertex adds nothing to the outline and is cut out."""
MIN_AREA_M2 = 1e-6
"""A footprint of less area than this (a square millimetre) has none."""


def signed_area(footprint) -> float:
    """Shoelace area of the polygon, m^2: positive turning from north towards east, negative the other way."""
    p = np.asarray(footprint, dtype=np.float64).reshape(-1, 2)
    q = np.roll(p, -1, axis=0)
    return float(0.5 * np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _on_segment(a, b, p) -> bool:
    """p, known collinear with a-b, lies on the closed segment."""
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def segments_touch(a, b, c, d) -> bool:
    """Whether the closed segments a-b and c-d share a point (crossing, touching or overlapping)."""
    d1, d2, d3, d4 = _cross(c, d, a), _cross(c, d, b), _cross(a, b, c), _cross(a, b, d)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True
    return ((d1 == 0 and _on_segment(c, d, a)) or (d2 == 0 and _on_segment(c, d, b))
            or (d3 == 0 and _on_segment(a, b, c)) or (d4 == 0 and _on_segment(a, b, d)))


def footprint_problem(footprint) -> str | None:
    """What keeps ``footprint`` from being a simple polygon with an area, in words; None if nothing does."""
    try:
        p = [(float(n), float(e)) for n, e in footprint]
    except (TypeError, ValueError):
        return "expected a list of [north_m, east_m] vertices"
    if not all(math.isfinite(x) for v in p for x in v):
        return "every vertex must be finite"
    if len(set(p)) < 3:
        return f"needs at least 3 distinct vertices (got {len(set(p))})"
    if p[0] == p[-1]:
        return "repeats its first vertex at the end (leave the closing vertex out)"
    if len(set(p)) != len(p):
        twice = next(v for v in p if p.count(v) > 1)
        return f"passes through vertex {list(twice)} twice"
    n = len(p)
    for i in range(n):
        a, b, c = p[i], p[(i + 1) % n], p[(i + 2) % n]
        if _cross(a, b, c) == 0.0 and (b[0] - a[0]) * (c[0] - b[0]) + (b[1] - a[1]) * (c[1] - b[1]) < 0.0:
            return f"turns back on itself at vertex {(i + 1) % n} {list(b)}"
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # the last edge meets the first at vertex 0
            if segments_touch(a, b, p[j], p[(j + 1) % n]):
                return f"is not simple: edge {i} ({list(a)} -> {list(b)}) meets edge {j}"
    if abs(signed_area(p)) < MIN_AREA_M2:
        return f"has no area ({abs(signed_area(p)):.3g} m^2)"
    return None


def _collinear(a, b, c) -> bool:
    la = math.hypot(b[0] - a[0], b[1] - a[1])
    lb = math.hypot(c[0] - b[0], c[1] - b[1])
    return abs(_cross(a, b, c)) <= COLLINEAR_REL * la * lb


def _in_triangle(a, b, c, p) -> bool:
    """p in the closed triangle a, b, c (positively oriented)."""
    return _cross(a, b, p) >= 0.0 and _cross(b, c, p) >= 0.0 and _cross(c, a, p) >= 0.0


def _is_ear(p, ring: list[int], k: int, strict: bool) -> bool:
    """Whether ring[k] is an ear: a convex vertex whose triangle with its neighbours holds no other vertex of the
    ring (``strict``: none on its edges either)."""
    m = len(ring)
    ia, ib, ic = ring[k - 1], ring[k], ring[(k + 1) % m]
    a, b, c = p[ia], p[ib], p[ic]
    if _cross(a, b, c) <= 0.0:
        return False
    for j in ring:
        if j in (ia, ib, ic):
            continue
        q = p[j]
        if strict and _in_triangle(a, b, c, q):
            return False
        if not strict and _cross(a, b, q) > 0.0 and _cross(b, c, q) > 0.0 and _cross(c, a, q) > 0.0:
            return False
    return True


def _drop_straight(p, ring: list[int], vertices) -> None:
    """Cut ``vertices`` out of ``ring``, in place, where they lie on the straight line between their neighbours
    (and then their neighbours, where the cut leaves them so)."""
    todo = list(vertices)
    while todo and len(ring) > 3:
        v = todo.pop()
        if v not in ring:
            continue
        k = ring.index(v)
        before, after = ring[k - 1], ring[(k + 1) % len(ring)]
        a, b, c = p[before], p[v], p[after]
        if _collinear(a, b, c) and (b[0] - a[0]) * (c[0] - b[0]) + (b[1] - a[1]) * (c[1] - b[1]) > 0.0:
            del ring[k]
            todo += [before, after]


def triangulate(footprint) -> np.ndarray:
    """(T, 3) int64 indices into ``footprint`` of triangles that cover the polygon exactly (ear clipping), each
    turning from north towards east; ``T = n - 2`` less one for each vertex on a straight stretch of the outline.
    ``footprint``: (n, 2) north/east vertices of a simple polygon, either winding (``footprint_problem`` is None).
    ValueError if no ear is found (a polygon that is not simple)."""
    p = [(float(n), float(e)) for n, e in footprint]
    ring = list(range(len(p)))
    if signed_area(p) < 0.0:
        ring.reverse()
    return _clip_ring(p, ring)


def _clip_ring(p, ring: list[int]) -> np.ndarray:
    """Ear clipping of the ring of indices into ``p`` (turning from north towards east): (T, 3) int64."""
    ring = list(ring)
    _drop_straight(p, ring, list(ring))
    triangles = []
    k = 0
    while len(ring) > 3:
        m = len(ring)
        found = next((j % m for strict in (True, False) for j in range(k, k + m) if _is_ear(p, ring, j % m, strict)),
                     None)
        if found is None:
            raise ValueError(f"no ear to clip among {m} vertices: the footprint is not a simple polygon")
        before, after = ring[found - 1], ring[(found + 1) % m]
        triangles.append((before, ring[found], after))
        del ring[found]
        k = (found - 1) % len(ring)
        _drop_straight(p, ring, (before, after))
    if _cross(p[ring[0]], p[ring[1]], p[ring[2]]) > 0.0:
        triangles.append((ring[0], ring[1], ring[2]))
    return np.asarray(triangles, dtype=np.int64).reshape(-1, 3)


def _crosses(a, b, c, d) -> bool:
    """Whether the open segments a-b and c-d cross at a point inside both (touching at an end does not count)."""
    d1, d2, d3, d4 = _cross(c, d, a), _cross(c, d, b), _cross(a, b, c), _cross(a, b, d)
    return ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4))


def _bridge_to(points: list, ring: list[int], rings_left: list[list[int]], m: int) -> int:
    """The position in ``ring`` of the nearest vertex that sees vertex ``m`` (of a hole) inside the polygon: the
    segment between them crosses no edge of ``ring`` nor of the holes still to merge (``rings_left``, ``m``'s
    own among them), and its middle lies inside ``ring``."""
    pm = points[m]
    edges = [(r[i - 1], r[i]) for r in [ring, *rings_left] for i in range(len(r))]
    order = sorted(range(len(ring)), key=lambda k: math.dist(points[ring[k]], pm))
    for k in order:
        v = points[ring[k]]
        if v == pm or any(_crosses(pm, v, points[i], points[j]) for i, j in edges):
            continue
        mid = ((pm[0] + v[0]) / 2, (pm[1] + v[1]) / 2)
        if point_inside(mid, [points[i] for i in ring]) and not any(point_inside(mid, [points[i] for i in r])
                                                               for r in rings_left):
            return k
    raise ValueError("no vertex of the outline sees the hole: the holes are not inside the outline")


def point_inside(q, polygon) -> bool:
    """Whether q lies strictly inside the polygon (even-odd rule; on the outline counts as outside or inside)."""
    inside = False
    n = len(polygon)
    for i in range(n):
        (an, ae), (bn, be) = polygon[i - 1], polygon[i]
        if (ae > q[1]) != (be > q[1]) and an + (q[1] - ae) * (bn - an) / (be - ae) > q[0]:
            inside = not inside
    return inside


def triangulate_with_holes(outline, holes=()) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 2), triangles (T, 3) int64 indices into them) covering ``outline`` less ``holes`` exactly: each
    hole is joined to the outline by a bridge (a cut to the nearest vertex it sees, both ways), which makes one
    weakly simple ring that ear clipping cuts. ``vertices`` are the outline's then each hole's (the input's order);
    no hole: ``triangulate``. ``outline`` and ``holes`` simple polygons, the holes inside it and apart
    (``holes_problem``)."""
    outer = [(float(n), float(e)) for n, e in outline]
    if not holes:
        return np.asarray(outer, dtype=np.float64).reshape(-1, 2), triangulate(outer)
    points = list(outer)
    ring = list(range(len(outer)))
    if signed_area(outer) < 0.0:
        ring.reverse()
    hole_rings = []
    for hole in holes:
        h = [(float(n), float(e)) for n, e in hole]
        idx = list(range(len(points), len(points) + len(h)))
        points += h
        hole_rings.append(idx if signed_area(h) < 0.0 else idx[::-1])  # holes turn the other way
    hole_rings.sort(key=lambda r: -max(points[i][0] for i in r))
    while hole_rings:
        hole = hole_rings.pop(0)
        start = max(range(len(hole)), key=lambda k: points[hole[k]][0])
        hole = hole[start:] + hole[:start]
        k = _bridge_to(points, ring, [hole, *hole_rings], hole[0])
        # the bridge's two ends repeat as new vertices (same place, new index), so the ring stays a list of indices
        points += [points[hole[0]], points[ring[k]]]
        ring = ring[:k + 1] + hole + [len(points) - 2, len(points) - 1] + ring[k + 1:]
    triangles = _clip_ring(points, ring)
    # the repeated bridge ends back to their first index, so the triangles index the input's vertices
    first = {}
    canonical = [first.setdefault(v, i) for i, v in enumerate(points)]
    triangles = np.asarray(canonical, dtype=np.int64)[triangles] if len(triangles) else triangles
    return np.asarray(points[:len(points) - 2 * len(holes)], dtype=np.float64), triangles


def holes_problem(outline, holes) -> str | None:
    """What keeps ``holes`` from being holes of ``outline`` (each a simple polygon, strictly inside the outline,
    apart from the others), in words; None if nothing does."""
    rings = [[(float(n), float(e)) for n, e in outline]]
    for k, hole in enumerate(holes):
        problem = footprint_problem(hole)
        if problem is not None:
            return f"hole {k} {problem}"
        rings.append([(float(n), float(e)) for n, e in hole])
    for k, hole in enumerate(rings[1:]):
        if not all(point_inside(v, rings[0]) for v in hole):
            return f"hole {k} is not inside the outline"
        for other in range(k + 1):
            ring = rings[other]
            if any(segments_touch(hole[i - 1], hole[i], ring[j - 1], ring[j])
                   for i in range(len(hole)) for j in range(len(ring))):
                return f"hole {k} meets " + ("the outline" if other == 0 else f"hole {other - 1}")
            if other and (point_inside(hole[0], ring) or point_inside(ring[0], hole)):
                return f"hole {k} and hole {other - 1} overlap"
    return None


def distance_to_polygon(footprint, point_ne) -> float:
    """Distance in the north/east plane from ``point_ne`` to the polygon, metres (0 inside or on its outline)."""
    p = np.asarray(footprint, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(point_ne, dtype=np.float64)
    a, b = p, np.roll(p, -1, axis=0)
    ab = b - a
    s = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    outline = float(np.min(np.linalg.norm(a + s[:, None] * ab - q, axis=1)))
    # inside: a ray towards +north crosses the outline an odd number of times
    crosses = ((a[:, 1] > q[1]) != (b[:, 1] > q[1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        north_at = a[:, 0] + (q[1] - a[:, 1]) * ab[:, 0] / ab[:, 1]
    inside = bool(np.count_nonzero(crosses & (north_at > q[0])) % 2)
    return 0.0 if inside else outline
