"""Centre lines of regions too thin for an inset perimeter (walls about one bead wide).

The paper's structure has 0.1 m walls printed with one 0.1 m bead: insetting the outline by half
a bead leaves nothing, yet the wall must be printed along its middle. The middle is the medial
axis, approximated here by the Voronoi diagram of densely sampled outline points: Voronoi
vertices inside the region lie on the axis, their distance to the outline is the local half
width. Spurs running into corners (half width falling to zero) are pruned, and open ends are
trimmed to where the region is half a local width away, so a bead with its rounded end fills the
region to its end.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import shapely
from scipy.spatial import QhullError, Voronoi, cKDTree
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

from .polygons import polygons_of


def _outline_points(poly: Polygon, spacing: float) -> np.ndarray:
    """Outline samples at most ``spacing`` apart, every ring of the polygon (no closing point)."""
    dense = shapely.segmentize(poly, spacing)
    rings = [np.asarray(r.coords)[:-1, :2] for p in polygons_of(dense)
             for r in (p.exterior, *p.interiors)]
    rings = [r for r in rings if len(r)]
    return np.concatenate(rings) if rings else np.zeros((0, 2))


def _walk(adj: dict[int, set[int]], start: int, nxt: int) -> list[int]:
    chain = [start, nxt]
    prev, cur = start, nxt
    while len(adj[cur]) == 2 and cur != start:
        a, b = adj[cur]
        prev, cur = cur, (b if a == prev else a)
        chain.append(cur)
    return chain


def _chain_length(chain: list[int], xy: np.ndarray) -> float:
    pts = xy[chain]
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _remove_chain(adj: dict[int, set[int]], chain: list[int]) -> None:
    for a, b in zip(chain[:-1], chain[1:]):
        adj[a].discard(b)
        adj[b].discard(a)
    for node in chain:
        if not adj[node]:
            del adj[node]


def _prune_spurs(adj: dict[int, set[int]], xy: np.ndarray, max_len: float) -> None:
    """Remove, in one pass, the leaf chains shorter than ``max_len`` that hang off a junction.

    One pass only: once both spurs of an end are gone their junction is the end of the axis,
    which must not be eaten in turn.
    """
    doomed = []
    for leaf in [n for n, nb in adj.items() if len(nb) == 1]:
        chain = _walk(adj, leaf, next(iter(adj[leaf])))
        if len(adj[chain[-1]]) >= 3 and _chain_length(chain, xy) < max_len:
            doomed.append(chain)
    for chain in doomed:
        if all(node in adj for node in chain):
            _remove_chain(adj, chain)
            adj.setdefault(chain[-1], set())
    for node in [n for n, nb in adj.items() if not nb]:
        del adj[node]


def _trim_ends(adj: dict[int, set[int]], xy: np.ndarray, radius: np.ndarray,
               reach: float) -> None:
    """Trim each open end back to where the half width reaches its local value."""
    for leaf in [n for n, nb in adj.items() if len(nb) == 1]:
        if leaf not in adj or len(adj[leaf]) != 1:
            continue
        chain = _walk(adj, leaf, next(iter(adj[leaf])))
        pts = xy[chain]
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        near = along <= reach
        local = float(radius[chain][near].max())
        keep_from = 0
        while keep_from < len(chain) - 2 and radius[chain[keep_from]] < 0.95 * local:
            keep_from += 1
        if keep_from:
            _remove_chain(adj, chain[:keep_from + 1])
            adj.setdefault(chain[keep_from], set())


def _polylines(adj: dict[int, set[int]]) -> list[tuple[list[int], bool]]:
    """Split the graph into open polylines between junctions/ends, and closed loops."""
    seen: set[tuple[int, int]] = set()
    out: list[tuple[list[int], bool]] = []
    for node in [n for n, nb in adj.items() if len(nb) != 2]:
        for nb in adj[node]:
            if (node, nb) in seen:
                continue
            chain = _walk(adj, node, nb)
            for a, b in zip(chain[:-1], chain[1:]):
                seen.add((a, b))
                seen.add((b, a))
            out.append((chain, False))
    for node in list(adj):
        for nb in adj[node]:
            if (node, nb) in seen:
                continue
            chain = _walk(adj, node, nb)
            for a, b in zip(chain[:-1], chain[1:]):
                seen.add((a, b))
                seen.add((b, a))
            out.append((chain, chain[0] == chain[-1]))
    return out


def _extend_end(coords: np.ndarray, boundary: shapely.Geometry, reach: float) -> np.ndarray:
    end = coords[-1]
    back = coords[0]
    for p in coords[-2::-1]:
        back = p
        if float(np.linalg.norm(end - p)) >= reach:
            break
    direction = end - back
    norm = float(np.linalg.norm(direction))
    if norm == 0.0:
        return coords
    ray = LineString([end, end + direction / norm * 2.0 * reach])
    hit = ray.intersection(boundary)
    if hit.is_empty:
        return coords
    pts = np.asarray(shapely.get_coordinates(hit))[:, :2]
    nearest = pts[np.argmin(np.linalg.norm(pts - end, axis=1))]
    return np.vstack([coords, nearest])


def _extend_to_outline(coords: np.ndarray, poly: Polygon, bead_width: float) -> np.ndarray:
    """Run both open ends on to the outline, so the bead lays the band's whole area
    (volume = length x width) and meets the bead of the neighbouring chunk across a cut."""
    boundary = poly.boundary
    coords = _extend_end(coords, boundary, 0.5 * bead_width)
    return _extend_end(coords[::-1], boundary, 0.5 * bead_width)[::-1]


def centrelines(region: BaseGeometry, bead_width: float, min_width_fraction: float = 0.5
                ) -> list[tuple[np.ndarray, bool]]:
    """Centre lines of a thin region as ``(points (k, 2), closed)`` pairs.

    Any shapely geometry is accepted (a Polygon, MultiPolygon, GeometryCollection or an empty
    one): each of its polygons is treated on its own. Parts narrower than
    ``min_width_fraction * bead_width`` are not printed (slivers where an inclined face meets a
    layer).
    """
    return [line for poly in polygons_of(region)
            for line in _polygon_centrelines(poly, bead_width, min_width_fraction)]


def _polygon_centrelines(poly: Polygon, bead_width: float, min_width_fraction: float
                         ) -> list[tuple[np.ndarray, bool]]:
    spacing = bead_width / 5.0
    pts = _outline_points(poly, spacing)
    _, first = np.unique(pts, axis=0, return_index=True)
    pts = pts[np.sort(first)]  # Qhull refuses repeated points (rings touching at a vertex)
    if len(pts) < 4 or np.linalg.matrix_rank(pts - pts.mean(axis=0)) < 2:
        return []
    try:
        vor = Voronoi(pts)
    except QhullError:  # degenerate input (all points nearly collinear): nothing to print
        return []
    verts = vor.vertices
    inside = shapely.contains_xy(poly, verts[:, 0], verts[:, 1])
    radius = cKDTree(pts).query(verts)[0]
    keep = inside & (radius >= 0.5 * min_width_fraction * bead_width)
    ridges = np.asarray(vor.ridge_vertices)
    ridges = ridges[(ridges >= 0).all(axis=1)]
    ridges = ridges[keep[ridges].all(axis=1)]
    if len(ridges) == 0:
        return []
    adj: dict[int, set[int]] = defaultdict(set)
    for a, b in ridges:
        if a != b:
            adj[int(a)].add(int(b))
            adj[int(b)].add(int(a))
    _prune_spurs(adj, verts, max_len=0.8 * bead_width)
    _trim_ends(adj, verts, radius, reach=1.5 * bead_width)
    result = []
    for chain, closed in _polylines(adj):
        coords = verts[chain]
        if not closed:
            coords = _extend_to_outline(coords, poly, bead_width)
        length = float(np.linalg.norm(np.diff(coords, axis=0), axis=1).sum())
        if length < 0.5 * bead_width and not closed:
            continue
        line = LineString(coords).simplify(spacing / 2.0)
        xy = np.asarray(line.coords)
        if closed and len(xy) < 4:
            continue
        result.append((xy, closed))
    return result
