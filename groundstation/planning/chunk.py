"""A chunk: one connected solid piece, its cut faces, and its cached scores against all planes.

Chunks are immutable and shared between the trees of the beam (a child tree reuses every chunk
its cut did not touch), so whatever is computed about a chunk, above all its statistics against
every candidate plane, is computed once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import manifold3d as m3d
import numpy as np

from .cut_kernel import evaluate_chunk, new_stats
from .mesh_io import manifold_arrays, solid_bodies
from .sampling import CandidatePlanes

MAX_FACE_PLANES = 64  # cut faces are tracked in a 64-bit mask per triangle


@dataclass(frozen=True)
class ScoreWeights:
    """What the kernel needs to score pieces: the paper's gains and the geometric tolerance."""

    g_part: float
    g_faces: float
    eps: float
    max_load: float = float("inf")


@dataclass(eq=False)
class Chunk:
    """A connected solid with the cut planes it has faces on.

    ``plane_ids`` are candidate indices of the planes this chunk has at least one face on;
    bit ``i`` of ``side_bits`` is set when the chunk lies on the positive side of
    ``plane_ids[i]``; ``tri_masks[f]`` has bit ``i`` set when triangle ``f`` lies on that plane.
    """

    solid: m3d.Manifold
    vertices: np.ndarray
    triangles: np.ndarray
    volume: float
    centroid: np.ndarray
    plane_ids: tuple[int, ...]
    side_bits: int
    tri_masks: np.ndarray
    _stats: dict[str, np.ndarray] | None = field(default=None, repr=False)
    _edges: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def seed(self) -> bool:
        """Paper's s_k: every cut face is positive (the chunk lies below all its planes)."""
        return self.side_bits == 0

    @property
    def positive_faces(self) -> int:
        """Number of cut faces on whose plane the chunk lies on the negative side."""
        return sum(1 for i in range(len(self.plane_ids)) if not (self.side_bits >> i) & 1)

    def score(self, weights: ScoreWeights) -> float:
        """Paper's g(C_k) = G_part s_k + G_faces p_faces_k (p_faces only counts for seeds)."""
        if not self.seed:
            return 0.0
        return weights.g_part + weights.g_faces * self.positive_faces

    def side_of(self, plane_id: int) -> int:
        """+1 or -1: the side of ``plane_id`` the chunk lies on (it has a face there), else 0."""
        if plane_id not in self.plane_ids:
            return 0
        return 1 if (self.side_bits >> self.plane_ids.index(plane_id)) & 1 else -1

    def face_triangles(self, plane_id: int) -> np.ndarray:
        """Triangles (k x 3 x 3 coordinates) of this chunk's face on ``plane_id``."""
        i = self.plane_ids.index(plane_id)
        on = (self.tri_masks >> np.uint64(i)) & np.uint64(1) == 1
        return self.vertices[self.triangles[on]]

    @property
    def has_stats(self) -> bool:
        return self._stats is not None

    def stats(self, planes: CandidatePlanes, weights: ScoreWeights) -> dict[str, np.ndarray]:
        """Per-candidate statistics of cutting this chunk (computed once, then cached)."""
        if self._stats is None:
            stats = new_stats(len(planes))
            edge_vertices, edge_faces = self.edges()
            v = self.vertices
            tri = self.triangles
            area = 0.5 * np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
            evaluate_chunk(v, tri, edge_vertices, edge_faces, area, self.tri_masks,
                           np.uint64(self.side_bits), planes.normals, planes.offsets,
                           planes.starts, weights.g_part, weights.g_faces, weights.eps,
                           weights.max_load, stats["touched"], stats["n_pieces"], stats["sum_v"],
                           stats["sum_v2"], stats["sum_g"], stats["max_v"], stats["min_v"],
                           stats["sum_x"], stats["uncertain"])
            for k in np.flatnonzero(stats["uncertain"]):
                exact = exact_cut_stats(self, planes, int(k), weights)
                for name, value in exact.items():
                    stats[name][k] = value
            self._stats = stats
        return self._stats

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Undirected edges as (vertex pair, adjacent triangle pair) arrays."""
        if self._edges is None:
            self._edges = triangle_edges(self.triangles, self.vertices.shape[0])
        return self._edges


def cut_pieces(chunk: Chunk, planes: CandidatePlanes, plane_id: int, tolerance: float
               ) -> list[tuple[int, Chunk]]:
    """The exact pieces of ``chunk`` cut by candidate ``plane_id`` with manifold3d, each with
    its side (-1 below, +1 above), below first; pieces of no volume are dropped."""
    n = planes.normal(plane_id)
    positive, negative = chunk.solid.split_by_plane(n.tolist(), float(planes.offsets[plane_id]))
    sides = tuple(chunk.side_of(p) for p in chunk.plane_ids)
    out = []
    for side, part in ((-1, negative), (1, positive)):
        for body in solid_bodies(part):
            out.append((side, make_chunk(body, planes, chunk.plane_ids + (plane_id,),
                                         sides + (side,), tolerance)))
    return out


def exact_cut_stats(chunk: Chunk, planes: CandidatePlanes, plane_id: int,
                    weights: ScoreWeights) -> dict[str, float | int | bool]:
    """The kernel's figures for one candidate, from a real cut (the fallback of the kernel)."""
    pieces = [c for _, c in cut_pieces(chunk, planes, plane_id, weights.eps)]
    volumes = np.array([c.volume for c in pieces]) if pieces else np.zeros(1)
    return {"n_pieces": len(pieces), "sum_v": float(volumes.sum()),
            "sum_v2": float(np.sum(volumes**2)), "max_v": float(volumes.max()),
            "min_v": float(volumes.min()), "sum_g": float(sum(c.score(weights) for c in pieces)),
            "sum_x": float(np.maximum(volumes - weights.max_load, 0.0).sum()), "uncertain": False}


def triangle_edges(triangles: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Pair the half-edges of a closed 2-manifold into (vertices, faces) per undirected edge."""
    a = triangles.reshape(-1)
    b = np.roll(triangles, -1, axis=1).reshape(-1)
    faces = np.repeat(np.arange(triangles.shape[0], dtype=np.int64), 3)
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    key = lo.astype(np.int64) * n_vertices + hi
    order = np.argsort(key, kind="stable")
    key = key[order]
    if key.shape[0] % 2 or np.any(key[0::2] != key[1::2]):
        raise ValueError("the chunk surface is not a closed 2-manifold")
    first = order[0::2]
    second = order[1::2]
    edge_vertices = np.column_stack([lo[first], hi[first]]).astype(np.int64)
    edge_faces = np.column_stack([faces[first], faces[second]]).astype(np.int64)
    return np.ascontiguousarray(edge_vertices), np.ascontiguousarray(edge_faces)


def solid_centroid(vertices: np.ndarray, triangles: np.ndarray) -> tuple[float, np.ndarray]:
    """Volume and centre of mass of a closed, outward-oriented triangle mesh."""
    v0 = vertices[triangles[:, 0]]
    v1 = vertices[triangles[:, 1]]
    v2 = vertices[triangles[:, 2]]
    six_vol = np.einsum("ij,ij->i", v0, np.cross(v1, v2))
    volume = float(six_vol.sum() / 6.0)
    if volume == 0.0:
        return 0.0, vertices.mean(axis=0)
    centroid = (six_vol[:, None] * (v0 + v1 + v2)).sum(axis=0) / (24.0 * volume)
    return volume, centroid


def make_chunk(solid: m3d.Manifold, planes: CandidatePlanes, plane_ids: tuple[int, ...],
               sides: tuple[int, ...], tolerance: float) -> Chunk:
    """Build a chunk from a connected solid and the planes of its ancestry (with its sides).

    Only planes on which the solid really has a face are kept: a later cut can remove a face.
    """
    vertices, triangles = manifold_arrays(solid)
    masks = np.zeros(triangles.shape[0], dtype=np.uint64)
    kept: list[int] = []
    side_bits = 0
    for plane_id, side in zip(plane_ids, sides):
        n = planes.normal(plane_id)
        on_vertex = np.abs(vertices @ n - planes.offsets[plane_id]) < tolerance
        on_tri = on_vertex[triangles].all(axis=1)
        if not on_tri.any():
            continue
        if len(kept) >= MAX_FACE_PLANES:
            raise ValueError("a chunk has faces on more than 64 cut planes")
        bit = len(kept)
        masks[on_tri] |= np.uint64(1) << np.uint64(bit)
        if side > 0:
            side_bits |= 1 << bit
        kept.append(plane_id)
    _, centroid = solid_centroid(vertices, triangles)
    return Chunk(solid=solid, vertices=vertices, triangles=triangles, volume=float(solid.volume()),
                 centroid=centroid, plane_ids=tuple(kept), side_bits=side_bits, tri_masks=masks)
