"""Find where a closed surface crosses itself.

Why: a shell that passes through itself (a tube swept along a path that crosses itself, a
face pushed through the opposite wall) is still a closed, consistently wound 2-manifold, so
every topological check and manifold3d accept it; but the region it encloses twice has no
defined inside, the cut kernel's volumes count it twice and the chunks' meshes would cross
themselves too. Only a geometric test finds it: every pair of triangles of the same surface
that share no vertex is tested for a proper crossing.

Broad phase: a uniform grid of cubes about as large as the triangles; each triangle is listed
in every cell its bounding box meets, and a pair is tested only in the first cell both boxes
share, so it is tested once. Narrow phase: each triangle's vertices against the other's plane
(a triangle wholly on one side cannot cross), then the two segments in which each triangle
meets the other's plane, compared along the planes' common line. Touching (a vertex on a face,
coplanar faces) is not counted as crossing: only an overlap longer than the tolerance is.
Distances are not snapped to the planes (see ``_signed``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

MAX_CELLS_PER_AXIS = 1 << 20
MAX_ENTRIES_PER_TRIANGLE = 16  # the grid is coarsened until the average is below this
CELL_PER_TRIANGLE = 4.0  # cell edge over the square root of the median triangle area


@njit(cache=True)
def _plane_segment(a, b, c, da, db, dc, direction):
    """Where triangle (a, b, c) meets a plane (signed distances da, db, dc), projected on
    ``direction``: (low, high, count) with count the number of points found."""
    lo = np.inf
    hi = -np.inf
    count = 0
    ps = (a, b, c)
    ds = (da, db, dc)
    for i in range(3):
        p = ps[i]
        q = ps[(i + 1) % 3]
        dp = ds[i]
        dq = ds[(i + 1) % 3]
        if dp == 0.0:
            s = p[0] * direction[0] + p[1] * direction[1] + p[2] * direction[2]
            lo = min(lo, s)
            hi = max(hi, s)
            count += 1
        if (dp < 0.0 and dq > 0.0) or (dp > 0.0 and dq < 0.0):
            t = dp / (dp - dq)
            x = p[0] + t * (q[0] - p[0])
            y = p[1] + t * (q[1] - p[1])
            z = p[2] + t * (q[2] - p[2])
            s = x * direction[0] + y * direction[1] + z * direction[2]
            lo = min(lo, s)
            hi = max(hi, s)
            count += 1
    return lo, hi, count


@njit(cache=True)
def _signed(n, offset, p):
    """Signed distance of ``p`` from a plane, unrounded.

    Not snapped to 0 within a tolerance: for two nearly parallel triangles (float32 noise on a
    flat, finely meshed face) a snapped vertex lies far from the planes' common line, and two
    panels side by side were taken for crossing ones. Unsnapped, each segment lies on that
    line; touching is excluded by the overlap tolerance instead.
    """
    return n[0] * p[0] + n[1] * p[1] + n[2] * p[2] - offset


@njit(cache=True)
def _cross(vertices, triangles, normals, i, j, eps) -> bool:
    """Do triangles i and j (sharing no vertex) cross each other by more than ``eps``?"""
    a0 = vertices[triangles[i, 0]]
    a1 = vertices[triangles[i, 1]]
    a2 = vertices[triangles[i, 2]]
    b0 = vertices[triangles[j, 0]]
    b1 = vertices[triangles[j, 1]]
    b2 = vertices[triangles[j, 2]]
    na = normals[i]
    nb = normals[j]
    oa = na[0] * a0[0] + na[1] * a0[1] + na[2] * a0[2]
    ob = nb[0] * b0[0] + nb[1] * b0[1] + nb[2] * b0[2]
    db0 = _signed(na, oa, b0)
    db1 = _signed(na, oa, b1)
    db2 = _signed(na, oa, b2)
    if (db0 > 0 and db1 > 0 and db2 > 0) or (db0 < 0 and db1 < 0 and db2 < 0):
        return False
    if db0 == 0.0 and db1 == 0.0 and db2 == 0.0:
        return False  # coplanar: touching faces, not a crossing
    da0 = _signed(nb, ob, a0)
    da1 = _signed(nb, ob, a1)
    da2 = _signed(nb, ob, a2)
    if (da0 > 0 and da1 > 0 and da2 > 0) or (da0 < 0 and da1 < 0 and da2 < 0):
        return False
    line = np.cross(na, nb)
    length = np.sqrt(line[0] ** 2 + line[1] ** 2 + line[2] ** 2)
    if length < 1e-12:
        return False
    line = line / length
    alo, ahi, ac = _plane_segment(a0, a1, a2, da0, da1, da2, line)
    blo, bhi, bc = _plane_segment(b0, b1, b2, db0, db1, db2, line)
    if ac < 2 or bc < 2:
        return False
    return min(ahi, bhi) - max(alo, blo) > eps


@njit(cache=True)
def _find_crossings(vertices, triangles, normals, component, box_lo, box_hi, lo_cell, hi_cell,
                    dims, eps, limit):
    """Pairs (i, j) of crossing triangles of the same component, at most ``limit`` of them."""
    n = triangles.shape[0]
    counts = np.empty(n, dtype=np.int64)
    for f in range(n):
        counts[f] = ((hi_cell[f, 0] - lo_cell[f, 0] + 1) * (hi_cell[f, 1] - lo_cell[f, 1] + 1)
                     * (hi_cell[f, 2] - lo_cell[f, 2] + 1))
    total = counts.sum()
    keys = np.empty(total, dtype=np.int64)
    owner = np.empty(total, dtype=np.int64)
    k = 0
    for f in range(n):
        for x in range(lo_cell[f, 0], hi_cell[f, 0] + 1):
            for y in range(lo_cell[f, 1], hi_cell[f, 1] + 1):
                for z in range(lo_cell[f, 2], hi_cell[f, 2] + 1):
                    keys[k] = x + dims[0] * (y + dims[1] * z)
                    owner[k] = f
                    k += 1
    order = np.argsort(keys, kind="mergesort")
    keys = keys[order]
    owner = owner[order]
    found = np.empty((limit, 2), dtype=np.int64)
    n_found = 0
    start = 0
    while start < total and n_found < limit:
        stop = start
        while stop < total and keys[stop] == keys[start]:
            stop += 1
        cell = keys[start]
        cx = cell % dims[0]
        cy = (cell // dims[0]) % dims[1]
        cz = cell // (dims[0] * dims[1])
        for p in range(start, stop):
            i = owner[p]
            for q in range(p + 1, stop):
                j = owner[q]
                if component[i] != component[j]:
                    continue
                # the first cell both boxes meet tests the pair; the others skip it
                if (max(lo_cell[i, 0], lo_cell[j, 0]) != cx
                        or max(lo_cell[i, 1], lo_cell[j, 1]) != cy
                        or max(lo_cell[i, 2], lo_cell[j, 2]) != cz):
                    continue
                if (box_lo[i, 0] > box_hi[j, 0] or box_lo[j, 0] > box_hi[i, 0]
                        or box_lo[i, 1] > box_hi[j, 1] or box_lo[j, 1] > box_hi[i, 1]
                        or box_lo[i, 2] > box_hi[j, 2] or box_lo[j, 2] > box_hi[i, 2]):
                    continue
                shared = False
                for u in range(3):
                    for v in range(3):
                        if triangles[i, u] == triangles[j, v]:
                            shared = True
                if shared:
                    continue
                if n_found < limit and _cross(vertices, triangles, normals, i, j, eps):
                    found[n_found, 0] = min(i, j)
                    found[n_found, 1] = max(i, j)
                    n_found += 1
        start = stop
    return found[:n_found]


def crossing_triangles(vertices: np.ndarray, triangles: np.ndarray, component: np.ndarray,
                       tolerance: float, limit: int = 16) -> np.ndarray:
    """Up to ``limit`` pairs (k x 2) of triangles of the same ``component`` label that cross
    each other by more than ``tolerance`` (metres); empty when the surfaces are clean."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    triangles = np.ascontiguousarray(triangles, dtype=np.int64)
    component = np.ascontiguousarray(component, dtype=np.int64)
    if triangles.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    corners = vertices[triangles]
    edge1 = corners[:, 1] - corners[:, 0]
    edge2 = corners[:, 2] - corners[:, 0]
    normals = np.cross(edge1, edge2)
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.ascontiguousarray(normals / np.where(norm > 0, norm, 1.0))
    box_lo = corners.min(axis=1) - tolerance
    box_hi = corners.max(axis=1) + tolerance
    origin = box_lo.min(axis=0)
    span = float(np.max(box_hi.max(axis=0) - origin))
    # cells as large as a typical triangle's area, not its box: long thin triangles (a fan
    # refined into strips) then span a few cells instead of crowding many into one
    size = max(float(np.median(np.sqrt(0.5 * norm[:, 0]))) * CELL_PER_TRIANGLE,
               span / (MAX_CELLS_PER_AXIS - 1), 1e-12)
    while True:
        lo_cell = np.floor((box_lo - origin) / size).astype(np.int64)
        hi_cell = np.floor((box_hi - origin) / size).astype(np.int64)
        entries = np.prod(hi_cell - lo_cell + 1, axis=1, dtype=np.float64).sum()
        if entries <= MAX_ENTRIES_PER_TRIANGLE * triangles.shape[0]:
            break
        size *= 2.0
    dims = (hi_cell.max(axis=0) + 1).astype(np.int64)
    return _find_crossings(vertices, triangles, normals, component, box_lo, box_hi, lo_cell,
                           hi_cell, dims, float(tolerance), int(limit))
