"""Bead paths of one layer: closed perimeters, centre lines of thin walls, and infill.

A perimeter ``i`` runs ``(i + 1/2)`` bead widths inside the outline. Where the region is too thin
for even the outer perimeter (narrower than 1.1 beads), its centre line is printed instead
(:mod:`.centreline`). Infill is straight hatching at ``infill_angle`` (turned by 90 degrees on odd
layers when alternating) with spacing ``bead_width / density``, clipped to the region inside the
last perimeter and overlapping it by ``infill_overlap`` bead widths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, MultiLineString, MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from .centreline import centrelines
from .polygons import as_multipolygon, lines_of, polygons_of

_MITRE = {"join_style": "mitre", "mitre_limit": 4.0}
THICK_MARGIN = 0.1     # a region must be this fraction wider than a bead to get inset perimeters


@dataclass(frozen=True)
class BeadPath:
    """One continuous bead: points (k, 2) in metres, closed loops repeat no point."""

    points: np.ndarray
    closed: bool
    feature: str

    @property
    def length(self) -> float:
        pts = np.vstack([self.points, self.points[:1]]) if self.closed else self.points
        return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


@dataclass(frozen=True)
class LayerPathSettings:
    """Geometry settings of the paths of a layer (metres, radians)."""

    bead_width: float
    perimeters: int = 1
    infill_density: float = 0.0
    infill_angle: float = math.radians(45.0)
    infill_alternate: bool = True
    infill_overlap: float = 0.15


def _rings(poly: Polygon) -> list[np.ndarray]:
    out = []
    for ring in [poly.exterior, *poly.interiors]:
        xy = np.asarray(ring.coords)[:-1, :2]
        if len(xy) >= 3:
            out.append(xy)
    return out


def perimeter_loops(region: MultiPolygon | Polygon, s: LayerPathSettings) -> list[BeadPath]:
    """Closed inset loops, outermost first."""
    w = s.bead_width
    margin = 0.5 * THICK_MARGIN * w
    loops: list[BeadPath] = []
    for i in range(s.perimeters):
        inset = region.buffer(-((i + 0.5) * w + margin), **_MITRE)
        if inset.is_empty:
            break
        inset = inset.buffer(margin, **_MITRE)
        feature = "WALL-OUTER" if i == 0 else "WALL-INNER"
        for poly in polygons_of(inset):
            loops.extend(BeadPath(xy, True, feature) for xy in _rings(poly))
    return loops


def thin_wall_paths(region: MultiPolygon | Polygon, s: LayerPathSettings) -> list[BeadPath]:
    """Centre lines of the parts of the region where the outer perimeter does not fit."""
    w = s.bead_width
    half = 0.5 * w * (1.0 + THICK_MARGIN)
    opened = region.buffer(-half, **_MITRE).buffer(half, **_MITRE)
    thin = region.difference(opened) if not opened.is_empty else region
    paths: list[BeadPath] = []
    for poly in polygons_of(thin):
        if poly.area < 0.5 * w * w:
            continue
        for xy, closed in centrelines(poly, w):
            pts = xy[:-1] if closed and np.allclose(xy[0], xy[-1]) else xy
            if len(pts) >= 2:
                paths.append(BeadPath(pts, closed, "WALL-OUTER"))
    return paths


def infill_paths(region: MultiPolygon | Polygon, s: LayerPathSettings, layer: int
                 ) -> list[BeadPath]:
    """Hatch lines inside the last perimeter, in boustrophedon order."""
    if s.infill_density <= 0.0:
        return []
    w = s.bead_width
    inner = region.buffer(-(s.perimeters - s.infill_overlap) * w, **_MITRE)
    if inner.is_empty:
        return []
    angle = s.infill_angle + (math.pi / 2 if s.infill_alternate and layer % 2 else 0.0)
    spacing = w / s.infill_density
    d = np.array([math.cos(angle), math.sin(angle)])
    n = np.array([-d[1], d[0]])
    coords = np.asarray(shapely.get_coordinates(inner))
    along = coords @ d
    across = coords @ n
    offsets = np.arange(math.floor(across.min() / spacing) * spacing + spacing / 2,
                        across.max(), spacing)
    lo, hi = along.min() - w, along.max() + w
    lines = [LineString([lo * d + c * n, hi * d + c * n]) for c in offsets]
    if not lines:
        return []
    clipped = MultiLineString(lines).intersection(inner)
    segments = [np.asarray(g.coords)[:, :2] for g in lines_of(clipped) if g.length >= 0.5 * w]
    segments.sort(key=lambda xy: (round(float(xy[0] @ n) / spacing), float(xy[0] @ d)))
    paths = []
    for k, xy in enumerate(segments):
        if (xy[-1] - xy[0]) @ d < 0:
            xy = xy[::-1]
        paths.append(BeadPath(xy[::-1] if k % 2 else xy, False, "FILL"))
    return paths


def layer_bead_paths(region: BaseGeometry, s: LayerPathSettings, layer: int
                     ) -> list[BeadPath]:
    """Every bead of a layer: walls (perimeters and thin-wall centre lines), then infill.

    ``region`` may be any shapely geometry; only its valid polygons are printed.
    """
    region = as_multipolygon(region)
    if region.is_empty:
        return []
    return [*perimeter_loops(region, s), *thin_wall_paths(region, s),
            *infill_paths(region, s, layer)]
