"""Fast evaluation of one chunk against every candidate plane, without building the cut meshes.

Why: the beam search scores thousands of (tree, plane) pairs, but a score only needs, per cut
chunk, the pieces' volumes and seed flags. Those follow from the chunk's surface alone:

* Volume of the part below a plane dot(n, x) = t: with the field F = (dot(n, x) - t) n
  (divergence 1, zero on the plane) the divergence theorem gives
  V = sum over the surface part below of integral (dot(n, x) - t)(n . N) dA, so the cap never has
  to be built; each clipped triangle contributes (n . A) * area fraction * centroid height.
* Connected pieces: union-find over the triangles of each side, joined through edges lying
  (partly) on that side. On a shell the surfaces of one piece may meet only through the new
  cap (the top of a dome cut off: its outer and inner surfaces are not joined by any triangle).
  Such a surface component encloses a negative volume (its normals face the hollow). It is
  merged into the piece whose cap it is a hole of: the innermost positive component whose
  section loops enclose one of its section points (ray casting in the plane). A negative
  component with no section loop (a void wholly on one side) or that no loop encloses is left
  to an exact cut: the candidate is flagged ``uncertain`` and :mod:`.chunk` cuts it with
  manifold3d instead of trusting these figures.
* Excess: the volume by which the pieces exceed the largest UAV load (what the fit-first
  ranking of :mod:`.beam_search` drives to zero when the paper's heuristic dead-ends).
* Seed flags: each triangle carries a bit mask of the chunk's earlier cut planes it lies on; a
  piece below the new plane is a seed when none of its cut faces is on a plane it lies above.

The whole family of offsets of a normal is swept with the normal's projections computed once;
normals run in parallel threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

CHUNK_STATS = ("touched", "n_pieces", "sum_v", "sum_v2", "sum_g", "max_v", "min_v",
               "sum_x", "uncertain")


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
def _section_segment(p0, p1, p2, h0, h1, h2, u, v, out):
    """The segment where a triangle meets the plane h = 0, in plane coordinates (u, v).

    Returns False unless the triangle meets the plane in a segment (not a point, not a face).
    """
    count = 0
    hs = (h0, h1, h2)
    for i in range(3):
        a = p0 if i == 0 else (p1 if i == 1 else p2)
        b = p1 if i == 0 else (p2 if i == 1 else p0)
        ha = hs[i]
        hb = hs[(i + 1) % 3]
        if ha == 0.0:
            if count < 2:
                out[count, 0] = a[0] * u[0] + a[1] * u[1] + a[2] * u[2]
                out[count, 1] = a[0] * v[0] + a[1] * v[1] + a[2] * v[2]
            count += 1
        elif (ha < 0.0 and hb > 0.0) or (ha > 0.0 and hb < 0.0):
            s = ha / (ha - hb)
            x = a[0] + s * (b[0] - a[0])
            y = a[1] + s * (b[1] - a[1])
            z = a[2] + s * (b[2] - a[2])
            if count < 2:
                out[count, 0] = x * u[0] + y * u[1] + z * u[2]
                out[count, 1] = x * v[0] + y * v[1] + z * v[2]
            count += 1
    return count == 2


@njit(cache=True)
def _encloses(seg, seg_root, n_seg, root, px, py) -> bool:
    """Ray casting: is (px, py) inside the section loops of component ``root``?"""
    inside = False
    for s in range(n_seg):
        if seg_root[s] != root:
            continue
        ax = seg[s, 0]
        ay = seg[s, 1]
        bx = seg[s, 2]
        by = seg[s, 3]
        if (ay > py) != (by > py):
            x = ax + (py - ay) * (bx - ax) / (by - ay)
            if x > px:
                inside = not inside
    return inside


@njit(cache=True)
def _merge_holes(parent, in_side, vol, mask, seg, seg_root, n_seg, nf, vol_tol) -> bool:
    """Merge each negative-volume surface component into the piece it is a hole of.

    ``seg_root`` holds, per section segment, its component on this side. Returns False when a
    negative component could not be placed (the caller then asks for an exact cut).
    """
    ok = True
    for r in range(nf):
        if not in_side[r] or parent[r] != r or vol[r] >= -vol_tol:
            continue
        probe = -1
        for s in range(n_seg):
            if seg_root[s] == r:
                probe = s
                break
        if probe < 0:
            ok = False
            continue
        px = 0.5 * (seg[probe, 0] + seg[probe, 2])
        py = 0.5 * (seg[probe, 1] + seg[probe, 3])
        best = -1
        best_depth = -1
        for q in range(nf):
            if not in_side[q] or parent[q] != q or vol[q] <= vol_tol or q == r:
                continue
            if not _encloses(seg, seg_root, n_seg, q, px, py):
                continue
            # innermost container: the one whose own probe lies inside most other containers
            qprobe = -1
            for s in range(n_seg):
                if seg_root[s] == q:
                    qprobe = s
                    break
            depth = 0
            if qprobe >= 0:
                qx = 0.5 * (seg[qprobe, 0] + seg[qprobe, 2])
                qy = 0.5 * (seg[qprobe, 1] + seg[qprobe, 3])
                for o in range(nf):
                    if (o != q and o != r and in_side[o] and parent[o] == o
                            and vol[o] > vol_tol and _encloses(seg, seg_root, n_seg, o, qx, qy)):
                        depth += 1
            if depth > best_depth:
                best = q
                best_depth = depth
        if best < 0:
            ok = False
            continue
        vol[best] += vol[r]
        mask[best] |= mask[r]
        parent[r] = best
    return ok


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
                   side_bits, normals, offsets, starts, g_part, g_faces, eps, max_load,
                   touched, n_pieces, sum_v, sum_v2, sum_g, max_v, min_v, sum_x, uncertain):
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
        mask_a = np.zeros(nf, dtype=np.uint64)
        in_b = np.empty(nf, dtype=np.bool_)
        in_a = np.empty(nf, dtype=np.bool_)
        seg = np.empty((nf, 4))
        seg_b = np.empty(nf, dtype=np.int64)
        seg_a = np.empty(nf, dtype=np.int64)
        seg_tri = np.empty(nf, dtype=np.int64)
        pts = np.empty((2, 2))
        # an orthonormal basis (u, v) of the cutting planes of this normal
        if abs(nx) < 0.9:
            ux, uy, uz = 0.0, nz, -ny
        else:
            ux, uy, uz = -nz, 0.0, nx
        un = np.sqrt(ux * ux + uy * uy + uz * uz)
        u = np.array([ux / un, uy / un, uz / un])
        vv = np.array([ny * u[2] - nz * u[1], nz * u[0] - nx * u[2], nx * u[1] - ny * u[0]])
        vol_tol = 1e-12 * max(1.0, (dmax - dmin) ** 3)
        for k in range(starts[i], starts[i + 1]):
            t = offsets[k]
            if not (dmin < t - eps and dmax > t + eps):
                touched[k] = False
                uncertain[k] = False
                n_pieces[k] = 0
                sum_v[k] = 0.0
                sum_v2[k] = 0.0
                sum_g[k] = 0.0
                max_v[k] = 0.0
                min_v[k] = 0.0
                sum_x[k] = 0.0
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
            has_hole = False
            for f in range(nf):
                h0 = h[triangles[f, 0]]
                h1 = h[triangles[f, 1]]
                h2 = h[triangles[f, 2]]
                in_b[f] = h0 < 0.0 or h1 < 0.0 or h2 < 0.0
                in_a[f] = h0 > 0.0 or h1 > 0.0 or h2 > 0.0
                if (in_b[f] and parent_b[f] == f and vol_b[f] < -vol_tol) or (
                        in_a[f] and parent_a[f] == f and vol_a[f] < -vol_tol):
                    has_hole = True
            is_uncertain = False
            if has_hole:
                n_seg = 0
                for f in range(nf):
                    if not (in_b[f] or in_a[f]):
                        continue
                    if _section_segment(vertices[triangles[f, 0]], vertices[triangles[f, 1]],
                                        vertices[triangles[f, 2]], h[triangles[f, 0]],
                                        h[triangles[f, 1]], h[triangles[f, 2]], u, vv, pts):
                        seg[n_seg, 0] = pts[0, 0]
                        seg[n_seg, 1] = pts[0, 1]
                        seg[n_seg, 2] = pts[1, 0]
                        seg[n_seg, 3] = pts[1, 1]
                        seg_tri[n_seg] = f
                        n_seg += 1
                for s in range(n_seg):
                    f = seg_tri[s]
                    seg_b[s] = _find(parent_b, f) if in_b[f] else -1
                    seg_a[s] = _find(parent_a, f) if in_a[f] else -1
                ok_b = _merge_holes(parent_b, in_b, vol_b, mask_b, seg, seg_b, n_seg, nf,
                                    vol_tol)
                ok_a = _merge_holes(parent_a, in_a, vol_a, mask_a, seg, seg_a, n_seg, nf,
                                    vol_tol)
                is_uncertain = not (ok_b and ok_a)
            count = 0
            sv = 0.0
            sv2 = 0.0
            sg = 0.0
            vmax = 0.0
            vmin = np.inf
            sx = 0.0
            for f in range(nf):
                if in_b[f] and parent_b[f] == f:
                    vb = vol_b[f]
                    sx += max(vb - max_load, 0.0)
                    count += 1
                    sv += vb
                    sv2 += vb * vb
                    vmax = max(vmax, vb)
                    vmin = min(vmin, vb)
                    if (mask_b[f] & side_bits) == 0:
                        sg += g_part + g_faces * (_popcount(mask_b[f]) + 1)
                if in_a[f] and parent_a[f] == f:
                    va = vol_a[f]
                    sx += max(va - max_load, 0.0)
                    count += 1
                    sv += va
                    sv2 += va * va
                    vmax = max(vmax, va)
                    vmin = min(vmin, va)
            touched[k] = True
            uncertain[k] = is_uncertain
            n_pieces[k] = count
            sum_v[k] = sv
            sum_v2[k] = sv2
            sum_g[k] = sg
            max_v[k] = vmax
            min_v[k] = vmin
            sum_x[k] = sx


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
        "sum_x": np.zeros(size),
        "uncertain": np.zeros(size, dtype=np.bool_),
    }
