"""An optimised fleet schedule: chunk-to-UAV assignment and start times from a constraint model.

The reactive policy (:mod:`.allocation`) decides one chunk at a time and cannot look ahead: it
may start a short chunk that blocks, by separation, the long chain that bounds the makespan. This
module states the whole problem at once and lets CP-SAT (OR-Tools) search it, so the schedule
comes with a *proven lower bound*: no schedule of this model can finish sooner, and the gap
between the two says how much better any other rule could do.

The model (all times in s, rounded up to :data:`RESOLUTION` so that a schedule of the model is
flyable as is):

* every chunk is printed in one sortie by one UAV that can carry it: its material at most the
  UAV's load, and transit out, print and transit home within the UAV's usable flight time
  (endurance above the battery reserve) — battery and material are counted per sortie;
* a sortie occupies its UAV from take-off to landing, then the pad for ``service_time``
  (battery swap and refill) before that UAV flies again;
* a chunk starts printing only once each chunk it rests on is printed, plus ``support_gap``
  (the climb-out of the UAV that printed the support, which leaves the column above it);
* two chunks whose working volumes come within the separation (``conflicts``) never print at
  the same time; each print interval is widened by ``approach`` (descent and climb-out near the
  structure) for this check;
* the objective is the makespan: the last UAV back on its pad.

A hint (the reactive schedule, say) may be given; CP-SAT starts from it, so the optimised
schedule is never worse than the hint when the hint is feasible in the model. Pure: no clock
(except the solver's own time limit), no I/O.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from ...errors import FleetError

RESOLUTION = 0.1  # s: one model time unit
DEFAULT_TIME_LIMIT = 20.0  # s of solver time
DEFAULT_WORKERS = 2  # solver threads (the ground station's machine is shared)


@dataclass(frozen=True)
class Task:
    """One chunk as the optimiser sees it."""

    chunk_id: int
    print_s: float  # duration of its print path, approach and layer changes included
    material_m3: float
    depends_on: tuple[int, ...] = ()


@dataclass(frozen=True)
class Vehicle:
    """One UAV: its load and the flight time one sortie may last (above the reserve)."""

    name: str
    material_m3: float
    usable_s: float


@dataclass(frozen=True)
class Problem:
    """Everything the model needs; transit times per (UAV, chunk) pair."""

    tasks: tuple[Task, ...]
    vehicles: tuple[Vehicle, ...]
    out_s: Mapping[tuple[str, int], float]  # pad (take-off) to the start of the print
    back_s: Mapping[tuple[str, int], float]  # end of the print to landed on the pad
    conflicts: frozenset[frozenset[int]] = frozenset()  # chunk pairs that never print together
    service_time: float = 30.0
    support_gap: float = 0.0
    approach: float = 0.0

    def can_fly(self, vehicle: Vehicle, task: Task) -> bool:
        """Battery and material of one sortie."""
        key = (vehicle.name, task.chunk_id)
        flight = self.out_s[key] + task.print_s + self.back_s[key]
        return task.material_m3 <= vehicle.material_m3 + 1e-12 and flight <= vehicle.usable_s


@dataclass(frozen=True)
class PlannedSortie:
    """One sortie of the optimised schedule (s from the start of the print)."""

    chunk_id: int
    uav: str
    takeoff: float
    start: float  # print starts
    end: float  # print ends
    home: float  # landed on the pad


@dataclass
class OptimisedSchedule:
    """The solver's best schedule, its proven lower bound and how it was found."""

    sorties: list[PlannedSortie]
    makespan: float
    lower_bound: float
    status: str  # "optimal" or "feasible"
    solve_s: float
    service_time: float = 0.0
    uavs: list[str] = field(default_factory=list)

    @property
    def gap(self) -> float:
        """Makespan over the lower bound, less one (0: proven optimal)."""
        return self.makespan / self.lower_bound - 1.0 if self.lower_bound > 0 else 0.0

    def assignment(self) -> dict[int, str]:
        """Chunk id -> the UAV that prints it."""
        return {s.chunk_id: s.uav for s in self.sorties}

    def services(self) -> list[tuple[str, float, float]]:
        """(uav, start, end) of the services between two sorties of one UAV."""
        out = []
        for name in self.uavs:
            mine = sorted((s for s in self.sorties if s.uav == name), key=lambda s: s.takeoff)
            out.extend((name, a.home, a.home + self.service_time) for a in mine[:-1])
        return out

    def figures(self) -> dict:
        return {"makespan_s": round(self.makespan, 1), "lower_bound_s": round(self.lower_bound, 1),
                "gap": round(self.gap, 4), "status": self.status,
                "solve_s": round(self.solve_s, 2), "sorties": len(self.sorties)}


def _units(seconds: float) -> int:
    return int(math.ceil(seconds / RESOLUTION - 1e-9))


def critical_chain(problem: Problem) -> float:
    """Longest chain of prints along the dependency graph, with the shortest transits at its
    ends (s): a bound no fleet can beat however many UAVs it has."""
    tasks = {t.chunk_id: t for t in problem.tasks}
    names = [v.name for v in problem.vehicles]
    finish: dict[int, float] = {}

    def earliest_end(cid: int) -> float:
        if cid not in finish:
            t = tasks[cid]
            first = min(problem.out_s[(n, cid)] for n in names)
            ready = max((earliest_end(d) + problem.support_gap for d in t.depends_on
                         if d in tasks), default=first)
            finish[cid] = max(ready, first) + t.print_s
        return finish[cid]

    return max(earliest_end(c) + min(problem.back_s[(n, c)] for n in names) for c in tasks)


def solve(problem: Problem, hint: Mapping[int, tuple[str, float]] | None = None,
          time_limit: float = DEFAULT_TIME_LIMIT, workers: int = DEFAULT_WORKERS,
          seed: int = 0) -> OptimisedSchedule:
    """The best schedule CP-SAT finds within ``time_limit`` s and its proven lower bound.

    ``hint``: chunk id -> (UAV, print start in s), e.g. the reactive schedule's. Raises
    :class:`FleetError` when some chunk fits no UAV or no schedule was found in time.
    """
    from ortools.sat.python import cp_model

    tasks = list(problem.tasks)
    vehicles = list(problem.vehicles)
    ids = {t.chunk_id for t in tasks}
    able = {t.chunk_id: [v for v in vehicles if problem.can_fly(v, t)] for t in tasks}
    stuck = sorted(c for c, vs in able.items() if not vs)
    if stuck:
        raise FleetError(f"no UAV can print chunk(s) {', '.join(map(str, stuck))} in one sortie "
                         "(material or battery): the optimiser has no partial sorties")
    service = _units(problem.service_time)
    horizon = sum(_units(t.print_s) + max(_units(problem.out_s[(v.name, t.chunk_id)])
                                          + _units(problem.back_s[(v.name, t.chunk_id)])
                                          for v in able[t.chunk_id]) + service
                  for t in tasks)
    m = cp_model.CpModel()
    makespan = m.NewIntVar(0, horizon, "makespan")
    start: dict[int, object] = {}
    prints: dict[int, object] = {}
    near: dict[int, object] = {}
    uses: dict[tuple[str, int], object] = {}
    per_uav: dict[str, list] = {v.name: [] for v in vehicles}
    approach = _units(problem.approach)
    for t in tasks:
        c, d = t.chunk_id, _units(t.print_s)
        s = start[c] = m.NewIntVar(0, horizon, f"start{c}")
        prints[c] = m.NewIntervalVar(s, d, s + d, f"print{c}")
        near[c] = m.NewIntervalVar(s - approach, d + 2 * approach, s + d + approach, f"near{c}")
        choices = []
        for v in able[c]:
            out, back = _units(problem.out_s[(v.name, c)]), _units(problem.back_s[(v.name, c)])
            x = uses[(v.name, c)] = m.NewBoolVar(f"x{c}_{v.name}")
            choices.append(x)
            m.Add(s >= out).OnlyEnforceIf(x)
            m.Add(makespan >= s + d + back).OnlyEnforceIf(x)
            # the UAV is busy from take-off to landing, then its pad for the service
            per_uav[v.name].append(m.NewOptionalIntervalVar(
                s - out, out + d + back + service, s + d + back + service, x,
                f"sortie{c}_{v.name}"))
        m.AddExactlyOne(choices)
    gap = _units(problem.support_gap)
    for t in tasks:
        for dep in t.depends_on:
            if dep in ids:
                m.Add(start[t.chunk_id] >= start[dep] + _units(next(
                    u.print_s for u in tasks if u.chunk_id == dep)) + gap)
    for intervals in per_uav.values():
        if len(intervals) > 1:
            m.AddNoOverlap(intervals)
    for pair in problem.conflicts:
        a, b = sorted(pair)
        if a in ids and b in ids:
            m.AddNoOverlap([near[a], near[b]])
    m.Minimize(makespan)
    if hint:
        for c, (name, when) in hint.items():
            if c in start:
                m.AddHint(start[c], max(0, _units(when)))
                for v in able[c]:
                    m.AddHint(uses[(v.name, c)], int(v.name == name))
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(time_limit)
    solver.parameters.num_workers = max(1, int(workers))
    solver.parameters.random_seed = int(seed)
    begin = time.perf_counter()
    status = solver.Solve(m)
    elapsed = time.perf_counter() - begin
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        raise FleetError(f"the schedule optimiser found no schedule in {time_limit:.0f} s "
                         f"({solver.StatusName(status)})")
    sorties = []
    for t in tasks:
        c = t.chunk_id
        v = next(v for v in able[c] if solver.Value(uses[(v.name, c)]))
        s = solver.Value(start[c]) * RESOLUTION
        e = s + _units(t.print_s) * RESOLUTION
        sorties.append(PlannedSortie(c, v.name, s - _units(problem.out_s[(v.name, c)]) *
                                     RESOLUTION, s, e,
                                     e + _units(problem.back_s[(v.name, c)]) * RESOLUTION))
    sorties.sort(key=lambda p: (p.start, p.uav))
    bound = max(solver.BestObjectiveBound() * RESOLUTION, 0.0)
    value = solver.ObjectiveValue() * RESOLUTION
    return OptimisedSchedule(sorties, value, min(bound, value),
                             "optimal" if status == cp_model.OPTIMAL else "feasible", elapsed,
                             problem.service_time, [v.name for v in vehicles])


def check(schedule: OptimisedSchedule, problem: Problem) -> list[str]:
    """Every rule of the model the schedule breaks (empty: it keeps them all). Independent of
    the solver, so tests and the benchmark can trust a schedule without trusting CP-SAT."""
    problems: list[str] = []
    by_chunk = {s.chunk_id: s for s in schedule.sorties}
    tasks = {t.chunk_id: t for t in problem.tasks}
    vehicles = {v.name: v for v in problem.vehicles}
    eps = 1e-6
    missing = sorted(set(tasks) - set(by_chunk))
    if missing:
        problems.append(f"chunks never printed: {missing}")
    for s in schedule.sorties:
        t, v = tasks[s.chunk_id], vehicles[s.uav]
        if not problem.can_fly(v, t):
            problems.append(f"{s.uav} cannot carry chunk {s.chunk_id} in one sortie")
        if s.end - s.start < t.print_s - eps:
            problems.append(f"chunk {s.chunk_id} printed faster than its path")
        if s.takeoff < -eps:
            problems.append(f"chunk {s.chunk_id}: {s.uav} takes off before the start")
        for d in t.depends_on:
            if d in by_chunk and s.start < by_chunk[d].end + problem.support_gap - eps:
                problems.append(f"chunk {s.chunk_id} starts before its support {d} is printed")
    for name in vehicles:
        mine = sorted((s for s in schedule.sorties if s.uav == name), key=lambda s: s.takeoff)
        for a, b in zip(mine, mine[1:]):
            if b.takeoff < a.home + problem.service_time - eps:
                problems.append(f"{name} takes off for chunk {b.chunk_id} before its service "
                                f"after chunk {a.chunk_id} ends")
    for pair in problem.conflicts:
        a, b = (by_chunk.get(c) for c in sorted(pair))
        if a is None or b is None:
            continue
        w = problem.approach
        if a.start - w < b.end + w - eps and b.start - w < a.end + w - eps:
            problems.append(f"chunks {a.chunk_id} and {b.chunk_id} print together but their "
                            "working volumes come within the separation")
    if schedule.lower_bound > schedule.makespan + eps:
        problems.append("lower bound above the schedule's makespan")
    return problems


def as_hint(sorties: Sequence[object]) -> dict[int, tuple[str, float]]:
    """A hint from any schedule's sorties (``chunk_id``, ``uav``, ``start``): the first sortie
    of every chunk (a chunk split across sorties gives its first UAV)."""
    hint: dict[int, tuple[str, float]] = {}
    for s in sorted(sorties, key=lambda s: s.start):
        hint.setdefault(s.chunk_id, (s.uav, s.start))
    return hint
