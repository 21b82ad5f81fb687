"""Fast evaluation of one chunk against every candidate plane, without building the cut meshes.

Why: the beam search scores thousands of (tree, plane) pairs, but a score only needs, per cut
chunk, the pieces' volumes and seed flags. Those follow from the chunk's surface alone:

* Volume of the part below a plane dot(n, x) = t: with the field F = (dot(n, x) - t) n
  (divergence 1, zero on the plane) the divergence theorem gives
  V = sum over the surface part below of integral (dot(n, x) - t)(n . N) dA, so the cap never has
  to be built; each clipped triangle contributes (n . A) * area fraction * centroid height.
* Connected pieces: union-find over the triangles of each side, joined through edges lying
  (partly) on that side. Pieces joined only through the new cap (a solid with an inner void)
  count as several here; the chosen cuts are redone exactly with manifold3d, so this only
  affects the ranking of such rare candidates, never the plan's geometry.
* Seed flags: each triangle carries a bit mask of the chunk's earlier cut planes it lies on; a
  piece below the new plane is a seed when none of its cut faces is on a plane it lies above.

The whole family of offsets of a normal is swept with the normal's projections computed once;
normals run in parallel threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

CHUNK_STATS = ("touched", "n_pieces", "sum_v", "sum_v2", "sum_g", "max_v", "min_v")


@njit(cache=True, inline="always")
def _find(parent: np.ndarray, i: int) -> int:
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@njit(cache=True, inline="always")
def _union(parent: np.ndarray, a: int, b: int) -> None:
    ra = _find(parent, a)
    rb = _find(parent, b)
    if ra != rb:
        if ra < rb:
            parent[rb] = ra
        else:
            parent[ra] = rb


@njit(cache=True)
def _popcount(x: np.uint64) -> int:
    count = 0
    while x:
        x &= x - np.uint64(1)
        count += 1
    return count


@njit(cache=True)
def _below_contribution(h0: float, h1: float, h2: float, n_area: float) -> float:
    """Volume term of the part of a triangle with h < 0 (see the module docstring)."""
    b0 = h0 < 0.0
    b1 = h1 < 0.0
    b2 = h2 < 0.0
    nb = int(b0) + int(b1) + int(b2)
    if nb == 0:
        return 0.0
    mean = (h0 + h1 + h2) / 3.0
    if nb == 3:
        return n_area * mean
    if nb == 1:
        if b0:
            a, b, c = h0, h1, h2
        elif b1:
            a, b, c = h1, h2, h0
        else:
            a, b, c = h2, h0, h1
        sb = a / (a - b)
        sc = a / (a - c)
        return n_area * sb * sc * a / 3.0
    # two below: the whole triangle minus the small one around the vertex above
    if not b0:
        c, a, b = h0, h1, h2
    elif not b1:
        c, a, b = h1, h2, h0
    else:
        c, a, b = h2, h0, h1
    ra = c / (c - a)
    rb = c / (c - b)
    return n_area * (mean - ra * rb * c / 3.0)


@njit(cache=True, parallel=True)
def evaluate_chunk(vertices, triangles, edge_vertices, edge_faces, area_vectors, tri_masks,
                   side_bits, normals, offsets, starts, g_part, g_faces, eps,
                   touched, n_pieces, sum_v, sum_v2, sum_g, max_v, min_v):
    """Fill the per-candidate statistics of cutting one chunk by every candidate plane."""
    n_normals = normals.shape[0]
    nv = vertices.shape[0]
    nf = triangles.shape[0]
    ne = edge_vertices.shape[0]
    for i in prange(n_normals):
        nx = normals[i, 0]
        ny = normals[i, 1]
        nz = normals[i, 2]
        d = np.empty(nv)
        dmin = np.inf
        dmax = -np.inf
        for v in range(nv):
            dv = vertices[v, 0] * nx + vertices[v, 1] * ny + vertices[v, 2] * nz
            d[v] = dv
            dmin = min(dmin, dv)
            dmax = max(dmax, dv)
        n_area = np.empty(nf)
        for f in range(nf):
            n_area[f] = (area_vectors[f, 0] * nx + area_vectors[f, 1] * ny
                         + area_vectors[f, 2] * nz)
        h = np.empty(nv)
        parent_b = np.empty(nf, dtype=np.int64)
        parent_a = np.empty(nf, dtype=np.int64)
        vol_b = np.empty(nf)
        vol_a = np.empty(nf)
        mask_b = np.empty(nf, dtype=np.uint64)
        for k in range(starts[i], starts[i + 1]):
            t = offsets[k]
            if not (dmin < t - eps and dmax > t + eps):
                touched[k] = False
                n_pieces[k] = 0
                sum_v[k] = 0.0
                sum_v2[k] = 0.0
                sum_g[k] = 0.0
                max_v[k] = 0.0
                min_v[k] = 0.0
                continue
            for v in range(nv):
                hv = d[v] - t
                h[v] = 0.0 if abs(hv) < eps else hv
            for f in range(nf):
                parent_b[f] = f
                parent_a[f] = f
                vol_b[f] = 0.0
                vol_a[f] = 0.0
                mask_b[f] = np.uint64(0)
            for e in range(ne):
                ha = h[edge_vertices[e, 0]]
                hb = h[edge_vertices[e, 1]]
                if ha < 0.0 or hb < 0.0:
                    _union(parent_b, edge_faces[e, 0], edge_faces[e, 1])
                if ha > 0.0 or hb > 0.0:
                    _union(parent_a, edge_faces[e, 0], edge_faces[e, 1])
            for f in range(nf):
                h0 = h[triangles[f, 0]]
                h1 = h[triangles[f, 1]]
                h2 = h[triangles[f, 2]]
                below = _below_contribution(h0, h1, h2, n_area[f])
                total = n_area[f] * (h0 + h1 + h2) / 3.0
                if h0 < 0.0 or h1 < 0.0 or h2 < 0.0:
                    r = _find(parent_b, f)
                    vol_b[r] += below
                    mask_b[r] |= tri_masks[f]
                if h0 > 0.0 or h1 > 0.0 or h2 > 0.0:
                    r = _find(parent_a, f)
                    vol_a[r] += total - below
            count = 0
            sv = 0.0
            sv2 = 0.0
            sg = 0.0
            vmax = 0.0
            vmin = np.inf
            for f in range(nf):
                h0 = h[triangles[f, 0]]
                h1 = h[triangles[f, 1]]
                h2 = h[triangles[f, 2]]
                if (h0 < 0.0 or h1 < 0.0 or h2 < 0.0) and parent_b[f] == f:
                    vb = vol_b[f]
                    count += 1
                    sv += vb
                    sv2 += vb * vb
                    vmax = max(vmax, vb)
                    vmin = min(vmin, vb)
                    if (mask_b[f] & side_bits) == 0:
                        sg += g_part + g_faces * (_popcount(mask_b[f]) + 1)
                if (h0 > 0.0 or h1 > 0.0 or h2 > 0.0) and parent_a[f] == f:
                    va = vol_a[f]
                    count += 1
                    sv += va
                    sv2 += va * va
                    vmax = max(vmax, va)
                    vmin = min(vmin, va)
            touched[k] = True
            n_pieces[k] = count
            sum_v[k] = sv
            sum_v2[k] = sv2
            sum_g[k] = sg
            max_v[k] = vmax
            min_v[k] = vmin


def new_stats(size: int) -> dict[str, np.ndarray]:
    """Empty per-candidate statistic arrays of one chunk."""
    return {
        "touched": np.zeros(size, dtype=np.bool_),
        "n_pieces": np.zeros(size, dtype=np.int64),
        "sum_v": np.zeros(size),
        "sum_v2": np.zeros(size),
        "sum_g": np.zeros(size),
        "max_v": np.zeros(size),
        "min_v": np.zeros(size),
    }
