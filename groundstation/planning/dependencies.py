"""Which chunk rests on which, and a print order that respects it.

Chunk A rests on chunk B when they share a patch of a cut plane (overlap of positive area) with
A on the positive (upper) side and B on the negative side: B must be printed first. Chunks that
only touch along an edge or a point do not depend on each other. The graph lets the scheduler
print independent chunks in parallel; :func:`respecting_order` checks the paper's P_ord against
it and repairs it if ever needed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

MIN_CONTACT_AREA_M2 = 1e-8


@dataclass(frozen=True)
class CutFace:
    """The part of one chunk's surface lying on one cut plane."""

    chunk: int
    plane: int
    side: int  # -1: the chunk lies below the plane (a positive face), +1: above
    triangles: np.ndarray  # k x 3 x 3 world coordinates


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane with this normal."""
    normal = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def _footprint(triangles: np.ndarray, u: np.ndarray, v: np.ndarray) -> shapely.Geometry:
    """The union of a face's triangles in plane coordinates (built in one vectorised call: a
    cut face of a large mesh has tens of thousands of triangles)."""
    if len(triangles) == 0:
        return Polygon()
    pts = np.stack([triangles @ u, triangles @ v], axis=-1)
    polys = shapely.polygons(np.concatenate([pts, pts[:, :1]], axis=1))
    polys = polys[shapely.area(polys) > 0]
    return shapely.union_all(polys) if len(polys) else Polygon()


def dependency_graph(faces: Sequence[CutFace], normals: dict[int, np.ndarray],
                     n_chunks: int) -> dict[int, tuple[int, ...]]:
    """``{chunk: chunks it rests on}`` from the chunks' cut faces (``normals`` per plane)."""
    depends: dict[int, set[int]] = {c: set() for c in range(n_chunks)}
    by_plane: dict[int, list[CutFace]] = {}
    for face in faces:
        by_plane.setdefault(face.plane, []).append(face)
    for plane, plane_faces in by_plane.items():
        u, v = plane_basis(normals[plane])
        shapes = {id(f): _footprint(f.triangles, u, v) for f in plane_faces}
        uppers = [f for f in plane_faces if f.side > 0]
        lowers = [f for f in plane_faces if f.side < 0]
        for up in uppers:
            for low in lowers:
                a, b = shapes[id(up)], shapes[id(low)]
                if not a.intersects(b):
                    continue
                if a.intersection(b).area > MIN_CONTACT_AREA_M2:
                    depends[up.chunk].add(low.chunk)
    return {c: tuple(sorted(d)) for c, d in depends.items()}


def violations(order: Sequence[int],
               depends_on: dict[int, tuple[int, ...]]) -> list[tuple[int, int]]:
    """(chunk, support) pairs where the chunk comes before a chunk it rests on."""
    position = {c: i for i, c in enumerate(order)}
    return [(c, d) for c, deps in depends_on.items() for d in deps if position[d] > position[c]]


def respecting_order(order: Sequence[int], depends_on: dict[int, tuple[int, ...]]) -> list[int]:
    """The topological order of the graph closest to ``order``: repeatedly print the earliest
    chunk (in ``order``) whose supports are all printed. Returns ``order`` itself when valid.

    Raises ValueError on a cycle (impossible for cuts whose normals point up).
    """
    position = {c: i for i, c in enumerate(order)}
    remaining = {c: set(depends_on.get(c, ())) for c in order}
    done: list[int] = []
    while remaining:
        ready = [c for c, deps in remaining.items() if not deps]
        if not ready:
            raise ValueError("the chunk dependency graph has a cycle")
        nxt = min(ready, key=position.__getitem__)
        done.append(nxt)
        del remaining[nxt]
        for deps in remaining.values():
            deps.discard(nxt)
    return done
