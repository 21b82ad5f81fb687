"""A lower bound on the fleet makespan from each UAV's sorties as paths (a flow relaxation).

:func:`.optimiser.per_uav_bound` charges every chunk its UAV's *shortest* way in, as if each
chunk could follow its nearest neighbour. A UAV's sortie is a path: a chunk has one chunk
before it and one after, so two chunks cannot both come from the same nearest one. This
relaxation keeps that: per UAV, a chunk's way in is a hop from exactly one chunk (or the way
out from the pad, opening a sortie) and its way on a hop to exactly one (or the way home,
closing one), a network flow whose cost is every hop flown. Chunks, hops, ways out and home
are fractional (a linear programme; what it drops is the order in time and the subtours that
time would break); the number of each UAV's sorties is whole once time allows. The sorties
carry the UAV's material within its load and its flight within its usable time, and its
flights and services fit between its ``ready_s`` and the makespan.

Hops that no schedule of the model can fly are left out: back to a chunk the first one rests
on (it is printed already), or between two chunks that do not fit one sortie (material or
battery). On the pavilion with four UAVs this proves 3604 s, where the shortest-hop counting
proves 3558 s. HiGHS solves it (``scipy.optimize.milp``): the linear programme first, all
fractional (half a second there), then with whole sortie counts in the time left; cut short,
HiGHS's proven dual bound still holds. Pure: no I/O.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .schedule_model import RESOLUTION, Problem, ancestors, cm3, flyable_hops, units

__all__ = ["flow_bound"]


def flow_bound(problem: Problem, time_limit: float = 2.0) -> float:
    """The flow relaxation's proven lower bound on the makespan (s), in the model's units
    (durations rounded up to :data:`.schedule_model.RESOLUTION`, material to cm^3, as the
    model counts them), solved by HiGHS within ``time_limit`` s. 0 when HiGHS proves
    nothing in that time."""
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import coo_matrix

    tasks = {t.chunk_id: t for t in problem.tasks}
    if not tasks or not problem.vehicles:
        return 0.0
    dur = {c: units(t.print_s) for c, t in tasks.items()}
    mat = {c: cm3(t.material_m3) for c, t in tasks.items()}
    below = ancestors(problem)
    service = units(problem.service_time)
    columns: list[float] = [1.0]  # cost per variable: the makespan is column 0
    integer: list[int] = [0]
    upper: list[float] = [np.inf]
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    lo: list[float] = []
    hi: list[float] = []

    def column(cost: float = 0.0, whole: bool = False, top: float = 1.0) -> int:
        columns.append(cost)
        integer.append(int(whole))
        upper.append(top)
        return len(columns) - 1

    def row(coefs: dict[int, float], low: float, high: float) -> None:
        r = len(lo)
        for j, a in coefs.items():
            rows.append(r)
            cols.append(j)
            vals.append(a)
        lo.append(low)
        hi.append(high)

    flies: dict[int, list[int]] = {c: [] for c in tasks}
    for v in problem.vehicles:
        mine = [c for c, t in tasks.items() if problem.can_fly(v, t)]
        if not mine:
            continue
        cap, usable = cm3(v.material_m3, up=False), units(v.usable_s)
        out = {c: units(problem.out_s[(v.name, c)]) for c in mine}
        back = {c: units(problem.back_s[(v.name, c)]) for c in mine}
        y = {c: column() for c in mine}
        first = {c: column() for c in mine}
        last = {c: column() for c in mine}
        k = column(whole=True, top=len(mine))
        work: dict[int, float] = {}  # the UAV's flight time, per variable
        for c in mine:
            flies[c].append(y[c])
            work[y[c]] = dur[c]
            work[first[c]] = out[c]
            work[last[c]] = back[c]
        into: dict[int, dict[int, float]] = {c: {first[c]: 1.0, y[c]: -1.0} for c in mine}
        onto: dict[int, dict[int, float]] = {c: {last[c]: 1.0, y[c]: -1.0} for c in mine}
        for (a, b), hop in flyable_hops(problem, v, below).items():
            z = column()
            work[z] = hop
            into[b][z] = 1.0
            onto[a][z] = 1.0
        for c in mine:
            row(into[c], 0.0, 0.0)
            row(onto[c], 0.0, 0.0)
        row({first[c]: 1.0 for c in mine} | {k: -1.0}, 0.0, 0.0)
        row({y[c]: float(mat[c]) for c in mine} | {k: -float(cap)}, -np.inf, 0.0)
        row(work | {k: -float(usable)}, -np.inf, 0.0)
        row(work | {k: float(service), 0: -1.0}, -np.inf, float(service - units(v.ready_s)))
    for ys in flies.values():
        row(dict.fromkeys(ys, 1.0), 1.0, 1.0)
    matrix = coo_matrix((vals, (rows, cols)), shape=(len(lo), len(columns))).tocsr()
    began = time.perf_counter()
    problem_args = {"c": np.array(columns), "constraints": LinearConstraint(matrix, lo, hi),
                    "bounds": Bounds(0.0, np.array(upper))}
    # first the linear programme, all fractional: fast (under a second on the pavilion) and
    # proven once solved; then, in the time left, with whole sortie counts
    relaxed = milp(**problem_args, options={"time_limit": float(time_limit), "disp": False})
    proven = float(relaxed.fun) if relaxed.status == 0 and relaxed.fun is not None else 0.0
    left = float(time_limit) - (time.perf_counter() - began)
    if left > 0.1 and relaxed.status == 0:
        whole = milp(**problem_args, integrality=np.array(integer),
                     options={"time_limit": left, "disp": False})
        dual = getattr(whole, "mip_dual_bound", None)  # proven, also when cut short
        if dual is not None and math.isfinite(dual):
            proven = max(proven, float(dual))
    if not math.isfinite(proven) or proven <= 0:
        return 0.0
    # the model's makespan is a whole number of units (less HiGHS's feasibility tolerance)
    return max(0.0, math.ceil(proven * (1 - 1e-7) - 1e-6) * RESOLUTION)
