"""Horizontal cross-sections of a chunk mesh as shapely polygons.

manifold3d slices a closed mesh in microseconds and its contours are consistently oriented
(outer counter-clockwise, holes clockwise), so holes can be assigned without a spatial index.
"""

from __future__ import annotations

from pathlib import Path

import manifold3d
import numpy as np
import trimesh
from shapely.geometry import MultiPolygon, Polygon

from ..errors import SlicingError
from .polygons import as_multipolygon, polygons_of


def load_chunk_mesh(path: Path | str) -> trimesh.Trimesh:
    """Load a chunk mesh file (world metres); unreadable or empty files raise SlicingError."""
    path = Path(path)
    if not path.is_file():
        raise SlicingError(f"chunk mesh not found: {path}")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many kinds of errors on bad files
        raise SlicingError(f"{path}: cannot read chunk mesh ({exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise SlicingError(f"{path}: the chunk mesh is empty")
    return mesh


def to_manifold(mesh: trimesh.Trimesh, name: str = "chunk") -> manifold3d.Manifold:
    """The mesh as a manifold3d solid; a mesh that is not closed raises SlicingError."""
    m = manifold3d.Manifold(manifold3d.Mesh(
        vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
        tri_verts=np.asarray(mesh.faces, dtype=np.uint32)))
    if m.status() != manifold3d.Error.NoError or m.is_empty():
        raise SlicingError(f"{name}: the mesh is not a closed manifold solid "
                           f"({m.status().name}); cannot slice it")
    return m


def _ring_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def section_at(solid: manifold3d.Manifold, z: float) -> MultiPolygon:
    """The cross-section of ``solid`` at height ``z`` (empty MultiPolygon when none)."""
    polygons: list[Polygon] = []
    for component in solid.slice(z).decompose():
        rings = [np.asarray(r, dtype=float) for r in component.to_polygons() if len(r) >= 3]
        if not rings:
            continue
        areas = [_ring_area(r) for r in rings]
        outer = int(np.argmax(areas))
        holes = [r for i, r in enumerate(rings) if i != outer and areas[i] < 0]
        polygons.extend(polygons_of(Polygon(rings[outer], holes)))
    # Components of one section never overlap, but repaired ones may touch: as_multipolygon
    # merges them so the buffers that follow get a valid MultiPolygon.
    return as_multipolygon(MultiPolygon(polygons))
