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
* chunk pairs in ``flight_conflicts`` never have their sorties in the air at the same time
  (added lazily by the caller where the transits of a solution came too close);
* the objective is the makespan: the last UAV back on its pad.

A redundant constraint strengthens the bound: however the chunks are assigned, at most as
many sorties as there are UAVs are under way at once, each lasting at least its print, its
shortest transits and a service.

CP-SAT starts from a complete solution built by a greedy list scheduler (:func:`greedy`:
longest dependency chain first, each chunk to the UAV that can start it soonest, straight on
from its last chunk when load and battery allow), so the optimised schedule is never worse
than the greedy one, even when the time limit cuts the search short. Pure: no clock
(except the solver's own time limit), no I/O.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from ...errors import FleetError

RESOLUTION = 0.1  # s: one model time unit
SUCCESSORS = 8  # arcs kept per chunk and UAV (nearest next chunks), besides the greedy one
BOUND_TIME = 5.0  # s of solver time for the lower bound
HOVER_MAX = 10.0  # s a UAV flying straight on may wait above its next chunk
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
    """Everything the model needs; transit times per (UAV, chunk) pair and, optionally, per
    (UAV, chunk, next chunk) for flying straight on without landing."""

    tasks: tuple[Task, ...]
    vehicles: tuple[Vehicle, ...]
    out_s: Mapping[tuple[str, int], float]  # pad (take-off) to the start of the print
    back_s: Mapping[tuple[str, int], float]  # end of the print to landed on the pad
    conflicts: frozenset[frozenset[int]] = frozenset()  # chunk pairs that never print together
    service_time: float = 30.0
    support_gap: float = 0.0
    approach: float = 0.0
    # chunk pairs whose whole sorties (take-off to landing) never overlap in time: transits
    # found to meet in an earlier solution (see optimised_plan.optimise)
    flight_conflicts: frozenset[frozenset[int]] = frozenset()
    # (uav, chunk, next chunk) -> end of one print to the start of the next, in the air; a
    # missing entry: that UAV lands in between
    transfer_s: Mapping[tuple[str, int, int], float] = field(default_factory=dict)

    def can_fly(self, vehicle: Vehicle, task: Task) -> bool:
        """Battery and material of one sortie holding this chunk alone."""
        key = (vehicle.name, task.chunk_id)
        flight = self.out_s[key] + task.print_s + self.back_s[key]
        return task.material_m3 <= vehicle.material_m3 + 1e-12 and flight <= vehicle.usable_s


@dataclass(frozen=True)
class PlannedSortie:
    """One chunk of the optimised schedule (s from the start of the print): the UAV leaves the
    pad (or its previous chunk) at ``takeoff``, prints from ``start`` to ``end`` and is back
    on its pad at ``home`` (``lands``), or leaves for its next chunk then."""

    chunk_id: int
    uav: str
    takeoff: float
    start: float  # print starts
    end: float  # print ends
    home: float  # landed on the pad, or left for the next chunk
    lands: bool = True  # back on the pad after this chunk (serviced before the next)
    from_pad: bool = True  # came from the pad (not straight from another chunk)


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
    rounds: int = 1  # solves it took (transit pairs added between them)

    @property
    def gap(self) -> float:
        """Makespan over the lower bound, less one (0: proven optimal)."""
        return self.makespan / self.lower_bound - 1.0 if self.lower_bound > 0 else 0.0

    def assignment(self) -> dict[int, str]:
        """Chunk id -> the UAV that prints it."""
        return {s.chunk_id: s.uav for s in self.sorties}

    def plan_of_record(self) -> dict[int, tuple[str, float]]:
        """Chunk id -> (UAV, planned print start): what :class:`.allocation.Allocator` follows."""
        return {s.chunk_id: (s.uav, s.start) for s in self.sorties}

    def sequences(self) -> dict[str, list[int]]:
        """UAV -> the chunks it prints, in order (the plan of record)."""
        out: dict[str, list[int]] = {name: [] for name in self.uavs}
        for s in sorted(self.sorties, key=lambda s: s.start):
            out.setdefault(s.uav, []).append(s.chunk_id)
        return out

    def services(self) -> list[tuple[str, float, float]]:
        """(uav, start, end) of the services between two sorties of one UAV."""
        out = []
        for name in self.uavs:
            mine = sorted((s for s in self.sorties if s.uav == name), key=lambda s: s.start)
            out.extend((name, a.home, a.home + self.service_time) for a in mine[:-1] if a.lands)
        return out

    def figures(self) -> dict:
        return {"makespan_s": round(self.makespan, 1), "lower_bound_s": round(self.lower_bound, 1),
                "gap": round(self.gap, 4), "status": self.status,
                "solve_s": round(self.solve_s, 2), "sorties": len(self.sorties),
                "landings": sum(s.lands for s in self.sorties), "rounds": self.rounds}


def _units(seconds: float) -> int:
    return int(math.ceil(seconds / RESOLUTION - 1e-9))


MATERIAL_UNIT = 1e-6  # m^3: material in the model is counted in cm^3


def _cm3(volume: float, up: bool = True) -> int:
    x = volume / MATERIAL_UNIT
    return int(math.ceil(x - 1e-6)) if up else int(math.floor(x + 1e-6))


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


def solve(problem: Problem, time_limit: float = DEFAULT_TIME_LIMIT, workers: int = DEFAULT_WORKERS,
          seed: int = 0, successors: int = SUCCESSORS, bound_time: float = BOUND_TIME
          ) -> OptimisedSchedule:
    """The best schedule CP-SAT finds within ``time_limit`` s and its proven lower bound.

    Each UAV's chunks form one circuit through its pad (AddCircuit): an arc from chunk a to
    chunk b says b is its next chunk, either straight on (``transfer_s``) or after landing,
    a service and a new take-off; material and flight time are summed along the arcs and
    reset at every landing. To keep the model small, a chunk's next chunk on one UAV is one of
    its ``successors`` nearest (by transit time) or the greedy schedule's choice; the lower
    bound therefore comes from a separate relaxation without that restriction
    (:func:`lower_bound`), solved first for ``bound_time`` s (0: skipped), and from this
    model's own bound when no arc was left out. Raises :class:`FleetError` when some chunk
    fits no UAV or no schedule was found
    in time.
    """
    from ortools.sat.python import cp_model

    tasks = list(problem.tasks)
    by_id = {t.chunk_id: t for t in tasks}
    vehicles = list(problem.vehicles)
    able = {t.chunk_id: [v for v in vehicles if problem.can_fly(v, t)] for t in tasks}
    stuck = sorted(c for c, vs in able.items() if not vs)
    if stuck:
        raise FleetError(f"no UAV can print chunk(s) {', '.join(map(str, stuck))} in one sortie "
                         "(material or battery): the optimiser has no partial sorties")
    proven = lower_bound(problem, bound_time, workers) if bound_time > 0 else 0.0
    service = _units(problem.service_time)
    dur = {t.chunk_id: _units(t.print_s) for t in tasks}
    out = {k: _units(x) for k, x in problem.out_s.items()}
    back = {k: _units(x) for k, x in problem.back_s.items()}
    horizon = sum(dur[c] + max(out[(v.name, c)] + back[(v.name, c)] for v in able[c]) + service
                  for c in dur)
    m = cp_model.CpModel()
    makespan = m.NewIntVar(0, horizon, "makespan")
    start = {c: m.NewIntVar(0, horizon, f"start{c}") for c in dur}
    approach = _units(problem.approach)
    near = {c: m.NewIntervalVar(start[c] - approach, dur[c] + 2 * approach,
                                start[c] + dur[c] + approach, f"near{c}") for c in dur}
    plan = greedy(problem, able)
    hover_max = _units(HOVER_MAX)
    pruned = 0  # arcs left out of the model (its own bound is proven only without any)
    uses: dict[tuple[str, int], object] = {}
    lands: dict[tuple[str, int], object] = {}
    first: dict[tuple[str, int], object] = {}
    arcs_of: dict[tuple[str, int, int], object] = {}
    for v in vehicles:
        mine = [c for c in dur if v in able[c]]
        if not mine:
            continue
        cap, usable = _cm3(v.material_m3, up=False), _units(v.usable_s)
        index = {c: i + 1 for i, c in enumerate(mine)}
        load = {c: m.NewIntVar(0, cap, f"load{c}_{v.name}") for c in mine}
        air = {c: m.NewIntVar(0, usable, f"air{c}_{v.name}") for c in mine}
        arcs = []
        unused = m.NewBoolVar(f"unused_{v.name}")
        arcs.append((0, 0, unused))
        for c in mine:
            x = uses[(v.name, c)] = m.NewBoolVar(f"x{c}_{v.name}")
            lands[(v.name, c)] = m.NewBoolVar(f"land{c}_{v.name}")
            m.AddImplication(lands[(v.name, c)], x)
            arcs.append((index[c], index[c], x.Not()))
            mat = _cm3(by_id[c].material_m3)
            # from the pad: the sortie's first chunk
            f = first[(v.name, c)] = m.NewBoolVar(f"first{c}_{v.name}")
            arcs.append((0, index[c], f))
            m.Add(start[c] >= out[(v.name, c)]).OnlyEnforceIf(f)
            m.Add(load[c] == mat).OnlyEnforceIf(f)
            m.Add(air[c] == out[(v.name, c)] + dur[c]).OnlyEnforceIf(f)
            # to the pad at the end: lands, and the makespan covers the way home
            last = m.NewBoolVar(f"last{c}_{v.name}")
            arcs.append((index[c], 0, last))
            m.AddImplication(last, lands[(v.name, c)])
            m.Add(makespan >= start[c] + dur[c] + back[(v.name, c)]).OnlyEnforceIf(
                lands[(v.name, c)])
            m.Add(air[c] + back[(v.name, c)] <= usable).OnlyEnforceIf(lands[(v.name, c)])
        allowed = _successors(problem, v.name, mine, by_id, successors, plan)
        pruned += sum(len(mine) - 1 - len(_ancestors(by_id, a) & set(mine)) - len(allowed[a])
                      for a in mine)
        for a in mine:
            for b in allowed[a]:
                arc = arcs_of[(v.name, a, b)] = m.NewBoolVar(f"arc{a}_{b}_{v.name}")
                arcs.append((index[a], index[b], arc))
                la = lands[(v.name, a)]
                via_pad = back[(v.name, a)] + service + out[(v.name, b)]
                m.Add(start[b] >= start[a] + dur[a] + via_pad).OnlyEnforceIf([arc, la])
                m.Add(load[b] == _cm3(by_id[b].material_m3)).OnlyEnforceIf([arc, la])
                m.Add(air[b] == out[(v.name, b)] + dur[b]).OnlyEnforceIf([arc, la])
                hop = problem.transfer_s.get((v.name, a, b))
                if hop is not None and (
                        _cm3(by_id[a].material_m3) + _cm3(by_id[b].material_m3) > cap
                        or out[(v.name, a)] + dur[a] + _units(hop) + dur[b]
                        + back[(v.name, b)] > usable):
                    hop = None  # the two never fit one sortie
                if hop is None:
                    m.AddImplication(arc, la)
                    continue
                m.Add(start[b] >= start[a] + dur[a] + _units(hop)).OnlyEnforceIf(
                    [arc, la.Not()])
                # no long wait in the air above the next chunk (it would hover in others' way)
                m.Add(start[b] <= start[a] + dur[a] + _units(hop) + hover_max).OnlyEnforceIf(
                    [arc, la.Not()])
                m.Add(load[b] == load[a] + _cm3(by_id[b].material_m3)).OnlyEnforceIf(
                    [arc, la.Not()])
                # waiting in the air above the next chunk burns battery too
                m.Add(air[b] == air[a] + start[b] - start[a] - dur[a] + dur[b]).OnlyEnforceIf(
                    [arc, la.Not()])
        m.AddCircuit(arcs)
    for c in dur:
        m.AddExactlyOne(uses[(v.name, c)] for v in able[c])
    gap = _units(problem.support_gap)
    for t in tasks:
        for dep in t.depends_on:
            if dep in dur:
                m.Add(start[t.chunk_id] >= start[dep] + dur[dep] + gap)
    for pair in problem.conflicts:
        a, b = sorted(pair)
        if a in dur and b in dur:
            m.AddNoOverlap([near[a], near[b]])
    for pair in problem.flight_conflicts:
        a, b = sorted(pair)
        if a in dur and b in dur:
            m.AddNoOverlap([_flight(m, problem, able, start, dur, a),
                            _flight(m, problem, able, start, dur, b)])
    m.Minimize(makespan)
    for c, g in plan.items():
        m.AddHint(start[c], g.start)
        for v in able[c]:
            m.AddHint(uses[(v.name, c)], int(v.name == g.uav))
            m.AddHint(lands[(v.name, c)], int(v.name == g.uav and g.lands))
            m.AddHint(first[(v.name, c)], int(v.name == g.uav and g.previous is None))
        for (name, a, b), arc in arcs_of.items():
            if b == c:
                m.AddHint(arc, int(name == g.uav and g.previous == a))
    greedy_end = max(g.start + dur[c] + back[(g.uav, c)] for c, g in plan.items() if g.lands)
    m.AddHint(makespan, greedy_end)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(time_limit)
    solver.parameters.num_workers = max(1, int(workers))
    solver.parameters.random_seed = int(seed)
    begin = time.perf_counter()
    status = solver.Solve(m)
    elapsed = time.perf_counter() - begin
    bound = max(proven, solver.BestObjectiveBound() * RESOLUTION) if pruned == 0 else proven
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        if status == cp_model.INFEASIBLE:
            raise FleetError("the schedule model has no solution (infeasible)")
        # out of time before the first solution: the greedy one, with the bound proven so far
        sorties = _greedy_sorties(plan, problem, dur, out, back)
        value = max(s.home for s in sorties if s.lands)
        return OptimisedSchedule(sorties, value, min(bound, value), "greedy", elapsed,
                                 problem.service_time, [v.name for v in vehicles])
    sorties = []
    for c in dur:
        v = next(v for v in able[c] if solver.Value(uses[(v.name, c)]))
        s = solver.Value(start[c])
        e = s + dur[c]
        prev = [a for a in dur if solver.Value(arcs_of.get((v.name, a, c), 0))]
        nxt = [b for b in dur if solver.Value(arcs_of.get((v.name, c, b), 0))]
        landed = bool(solver.Value(lands[(v.name, c)]))
        from_pad = bool(solver.Value(first[(v.name, c)])) or bool(
            prev and solver.Value(lands[(v.name, prev[0])]))
        takeoff = s - out[(v.name, c)] if from_pad else \
            solver.Value(start[prev[0]]) + dur[prev[0]]
        home = e + back[(v.name, c)] if landed or not nxt else e  # else straight on
        sorties.append(PlannedSortie(c, v.name, takeoff * RESOLUTION, s * RESOLUTION,
                                     e * RESOLUTION, home * RESOLUTION, landed, from_pad))
    sorties.sort(key=lambda p: (p.start, p.uav))
    value = solver.ObjectiveValue() * RESOLUTION
    return OptimisedSchedule(sorties, value, min(bound, value),
                             "optimal" if status == cp_model.OPTIMAL else "feasible", elapsed,
                             problem.service_time, [v.name for v in vehicles])


def _greedy_sorties(plan: Mapping[int, _Greedy], problem: Problem, dur, out, back
                    ) -> list[PlannedSortie]:
    sorties = []
    for c, g in plan.items():
        s, e = g.start, g.start + dur[c]
        if g.previous is None:
            takeoff = s - out[(g.uav, c)]
        else:
            takeoff = plan[g.previous].start + dur[g.previous]
        home = e + back[(g.uav, c)] if g.lands else e
        sorties.append(PlannedSortie(c, g.uav, takeoff * RESOLUTION, s * RESOLUTION,
                                     e * RESOLUTION, home * RESOLUTION, g.lands,
                                     g.previous is None))
    return sorted(sorties, key=lambda p: (p.start, p.uav))


@dataclass
class _Greedy:
    uav: str
    start: int  # model units
    previous: int | None  # the chunk flown just before, straight on; None: from the pad
    lands: bool = False


def greedy(problem: Problem, able: Mapping[int, Sequence[Vehicle]] | None = None
           ) -> dict[int, _Greedy]:
    """A feasible schedule of the model in model units, built chunk by chunk (the solver's
    first solution): among the chunks whose supports are placed, the longest remaining chain
    first; it goes to the UAV that can start printing it soonest, either straight on from its
    last chunk (if load and battery allow) or after landing, a service and a new take-off, and
    no sooner than any conflicting chunk placed before lets it."""
    tasks = {t.chunk_id: t for t in problem.tasks}
    if able is None:
        able = {c: [v for v in problem.vehicles if problem.can_fly(v, t)]
                for c, t in tasks.items()}
    dur = {c: _units(t.print_s) for c, t in tasks.items()}
    out = {k: _units(x) for k, x in problem.out_s.items()}
    back = {k: _units(x) for k, x in problem.back_s.items()}
    service, ap = _units(problem.service_time), _units(problem.approach)
    chain: dict[int, int] = {}
    users: dict[int, list[int]] = {c: [] for c in tasks}
    for c, t in tasks.items():
        for d in t.depends_on:
            if d in users:
                users[d].append(c)

    def tail(c: int) -> int:
        if c not in chain:
            chain[c] = dur[c] + max((tail(u) for u in users[c]), default=0)
        return chain[c]

    near = {c: set() for c in tasks}
    for pair in problem.conflicts:
        a, b = sorted(pair)
        if a in near and b in near:
            near[a].add(b)
            near[b].add(a)
    wide = {c: set() for c in tasks}
    for pair in problem.flight_conflicts:
        a, b = sorted(pair)
        if a in wide and b in wide:
            wide[a].add(b)
            wide[b].add(a)
    lead = {c: max(out[(v.name, c)] for v in able[c]) for c in tasks}
    for (_, _, b), x in problem.transfer_s.items():
        if b in lead and wide[b]:
            lead[b] = max(lead[b], _units(x) + _units(HOVER_MAX))
    trail = {c: max(back[(v.name, c)] for v in able[c]) for c in tasks}
    placed: dict[int, _Greedy] = {}
    # per UAV: last chunk (None: on the pad), pad free at, material and flight since take-off
    state = {v.name: [None, 0, 0.0, 0] for v in problem.vehicles}

    def clear(c: int, s: int) -> int:
        moved = True
        while moved:
            moved = False
            for k in near[c]:
                if k in placed:
                    sk = placed[k].start
                    if s - ap < sk + dur[k] + ap and sk - ap < s + dur[c] + ap:
                        s, moved = sk + dur[k] + 2 * ap, True
            for k in wide[c]:
                if k in placed:
                    sk = placed[k].start
                    if s - lead[c] < sk + dur[k] + trail[k] and \
                            sk - lead[k] < s + dur[c] + trail[c]:
                        s, moved = sk + dur[k] + trail[k] + lead[c], True
        return s

    ties = max(1, _units(10.0))

    def earliest(c: int) -> tuple[int, str | None, int | None]:
        after = max((placed[d].start + dur[d] for d in tasks[c].depends_on if d in placed),
                    default=0)
        best = (0, None, None)
        for v in able[c]:
            last, pad_free, material, air = state[v.name]
            options = []
            if last is None:
                options.append((max(after, pad_free + out[(v.name, c)]), None))
            else:
                e = placed[last].start + dur[last]
                options.append((max(after, e + back[(v.name, last)] + service
                                    + out[(v.name, c)]), None))
                hop = problem.transfer_s.get((v.name, last, c))
                if hop is not None and material + tasks[c].material_m3 <= v.material_m3:
                    options.append((max(after, e + _units(hop)), last))
            for s0, prev in options:
                s = clear(c, s0)
                if prev is not None:
                    e = placed[prev].start + dur[prev]
                    if air + (s - e) + dur[c] + back[(v.name, c)] > _units(v.usable_s) or \
                            s > s0 + _units(HOVER_MAX):
                        continue
                if best[1] is None or s < best[0]:
                    best = (s, v.name, prev)
        return best

    while len(placed) < len(tasks):
        ready = [c for c in tasks if c not in placed
                 and all(d in placed or d not in tasks for d in tasks[c].depends_on)]
        best = None
        for c in ready:
            option = earliest(c)
            # the chunk that can start soonest; among near ties, the longest chain
            key = (option[0] // ties, -tail(c), c)
            if option[1] is not None and (best is None or key < best[0]):
                best = (key, c, option)
        _, c, best = best
        s, name, prev = best
        last = state[name][0]
        if prev is None and last is not None:
            placed[last].lands = True
        placed[c] = _Greedy(name, s, prev)
        st = state[name]
        if prev is None:
            st[2], st[3] = tasks[c].material_m3, out[(name, c)] + dur[c]
        else:
            st[2] += tasks[c].material_m3
            st[3] += s - (placed[prev].start + dur[prev]) + dur[c]
        st[0] = c
        if prev is None and last is None:
            st[1] = 0
    for st in state.values():
        if st[0] is not None:
            placed[st[0]].lands = True
    return placed


def _successors(problem: Problem, name: str, mine: Sequence[int], by_id: Mapping[int, Task],
                k: int, plan: Mapping[int, _Greedy]) -> dict[int, list[int]]:
    """For every chunk of this UAV, the chunks that may follow it: the ``k`` nearest by
    straight-on transit (by way of the pad if there is none), never one it rests on, and the
    one the greedy schedule flies next."""
    out = {}
    after = {g.previous: c for c, g in plan.items() if g.uav == name and g.previous is not None}
    mine_last = {}
    for c, g in sorted(plan.items(), key=lambda i: i[1].start):
        if g.uav == name:
            if name in mine_last:
                after.setdefault(mine_last[name], c)
            mine_last[name] = c
    for a in mine:
        ancestors = _ancestors(by_id, a)
        options = [b for b in mine if b != a and b not in ancestors]

        def cost(b: int, a: int = a) -> float:
            hop = problem.transfer_s.get((name, a, b))
            return hop if hop is not None else (problem.back_s[(name, a)] + problem.service_time
                                                + problem.out_s[(name, b)])

        keep = sorted(options, key=lambda b: (cost(b), b))[:k]
        if a in after and after[a] in options and after[a] not in keep:
            keep.append(after[a])
        out[a] = keep
    return out


def lower_bound(problem: Problem, time_limit: float = BOUND_TIME,
                workers: int = DEFAULT_WORKERS) -> float:
    """A proven lower bound on the makespan (s): a relaxation of the model without UAV
    identities. Every chunk still needs its print, its shortest way in (from a pad or another
    chunk) and its shortest way home after the last; dependencies and conflicts hold; at most
    as many chunks are under way at once as there are UAVs."""
    from ortools.sat.python import cp_model

    tasks = {t.chunk_id: t for t in problem.tasks}
    able = {c: [v for v in problem.vehicles if problem.can_fly(v, t)] for c, t in tasks.items()}
    dur = {c: _units(t.print_s) for c, t in tasks.items()}
    lead = {c: min(_units(problem.out_s[(v.name, c)]) for v in able[c]) for c in tasks}
    for (_, _, b), x in problem.transfer_s.items():
        if b in lead:
            lead[b] = min(lead[b], _units(x))
    tail = {c: min(_units(problem.back_s[(v.name, c)]) for v in able[c]) for c in tasks}
    horizon = sum(dur[c] + lead[c] + tail[c] for c in tasks) + 1
    m = cp_model.CpModel()
    makespan = m.NewIntVar(0, horizon, "makespan")
    start = {c: m.NewIntVar(min(_units(problem.out_s[(v.name, c)]) for v in able[c]), horizon,
                            f"s{c}") for c in tasks}
    ap = _units(problem.approach)
    near = {c: m.NewIntervalVar(start[c] - ap, dur[c] + 2 * ap, start[c] + dur[c] + ap,
                                f"n{c}") for c in tasks}
    for pair in problem.conflicts:
        a, b = sorted(pair)
        if a in tasks and b in tasks:
            m.AddNoOverlap([near[a], near[b]])
    for c, t in tasks.items():
        m.Add(makespan >= start[c] + dur[c] + tail[c])
        for d in t.depends_on:
            if d in tasks:
                m.Add(start[c] >= start[d] + dur[d] + _units(problem.support_gap))
    busy = [m.NewIntervalVar(start[c] - lead[c], lead[c] + dur[c], start[c] + dur[c], f"b{c}")
            for c in tasks]
    m.AddCumulative(busy, [1] * len(busy), len(problem.vehicles))
    m.Add(sum(lead[c] + dur[c] for c in tasks) <= len(problem.vehicles) * makespan)
    m.Minimize(makespan)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(time_limit)
    solver.parameters.num_workers = max(1, int(workers))
    solver.Solve(m)
    return max(0.0, solver.BestObjectiveBound() * RESOLUTION)


def _ancestors(by_id: Mapping[int, Task], c: int) -> set[int]:
    """Every chunk that ``c`` rests on, directly or not."""
    seen: set[int] = set()
    todo = list(by_id[c].depends_on)
    while todo:
        d = todo.pop()
        if d in by_id and d not in seen:
            seen.add(d)
            todo.extend(by_id[d].depends_on)
    return seen


def _flight(m, problem: Problem, able, start, dur, c: int):
    """A fixed-length window round chunk c's print covering the longest way in and out."""
    lead = max(_units(problem.out_s[(v.name, c)]) for v in able[c])
    hops = [_units(x) for (_, _, b), x in problem.transfer_s.items() if b == c]
    lead = max([lead] + [h + _units(HOVER_MAX) for h in hops])
    tail = max(_units(problem.back_s[(v.name, c)]) for v in able[c])
    return m.NewIntervalVar(start[c] - lead, lead + dur[c] + tail, start[c] + dur[c] + tail,
                            f"flight{c}_{len(m.Proto().constraints)}")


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
        t = tasks[s.chunk_id]
        if s.end - s.start < t.print_s - eps:
            problems.append(f"chunk {s.chunk_id} printed faster than its path")
        if s.takeoff < -eps:
            problems.append(f"chunk {s.chunk_id}: {s.uav} takes off before the start")
        for d in t.depends_on:
            if d in by_chunk and s.start < by_chunk[d].end + problem.support_gap - eps:
                problems.append(f"chunk {s.chunk_id} starts before its support {d} is printed")
    for name, v in vehicles.items():
        mine = sorted((s for s in schedule.sorties if s.uav == name), key=lambda s: s.start)
        material, since = 0.0, None
        for i, s in enumerate(mine):
            if i and mine[i - 1].lands and s.takeoff < mine[i - 1].home + problem.service_time \
                    - eps:
                problems.append(f"{name} takes off for chunk {s.chunk_id} before its service "
                                "ends")
            if i and not mine[i - 1].lands and s.start < mine[i - 1].end + problem.transfer_s.get(
                    (name, mine[i - 1].chunk_id, s.chunk_id), math.inf) - eps:
                problems.append(f"{name} reaches chunk {s.chunk_id} too early")
            if s.from_pad:
                material, since = 0.0, s.start - problem.out_s[(name, s.chunk_id)]
            material += tasks[s.chunk_id].material_m3
            if material > v.material_m3 + 1e-9:
                problems.append(f"{name} runs out of material on chunk {s.chunk_id}")
            if s.lands and s.end + problem.back_s[(name, s.chunk_id)] - since > v.usable_s + eps:
                problems.append(f"{name} flies past its battery reserve on chunk {s.chunk_id}")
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
