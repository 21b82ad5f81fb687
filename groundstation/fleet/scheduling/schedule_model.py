"""The schedule model's data: chunks, UAVs, transit times, conflicts, and a solution.

Shared by the solver (:mod:`.optimiser`) and its first solution (:mod:`.greedy_schedule`);
:func:`check` tells, without any solver, every rule of the model a schedule breaks. Times are
in s; the solver counts them in :data:`RESOLUTION` steps, rounded up.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

RESOLUTION = 0.1  # s: one model time unit
HOVER_MAX = 10.0  # s a UAV flying straight on may wait above its next chunk


@dataclass(frozen=True)
class Task:
    """One chunk as the optimiser sees it."""

    chunk_id: int
    print_s: float  # duration of its print path, approach and layer changes included
    material_m3: float
    depends_on: tuple[int, ...] = ()
    release_s: float = 0.0  # earliest print start (a re-plan: supports still being printed)


@dataclass(frozen=True)
class Vehicle:
    """One UAV: its load and the flight time one sortie may last (above the reserve)."""

    name: str
    material_m3: float
    usable_s: float
    ready_s: float = 0.0  # earliest take-off from its pad (a re-plan: still flying, serviced)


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

    def landings(self) -> frozenset[int]:
        """The chunks after which their UAV lands (and is serviced before it flies again)."""
        return frozenset(s.chunk_id for s in self.sorties if s.lands)

    def sequences(self) -> dict[str, list[int]]:
        """UAV -> the chunks it prints, in order (the plan of record)."""
        out: dict[str, list[int]] = {name: [] for name in self.uavs}
        for s in sorted(self.sorties, key=lambda s: s.start):
            out.setdefault(s.uav, []).append(s.chunk_id)
        return out

    def services(self) -> list[tuple[str, float, float]]:
        """(uav, start, end) of the services between two sorties of one UAV."""
        out: list[tuple[str, float, float]] = []
        for name in self.uavs:
            mine = sorted((s for s in self.sorties if s.uav == name), key=lambda s: s.start)
            out.extend((name, a.home, a.home + self.service_time) for a in mine[:-1] if a.lands)
        return out

    def figures(self) -> dict[str, float | int | str]:
        return {"makespan_s": round(self.makespan, 1), "lower_bound_s": round(self.lower_bound, 1),
                "gap": round(self.gap, 4), "status": self.status,
                "solve_s": round(self.solve_s, 2), "sorties": len(self.sorties),
                "landings": sum(s.lands for s in self.sorties), "rounds": self.rounds}


def units(seconds: float) -> int:
    return int(math.ceil(seconds / RESOLUTION - 1e-9))


MATERIAL_UNIT = 1e-6  # m^3: material in the model is counted in cm^3


def cm3(volume: float, up: bool = True) -> int:
    x = volume / MATERIAL_UNIT
    return int(math.ceil(x - 1e-6)) if up else int(math.floor(x + 1e-6))


def flyable_hops(problem: Problem, vehicle: Vehicle,
                 below: Mapping[int, set[int]] | None = None) -> dict[tuple[int, int], int]:
    """(a, b) -> the hop from chunk a straight on to chunk b (model units) for the hops that a
    schedule of the model can fly on this UAV: both chunks its to carry, b not one that a rests
    on (it is printed before a), and the two within one load and one battery. What the
    relaxations of :mod:`.optimiser` and :mod:`.flow_bound` may count as a way in. ``below``
    (:func:`ancestors`) is computed here when not given."""
    tasks = {t.chunk_id: t for t in problem.tasks}
    mine = {c for c, t in tasks.items() if problem.can_fly(vehicle, t)}
    if below is None:
        below = ancestors(problem)
    usable = units(vehicle.usable_s)
    out: dict[tuple[int, int], int] = {}
    for (name, a, b), x in problem.transfer_s.items():
        if name != vehicle.name or a not in mine or b not in mine or b in below[a]:
            continue
        hop = units(x)
        if tasks[a].material_m3 + tasks[b].material_m3 > vehicle.material_m3 + 1e-12 or (
                units(problem.out_s[(name, a)]) + units(tasks[a].print_s) + hop
                + units(tasks[b].print_s) + units(problem.back_s[(name, b)]) > usable):
            continue  # the two never fit one sortie
        out[(a, b)] = hop
    return out


def ancestors(problem: Problem) -> dict[int, set[int]]:
    """Every chunk each chunk rests on, directly or not."""
    depends = {t.chunk_id: tuple(t.depends_on) for t in problem.tasks}
    out: dict[int, set[int]] = {}
    for c in depends:
        seen: set[int] = set()
        todo = [d for d in depends[c] if d in depends]
        while todo:
            d = todo.pop()
            if d not in seen:
                seen.add(d)
                todo.extend(x for x in depends[d] if x in depends)
        out[c] = seen
    return out


def critical_chain(problem: Problem) -> float:
    """Longest chain of prints along the dependency graph, with the shortest transits at its
    ends (s): a bound no fleet can beat however many UAVs it has."""
    tasks = {t.chunk_id: t for t in problem.tasks}
    names = [v.name for v in problem.vehicles]
    free = {v.name: v.ready_s for v in problem.vehicles}
    finish: dict[int, float] = {}

    def earliest_end(cid: int) -> float:
        if cid not in finish:
            t = tasks[cid]
            first = max(t.release_s, min(problem.out_s[(n, cid)] + free[n] for n in names))
            ready = max((earliest_end(d) + problem.support_gap for d in t.depends_on
                         if d in tasks), default=first)
            finish[cid] = max(ready, first) + t.print_s
        return finish[cid]

    return max(earliest_end(c) + min(problem.back_s[(n, c)] for n in names) for c in tasks)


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
        if s.start < t.release_s - eps:
            problems.append(f"chunk {s.chunk_id} starts before its release")
        if s.from_pad and s.takeoff < vehicles[s.uav].ready_s - eps:
            problems.append(f"chunk {s.chunk_id}: {s.uav} takes off before it is ready")
        for d in t.depends_on:
            if d in by_chunk and s.start < by_chunk[d].end + problem.support_gap - eps:
                problems.append(f"chunk {s.chunk_id} starts before its support {d} is printed")
    for name, v in vehicles.items():
        mine = sorted((s for s in schedule.sorties if s.uav == name), key=lambda s: s.start)
        material, since = 0.0, None  # since: takeoff of the sortie's first chunk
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
            if s.lands:
                assert since is not None, f"{name}'s first sortie does not leave the pad"
                if s.end + problem.back_s[(name, s.chunk_id)] - since > v.usable_s + eps:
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


