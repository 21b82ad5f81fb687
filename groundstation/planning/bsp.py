"""The BSP tree of the final cuts and the paper's priority order P_ord.

The paper reorders the chosen planes by the z of their origin (low to high), re-executes the cuts
in that order (each plane splits every region it meets; negative side left) and reads P_ord from
an in-order traversal. Because every plane of the final set cuts every chunk it meets, the chunks
are the same in any cut order; so the reordered tree is built here by classifying the final
chunks plane by plane instead of cutting again. A region holding several bodies that no later
plane separates becomes a ``parts`` node (the bodies in a stable order: lowest first).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

BSPNode = dict  # {"plane": i, "left": node, "right": node} | {"chunk": i} | {"parts": [node...]}


@dataclass(frozen=True)
class OrderedPlane:
    """A chosen plane: ``dot(normal, x) = offset``, with the origin used to order the cuts."""

    normal: np.ndarray
    offset: float
    origin: np.ndarray


def order_planes_by_origin_z(planes: Sequence[OrderedPlane]) -> list[int]:
    """Indices of ``planes`` sorted by origin z, low to high (ties: by offset, then input order)."""
    return sorted(range(len(planes)), key=lambda i: (planes[i].origin[2], planes[i].offset, i))


def chunk_side(centroid: np.ndarray, plane: OrderedPlane) -> int:
    """-1 (negative, below) or +1: the side of ``plane`` a chunk with this centroid lies on.

    A chunk is never crossed by a final plane, so its centre of mass (strictly inside it, on the
    chunk's side of the plane) decides.
    """
    return 1 if float(np.dot(plane.normal, centroid)) - plane.offset > 0.0 else -1


def build_bsp(centroids: Sequence[np.ndarray], planes: Sequence[OrderedPlane],
              plane_order: Sequence[int]) -> BSPNode:
    """The BSP tree over chunk indices ``0..len(centroids)-1`` with planes applied in
    ``plane_order``; node ``plane`` values are indices into ``planes``."""
    sides = np.array([[chunk_side(c, p) for p in planes] for c in centroids], dtype=np.int64)
    if sides.size == 0:
        sides = np.zeros((len(centroids), 0), dtype=np.int64)

    def build(members: list[int], start: int) -> BSPNode:
        for pos in range(start, len(plane_order)):
            q = plane_order[pos]
            left = [m for m in members if sides[m, q] < 0]
            right = [m for m in members if sides[m, q] > 0]
            if left and right:
                return {"plane": q, "left": build(left, pos + 1), "right": build(right, pos + 1)}
        if len(members) == 1:
            return {"chunk": members[0]}
        lowest_first = sorted(members, key=lambda m: (float(centroids[m][2]), m))
        return {"parts": [{"chunk": m} for m in lowest_first]}

    return build(list(range(len(centroids))), 0)


def in_order_chunks(node: BSPNode) -> list[int]:
    """Leaves left to right: the paper's in-order traversal (negative subtree first)."""
    if "chunk" in node:
        return [node["chunk"]]
    if "parts" in node:
        return [c for part in node["parts"] for c in in_order_chunks(part)]
    return in_order_chunks(node["left"]) + in_order_chunks(node["right"])


def relabel(node: BSPNode, chunk_ids: dict[int, int], plane_ids: dict[int, int]) -> BSPNode:
    """A copy of the tree with chunk and plane indices replaced through the given maps."""
    if "chunk" in node:
        return {"chunk": chunk_ids[node["chunk"]]}
    if "parts" in node:
        return {"parts": [relabel(p, chunk_ids, plane_ids) for p in node["parts"]]}
    return {"plane": plane_ids[node["plane"]], "left": relabel(node["left"], chunk_ids, plane_ids),
            "right": relabel(node["right"], chunk_ids, plane_ids)}
