"""The inner loop of the pre-dispatch check, compiled (numba).

:func:`.deconfliction.tracks_clearance` compares a candidate sortie's track with a flying UAV's
at every shift of up to the plan slack either way. The allocator asks it for every waiting
UAV, every candidate chunk and every UAV in flight at each dispatch, so in numpy its cost was
the dozens of small array operations per call, not the arithmetic: the pavilion's forecast
spent most of its time there. One compiled pass over the sample pairs does the same sums.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def evenly_spaced(t: np.ndarray) -> bool:
    """Whether the times ``t`` are spaced by their first step (to a millionth of it)."""
    if len(t) < 3:
        return True
    dt = t[1] - t[0]
    for j in range(2, len(t)):  # noqa: SIM110 (numba compiles loops, not generators)
        if abs(t[j] - t[0] - j * dt) > 1e-6 * abs(dt):
            return False
    return True


@njit(cache=True)
def horizontal_gap(pa: np.ndarray, pb: np.ndarray) -> float:
    """Horizontal distance (m) between the bounding boxes of two sets of positions."""
    lo_a = pa[0, :2].copy()
    hi_a = pa[0, :2].copy()
    lo_b = pb[0, :2].copy()
    hi_b = pb[0, :2].copy()
    for j in range(pa.shape[0]):
        for k in range(2):
            lo_a[k] = min(lo_a[k], pa[j, k])
            hi_a[k] = max(hi_a[k], pa[j, k])
    for j in range(pb.shape[0]):
        for k in range(2):
            lo_b[k] = min(lo_b[k], pb[j, k])
            hi_b[k] = max(hi_b[k], pb[j, k])
    d2 = 0.0
    for k in range(2):
        g = max(0.0, lo_a[k] - hi_b[k], lo_b[k] - hi_a[k])
        d2 += g * g
    return math.sqrt(d2)


@njit(cache=True)
def shifted_clearance(pa: np.ndarray, t0: float, dt: float, shifts: int, tb: np.ndarray,
                      pb: np.ndarray, reach: float, body_a: float, rod_a: float,
                      extruder_a: float, body_b: float, rod_b: float, extruder_b: float
                      ) -> float:
    """Smallest clearance (m) between track ``a`` (positions ``pa`` at ``t0 + j dt``) and track
    ``b`` (``pb`` at increasing times ``tb``, interpolated) when ``a`` runs ``s dt`` later for
    every ``s`` below ``shifts``, counted only where ``b`` exists; pairs farther apart
    horizontally than ``reach`` are skipped (inf if none is left).

    Each UAV is its body sphere and its extruder rod below it, both vertical segments with a
    radius, as in :func:`.deconfliction.uav_distance`."""
    n = pa.shape[0]
    size = n + shifts - 1
    q = np.empty((size, 3))
    inside = np.zeros(size, dtype=np.bool_)
    m, last = 0, len(tb) - 1
    for i in range(size):  # b at a's sample j shifted by s: grid time t0 + (j + s) dt
        x = t0 + i * dt
        if x < tb[0] or x > tb[last]:
            continue
        inside[i] = True
        if last == 0:
            q[i] = pb[0]
            continue
        while m < last - 1 and tb[m + 1] < x:
            m += 1
        span = tb[m + 1] - tb[m]
        f = (x - tb[m]) / span if span > 0 else 0.0
        for k in range(3):
            q[i, k] = pb[m, k] + f * (pb[m + 1, k] - pb[m, k])
    best = math.inf
    reach2 = reach * reach
    for j in range(n):
        xa, ya, za = pa[j, 0], pa[j, 1], pa[j, 2]
        for s in range(shifts):
            i = j + s
            if not inside[i]:
                continue
            dx, dy = q[i, 0] - xa, q[i, 1] - ya
            d2 = dx * dx + dy * dy
            if d2 >= reach2:
                continue
            zb = q[i, 2]
            for part_a in range(2):
                lo_a = za - extruder_a if part_a else za
                ra = rod_a if part_a else body_a
                for part_b in range(2):
                    lo_b = zb - extruder_b if part_b else zb
                    rb = rod_b if part_b else body_b
                    gap = max(0.0, lo_a - zb, lo_b - za)
                    d = math.sqrt(d2 + gap * gap) - ra - rb
                    if d < best:
                        best = d
    return best
