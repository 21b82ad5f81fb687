"""Every shapely result as a flat list of valid, non-empty polygons.

Why: shapely's set operations and buffers return whatever type fits the result: a Polygon, a
MultiPolygon, a GeometryCollection mixing polygons with stray lines and points, or an empty
geometry. The slicer only ever lays beads in areas, so each operation's result goes through
:func:`polygons_of` once instead of every caller guessing which type it got.
"""

from __future__ import annotations

import shapely
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry


def polygons_of(geom: BaseGeometry | None, min_area: float = 0.0) -> list[Polygon]:
    """The valid polygons of ``geom`` with an area above ``min_area``, in a stable order.

    Collections are flattened at any depth; lines and points (zero area) are dropped; an invalid
    polygon is repaired with ``make_valid`` first (a bow-tie becomes its two lobes).
    """
    out: list[Polygon] = []
    stack = [geom]
    while stack:
        g = stack.pop()
        if g is None or g.is_empty:
            continue
        if isinstance(g, Polygon):
            if not g.is_valid:
                stack.extend(_parts(shapely.make_valid(g)))
                continue
            if g.area > min_area:
                out.append(g)
            continue
        stack.extend(_parts(g))
    return out


def _parts(g: BaseGeometry) -> list[BaseGeometry]:
    parts = list(getattr(g, "geoms", []))
    parts.reverse()  # the stack pops the last first: keep the collection's order
    return parts


def as_multipolygon(geom: BaseGeometry | None, min_area: float = 0.0) -> MultiPolygon:
    """The polygons of ``geom`` as one valid MultiPolygon (empty when there are none).

    Parts that overlap or touch along an edge (a collection of separate results) are merged by
    a union: GEOS refuses buffers and differences of an invalid MultiPolygon.
    """
    polygons = polygons_of(geom, min_area)
    multi = MultiPolygon(polygons)
    if multi.is_valid:
        return multi
    return MultiPolygon(polygons_of(shapely.union_all(polygons), min_area))


def lines_of(geom: BaseGeometry | None) -> list[LineString]:
    """The non-empty line strings of ``geom`` (collections flattened at any depth)."""
    out: list[LineString] = []
    stack = [geom]
    while stack:
        g = stack.pop()
        if g is None or g.is_empty:
            continue
        if isinstance(g, LineString):
            out.append(g)
        else:
            stack.extend(_parts(g))
    return out
