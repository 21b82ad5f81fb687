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

The proven lower bound is the largest of three relaxations of this model that their solvers
close where CP-SAT cannot close the full model (:func:`lower_bound`): one without UAV
identities (:func:`shared_fleet_bound`: at most as many chunks under way at once as there are
UAVs, each holding one for its print and its shortest way in, and the chunks that end a sortie
for the way home and a service too, with at least as many sorties as the material needs,
:func:`sorties_needed`), two without time (:func:`per_uav_bound`: each UAV's own prints,
shortest hops, ways out and home and services fit before the makespan;
:func:`.flow_bound.flow_bound`: the same with every sortie a path, each chunk entered and left
by one hop, a linear programme for HiGHS).

CP-SAT starts from a complete solution built by a greedy list scheduler (:func:`greedy`:
longest dependency chain first, each chunk to the UAV that can start it soonest, straight on
from its last chunk when load and battery allow; the best of several perturbed passes,
:func:`.greedy_schedule.best_greedy`), so the optimised schedule is never worse
than the greedy one, even when the time limit cuts the search short (the polish of that start
and CP-SAT share the time limit). Pure: no clock but the time limit's, no I/O.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from ...errors import FleetError
from .flow_bound import flow_bound
from .greedy_schedule import Placement, best_greedy, greedy, greedy_sorties, makespan_of
from .schedule_model import (
    HOVER_MAX,
    RESOLUTION,
    OptimisedSchedule,
    PlannedSortie,
    Problem,
    Task,
    Vehicle,
    ancestors,
    check,
    cm3,
    critical_chain,
    flyable_hops,
    units,
)

if TYPE_CHECKING:  # ortools is imported where it is used (it is slow to import)
    from ortools.sat.python import cp_model

__all__ = ["OptimisedSchedule", "PlannedSortie", "Problem", "Task", "Vehicle", "check",
           "critical_chain", "flow_bound", "greedy", "lower_bound", "per_uav_bound",
           "shared_fleet_bound", "solve", "sorties_needed"]

SUCCESSORS = 8  # arcs kept per chunk and UAV (nearest next chunks), besides the greedy one
BOUND_TIME = 5.0  # s of solver time for the lower bound
DEFAULT_TIME_LIMIT = 20.0  # s of solver time
DEFAULT_WORKERS = 2  # solver threads (the ground station's machine is shared)
POLISH_PASSES = 200  # local-search passes on the greedy start (greedy_schedule._polish)
POLISH_SHARE = 1 / 3  # of the time limit, at most, for them; CP-SAT has the rest


def solve(problem: Problem, time_limit: float = DEFAULT_TIME_LIMIT, workers: int = DEFAULT_WORKERS,
          seed: int = 0, successors: int = SUCCESSORS, bound_time: float = BOUND_TIME,
          polish: int = POLISH_PASSES) -> OptimisedSchedule:
    """The best schedule found within ``time_limit`` s and its proven lower bound: the greedy
    start, polished by local search (``polish`` passes, pure Python: it holds the GIL) for at
    most a third of the time, then CP-SAT for the rest.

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
    below = ancestors(problem)
    vehicles = list(problem.vehicles)
    able = {t.chunk_id: [v for v in vehicles if problem.can_fly(v, t)] for t in tasks}
    stuck = sorted(c for c, vs in able.items() if not vs)
    if stuck:
        raise FleetError(f"no UAV can print chunk(s) {', '.join(map(str, stuck))} in one sortie "
                         "(material or battery): the optimiser has no partial sorties")
    proven = lower_bound(problem, bound_time, workers) if bound_time > 0 else 0.0
    service = units(problem.service_time)
    dur = {t.chunk_id: units(t.print_s) for t in tasks}
    out = {k: units(x) for k, x in problem.out_s.items()}
    back = {k: units(x) for k, x in problem.back_s.items()}
    horizon = sum(dur[c] + max(out[(v.name, c)] + back[(v.name, c)] for v in able[c]) + service
                  for c in dur) + units(max([v.ready_s for v in vehicles]
                                            + [t.release_s for t in tasks]))
    m = cp_model.CpModel()
    makespan = m.new_int_var(0, horizon, "makespan")
    start = {c: m.new_int_var(0, horizon, f"start{c}") for c in dur}
    approach = units(problem.approach)
    near = {c: m.new_interval_var(start[c] - approach, dur[c] + 2 * approach,
                                start[c] + dur[c] + approach, f"near{c}") for c in dur}
    began, budget = time.perf_counter(), POLISH_SHARE * float(time_limit)
    plan = best_greedy(problem, able, seed=seed, polish=polish,
                       stop=lambda: time.perf_counter() - began > budget)
    polished = time.perf_counter() - began  # the greedy start's share of the time limit
    hover_max = units(HOVER_MAX)
    pruned = 0  # arcs left out of the model (its own bound is proven only without any)
    uses: dict[tuple[str, int], cp_model.IntVar] = {}
    lands: dict[tuple[str, int], cp_model.IntVar] = {}
    first: dict[tuple[str, int], cp_model.IntVar] = {}
    lasts: dict[tuple[str, int], cp_model.IntVar] = {}
    loads: dict[tuple[str, int], cp_model.IntVar] = {}
    airs: dict[tuple[str, int], cp_model.IntVar] = {}
    idle: dict[str, cp_model.IntVar] = {}
    arcs_of: dict[tuple[str, int, int], cp_model.IntVar] = {}
    for v in vehicles:
        mine = [c for c in dur if v in able[c]]
        if not mine:
            continue
        cap, usable = cm3(v.material_m3, up=False), units(v.usable_s)
        index = {c: i + 1 for i, c in enumerate(mine)}
        load = {c: m.new_int_var(0, cap, f"load{c}_{v.name}") for c in mine}
        air = {c: m.new_int_var(0, usable, f"air{c}_{v.name}") for c in mine}
        loads.update({(v.name, c): x for c, x in load.items()})
        airs.update({(v.name, c): x for c, x in air.items()})
        arcs: list[cp_model.ArcT] = []
        unused = idle[v.name] = m.new_bool_var(f"unused_{v.name}")
        arcs.append((0, 0, unused))
        for c in mine:
            x = uses[(v.name, c)] = m.new_bool_var(f"x{c}_{v.name}")
            lands[(v.name, c)] = m.new_bool_var(f"land{c}_{v.name}")
            m.add_implication(lands[(v.name, c)], x)
            arcs.append((index[c], index[c], x.Not()))
            mat = cm3(by_id[c].material_m3)
            # from the pad: the sortie's first chunk
            f = first[(v.name, c)] = m.new_bool_var(f"first{c}_{v.name}")
            arcs.append((0, index[c], f))
            m.add(start[c] >= out[(v.name, c)] + units(v.ready_s)).only_enforce_if(f)
            m.add(load[c] == mat).only_enforce_if(f)
            m.add(air[c] == out[(v.name, c)] + dur[c]).only_enforce_if(f)
            # to the pad at the end: lands, and the makespan covers the way home
            last = lasts[(v.name, c)] = m.new_bool_var(f"last{c}_{v.name}")
            arcs.append((index[c], 0, last))
            m.add_implication(last, lands[(v.name, c)])
            m.add(makespan >= start[c] + dur[c] + back[(v.name, c)]).only_enforce_if(
                lands[(v.name, c)])
            m.add(air[c] + back[(v.name, c)] <= usable).only_enforce_if(lands[(v.name, c)])
        allowed = _successors(problem, v.name, mine, below, successors, plan)
        pruned += sum(len(mine) - 1 - len(below[a] & set(mine)) - len(allowed[a])
                      for a in mine)
        for a in mine:
            for b in allowed[a]:
                arc = arcs_of[(v.name, a, b)] = m.new_bool_var(f"arc{a}_{b}_{v.name}")
                arcs.append((index[a], index[b], arc))
                la = lands[(v.name, a)]
                via_pad = back[(v.name, a)] + service + out[(v.name, b)]
                m.add(start[b] >= start[a] + dur[a] + via_pad).only_enforce_if([arc, la])
                m.add(load[b] == cm3(by_id[b].material_m3)).only_enforce_if([arc, la])
                m.add(air[b] == out[(v.name, b)] + dur[b]).only_enforce_if([arc, la])
                hop = problem.transfer_s.get((v.name, a, b))
                if hop is not None and (
                        cm3(by_id[a].material_m3) + cm3(by_id[b].material_m3) > cap
                        or out[(v.name, a)] + dur[a] + units(hop) + dur[b]
                        + back[(v.name, b)] > usable):
                    hop = None  # the two never fit one sortie
                if hop is None:
                    m.add_implication(arc, la)
                    continue
                m.add(start[b] >= start[a] + dur[a] + units(hop)).only_enforce_if(
                    [arc, la.Not()])
                # no long wait in the air above the next chunk (it would hover in others' way)
                m.add(start[b] <= start[a] + dur[a] + units(hop) + hover_max).only_enforce_if(
                    [arc, la.Not()])
                m.add(load[b] == load[a] + cm3(by_id[b].material_m3)).only_enforce_if(
                    [arc, la.Not()])
                # waiting in the air above the next chunk burns battery too
                m.add(air[b] == air[a] + start[b] - start[a] - dur[a] + dur[b]).only_enforce_if(
                    [arc, la.Not()])
        m.add_circuit(arcs)
    for c in dur:
        m.add_exactly_one(uses[(v.name, c)] for v in able[c])
    gap = units(problem.support_gap)
    for t in tasks:
        if t.release_s > 0:
            m.add(start[t.chunk_id] >= units(t.release_s))
        for dep in t.depends_on:
            if dep in dur:
                m.add(start[t.chunk_id] >= start[dep] + dur[dep] + gap)
    for pair in problem.conflicts:
        a, b = sorted(pair)
        if a in dur and b in dur:
            m.add_no_overlap([near[a], near[b]])
    for pair in problem.flight_conflicts:
        a, b = sorted(pair)
        if a in dur and b in dur:
            m.add_no_overlap([_flight(m, problem, able, start, dur, a),
                            _flight(m, problem, able, start, dur, b)])
    m.minimize(makespan)
    _hint(m, plan, problem, dur, out, by_id, start, uses, lands, first, lasts, loads, airs, idle,
          arcs_of)
    m.add_hint(makespan, makespan_of(plan, dur, back))
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = max(float(time_limit) - polished,
                                                (1 - POLISH_SHARE) * float(time_limit))
    solver.parameters.num_workers = max(1, int(workers))
    solver.parameters.random_seed = int(seed)
    begin = time.perf_counter()
    status = solver.solve(m)
    elapsed = time.perf_counter() - begin
    bound = max(proven, solver.best_objective_bound * RESOLUTION) if pruned == 0 else proven
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        if status == cp_model.INFEASIBLE:
            raise FleetError("the schedule model has no solution (infeasible)")
        # out of time before the first solution: the greedy one, with the bound proven so far
        sorties = greedy_sorties(plan, problem, dur, out, back)
        value = max(s.home for s in sorties if s.lands)
        return OptimisedSchedule(sorties, value, min(bound, value), "greedy", elapsed,
                                 problem.service_time, [v.name for v in vehicles])
    sorties = []
    for c in dur:
        v = next(v for v in able[c] if solver.value(uses[(v.name, c)]))
        s = solver.value(start[c])
        e = s + dur[c]
        prev = [a for a in dur if solver.value(arcs_of.get((v.name, a, c), 0))]
        nxt = [b for b in dur if solver.value(arcs_of.get((v.name, c, b), 0))]
        landed = bool(solver.value(lands[(v.name, c)]))
        from_pad = bool(solver.value(first[(v.name, c)])) or bool(
            prev and solver.value(lands[(v.name, prev[0])]))
        takeoff = s - out[(v.name, c)] if from_pad else \
            solver.value(start[prev[0]]) + dur[prev[0]]
        home = e + back[(v.name, c)] if landed or not nxt else e  # else straight on
        sorties.append(PlannedSortie(c, v.name, takeoff * RESOLUTION, s * RESOLUTION,
                                     e * RESOLUTION, home * RESOLUTION, landed, from_pad))
    sorties.sort(key=lambda p: (p.start, p.uav))
    value = solver.objective_value * RESOLUTION
    return OptimisedSchedule(sorties, value, min(bound, value),
                             "optimal" if status == cp_model.OPTIMAL else "feasible", elapsed,
                             problem.service_time, [v.name for v in vehicles])


def _hint(m: cp_model.CpModel, plan: Mapping[int, Placement], problem: Problem,
          dur: Mapping[int, int], out: Mapping[tuple[str, int], int], by_id: Mapping[int, Task],
          start: Mapping[int, cp_model.IntVar], uses: Mapping[tuple[str, int], cp_model.IntVar],
          lands: Mapping[tuple[str, int], cp_model.IntVar],
          first: Mapping[tuple[str, int], cp_model.IntVar],
          lasts: Mapping[tuple[str, int], cp_model.IntVar],
          loads: Mapping[tuple[str, int], cp_model.IntVar],
          airs: Mapping[tuple[str, int], cp_model.IntVar], idle: Mapping[str, cp_model.IntVar],
          arcs_of: Mapping[tuple[str, int, int], cp_model.IntVar]) -> None:
    """The greedy schedule as a complete hint, every variable of the circuits included, so
    that CP-SAT takes it as its first solution and improves on it: ``first`` and ``last`` are
    the ends of a UAV's whole circuit, an arc joins each two chunks it flies one after the
    other (by way of the pad or not), load and flight time run along each sortie."""
    seq: dict[str, list[int]] = {v.name: [] for v in problem.vehicles}
    for c, g in sorted(plan.items(), key=lambda i: i[1].start):
        seq[g.uav].append(c)
    for key, x in uses.items():
        on = plan[key[1]].uav == key[0]
        m.add_hint(x, int(on))
        if not on:  # free for a UAV that does not fly the chunk: zero
            m.add_hint(loads[key], 0)
            m.add_hint(airs[key], 0)
        m.add_hint(lands[key], int(on and plan[key[1]].lands))
        m.add_hint(first[key], int(on and seq[key[0]][0] == key[1]))
        m.add_hint(lasts[key], int(on and seq[key[0]][-1] == key[1]))
    following = {(name, a): b for name, mine in seq.items() for a, b in zip(mine, mine[1:])}
    for (name, a, b), arc in arcs_of.items():
        m.add_hint(arc, int(following.get((name, a)) == b))
    for name, mine in seq.items():
        if name in idle:
            m.add_hint(idle[name], int(not mine))
        load = air = 0
        for i, c in enumerate(mine):
            g = plan[c]
            if i == 0 or plan[mine[i - 1]].lands:
                load, air = cm3(by_id[c].material_m3), out[(name, c)] + dur[c]
            else:
                p = mine[i - 1]
                load += cm3(by_id[c].material_m3)
                air += g.start - plan[p].start - dur[p] + dur[c]
            m.add_hint(loads[(name, c)], load)
            m.add_hint(airs[(name, c)], air)
            m.add_hint(start[c], g.start)


def _successors(problem: Problem, name: str, mine: Sequence[int],
                below: Mapping[int, set[int]], k: int, plan: Mapping[int, Placement]
                ) -> dict[int, list[int]]:
    """For every chunk of this UAV, the chunks that may follow it: the ``k`` nearest by
    straight-on transit (by way of the pad if there is none), never one it rests on, and the
    one the greedy schedule flies next."""
    out: dict[int, list[int]] = {}
    after = {g.previous: c for c, g in plan.items() if g.uav == name and g.previous is not None}
    mine_last: dict[str, int] = {}
    for c, g in sorted(plan.items(), key=lambda i: i[1].start):
        if g.uav == name:
            if name in mine_last:
                after.setdefault(mine_last[name], c)
            mine_last[name] = c
    for a in mine:
        options = [b for b in mine if b != a and b not in below[a]]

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
    """A proven lower bound on the makespan (s): the largest of three relaxations of the
    model that their solvers close, or nearly, where CP-SAT cannot close the full model.
    :func:`shared_fleet_bound` keeps time (dependencies, separation, at most as many chunks
    under way as UAVs) but not who flies what; :func:`per_uav_bound` keeps who flies what
    (each UAV's own pad, altitude and hops) but not when, and
    :func:`.flow_bound.flow_bound` the same with each sortie a path of hops (HiGHS). Of
    ``time_limit``, 30 % goes to each of the first two and 40 % to the last."""
    t = float(time_limit)
    return max(shared_fleet_bound(problem, 0.3 * t, workers),
               per_uav_bound(problem, 0.3 * t, workers),
               flow_bound(problem, 0.4 * t))


def shared_fleet_bound(problem: Problem, time_limit: float = BOUND_TIME,
                       workers: int = DEFAULT_WORKERS) -> float:
    """A lower bound on the makespan (s) from a relaxation of the model without UAV
    identities.

    Every chunk keeps its print, dependencies and conflicts, and occupies one of the fleet's
    UAVs (at most as many chunks under way at once as there are UAVs) from the end of its
    way in to the end of its print. The way in is the shortest straight-on hop from another
    chunk or, when the chunk opens a sortie (``first``), the shortest way from a pad; a chunk
    that closes one (``lands``) also holds its UAV for the shortest way home and a service.
    Every sortie has one first and one last chunk, and the fleet flies at least
    :func:`sorties_needed` sorties to carry the material. One UAV's chunks in the full model
    never overlap in these windows, so any schedule of the model is one of this relaxation:
    its optimum is no later than the model's."""
    from ortools.sat.python import cp_model

    tasks = {t.chunk_id: t for t in problem.tasks}
    able = {c: [v for v in problem.vehicles if problem.can_fly(v, t)] for c, t in tasks.items()}
    dur = {c: units(t.print_s) for c, t in tasks.items()}
    out = {c: min(units(problem.out_s[(v.name, c)]) for v in able[c]) for c in tasks}
    hop = dict(out)
    for (_, a, b), x in problem.transfer_s.items():
        if a in tasks and b in tasks:
            hop[b] = min(hop[b], units(x))
    tail = {c: min(units(problem.back_s[(v.name, c)]) for v in able[c]) for c in tasks}
    service = units(problem.service_time)
    loads = [cm3(v.material_m3, up=False) for v in problem.vehicles]
    sorties = sorties_needed([cm3(t.material_m3) for t in tasks.values()], max(loads, default=0))
    earliest = {c: max(units(tasks[c].release_s),
                       min(units(problem.out_s[(v.name, c)]) + units(v.ready_s) for v in able[c]))
                for c in tasks}
    horizon = (sum(dur[c] + out[c] + tail[c] + service for c in tasks)
               + max(earliest.values(), default=0) + 1)
    m = cp_model.CpModel()
    makespan = m.new_int_var(0, horizon, "makespan")
    start = {c: m.new_int_var(earliest[c], horizon, f"s{c}") for c in tasks}
    ap = units(problem.approach)
    near = {c: m.new_interval_var(start[c] - ap, dur[c] + 2 * ap, start[c] + dur[c] + ap,
                                f"n{c}") for c in tasks}
    for pair in problem.conflicts:
        a, b = sorted(pair)
        if a in tasks and b in tasks:
            m.add_no_overlap([near[a], near[b]])
    first = {c: m.new_bool_var(f"first{c}") for c in tasks}
    lands = {c: m.new_bool_var(f"lands{c}") for c in tasks}
    busy, sizes = [], []
    for c, t in tasks.items():
        m.add(makespan >= start[c] + dur[c] + tail[c])
        for d in t.depends_on:
            if d in tasks:
                m.add(start[c] >= start[d] + dur[d] + units(problem.support_gap))
        lead = hop[c] + (out[c] - hop[c]) * first[c]
        size = m.new_int_var(hop[c] + dur[c], out[c] + dur[c] + tail[c] + service, f"z{c}")
        m.add(size == lead + dur[c] + (tail[c] + service) * lands[c])
        begin = m.new_int_var(earliest[c] - out[c], horizon, f"a{c}")
        m.add(begin == start[c] - lead)
        end = m.new_int_var(0, horizon + tail[c] + service, f"e{c}")
        busy.append(m.new_interval_var(begin, size, end, f"b{c}"))
        sizes.append(size)
    m.add(sum(first.values()) == sum(lands.values()))
    m.add(sum(lands.values()) >= sorties)
    m.add_cumulative(busy, [1] * len(busy), len(problem.vehicles))
    # the same, summed: every UAV's windows lie between 0 and a service after the makespan
    m.add(sum(sizes) <= len(problem.vehicles) * (makespan + service))
    return _proven_minimum(m, makespan, time_limit, workers)


def per_uav_bound(problem: Problem, time_limit: float = BOUND_TIME,
                  workers: int = DEFAULT_WORKERS) -> float:
    """A lower bound on the makespan (s) from each UAV's work, without time: every chunk goes
    to one UAV that can carry it, and each UAV's chunks, sorties and services fit between its
    ``ready_s`` and the makespan.

    A chunk costs its UAV its print and its way in (that UAV's shortest hop from any chunk it
    can follow in one sortie, :func:`.schedule_model.flyable_hops`, or from its pad); each of
    the UAV's ``k`` sorties has one first chunk, which comes from the pad instead (its way
    out, less the hop already counted), and one last chunk, which pays the way home and a
    service (the last service ends after the makespan, hence ``+ service`` on the right). The
    ``k`` sorties carry the UAV's material within its load and its flight time within its
    usable time. On a fleet whose pads lie round the structure this binds where the shared
    relaxation does not, as it lets every chunk come from its nearest pad at the lowest
    transit altitude (on the pavilion with four UAVs: 3558 s against 3318 s; 3538 s when
    hops back down to a support counted too)."""
    from ortools.sat.python import cp_model

    tasks = {t.chunk_id: t for t in problem.tasks}
    below = ancestors(problem)
    dur = {c: units(t.print_s) for c, t in tasks.items()}
    service = units(problem.service_time)
    horizon = (sum(dur.values()) + max(units(v.ready_s) for v in problem.vehicles)
               + sum(units(max(problem.out_s[(v.name, c)] + problem.back_s[(v.name, c)]
                               for v in problem.vehicles)) + service for c in tasks))
    m = cp_model.CpModel()
    makespan = m.new_int_var(0, horizon, "makespan")
    flies: dict[int, list[cp_model.IntVar]] = {c: [] for c in tasks}
    for v in problem.vehicles:
        mine = [c for c, t in tasks.items() if problem.can_fly(v, t)]
        if not mine:
            continue
        out = {c: units(problem.out_s[(v.name, c)]) for c in mine}
        hop = dict(out)
        enters: set[int] = set()  # chunks this UAV can reach straight on from another
        leaves: set[int] = set()  # and leave straight on for another
        for (a, b), x in flyable_hops(problem, v, below).items():
            hop[b] = min(hop[b], x)
            enters.add(b)
            leaves.add(a)
        back = {c: units(problem.back_s[(v.name, c)]) for c in mine}
        y = {c: m.new_bool_var(f"y{c}_{v.name}") for c in mine}
        first = {c: m.new_bool_var(f"f{c}_{v.name}") for c in mine}
        last = {c: m.new_bool_var(f"l{c}_{v.name}") for c in mine}
        for c in mine:
            m.add_implication(first[c], y[c])
            m.add_implication(last[c], y[c])
            if c not in enters:  # no way in but from the pad: it opens a sortie
                m.add(first[c] == y[c])
            if c not in leaves:  # no way on but home: it closes one
                m.add(last[c] == y[c])
            flies[c].append(y[c])
        k = m.new_int_var(0, len(mine), f"k_{v.name}")
        m.add(sum(first.values()) == k)
        m.add(sum(last.values()) == k)
        for c in mine:
            m.add(k >= 1).only_enforce_if(y[c])
        m.add(sum(y[c] * cm3(tasks[c].material_m3) for c in mine)
              <= k * cm3(v.material_m3, up=False))
        flight = sum(y[c] * (dur[c] + hop[c]) + first[c] * (out[c] - hop[c])
                     + last[c] * back[c] for c in mine)
        m.add(flight <= k * units(v.usable_s))
        m.add(flight + k * service <= makespan + service - units(v.ready_s))
    for ys in flies.values():
        m.add_exactly_one(ys)
    return _proven_minimum(m, makespan, time_limit, workers)


def _proven_minimum(m: cp_model.CpModel, makespan: cp_model.IntVar, time_limit: float,
                    workers: int) -> float:
    """The best bound CP-SAT proves on a relaxation's makespan within ``time_limit`` (s):
    a bound, not a solution, so a search cut short still gives a valid one."""
    from ortools.sat.python import cp_model

    m.minimize(makespan)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(time_limit)
    solver.parameters.num_workers = max(1, int(workers))
    solver.solve(m)
    return max(0.0, solver.best_objective_bound * RESOLUTION)


def sorties_needed(materials: Sequence[int], capacity: int) -> int:
    """The fewest sorties that can carry these chunks, each within ``capacity`` (integers, the
    model's cm^3): Martello and Toth's L2 bound for bin packing. For every threshold ``k`` up
    to half the capacity, the chunks above ``capacity - k`` go alone, those above half share
    no sortie with each other, and those from ``k`` to half fill what the latter leave."""
    if not materials:
        return 0
    if capacity <= 0:
        return len(materials)
    best = -(-sum(materials) // capacity)
    half = capacity / 2
    for k in sorted({x for x in materials if x <= half} | {0}):
        alone = [x for x in materials if x > capacity - k]
        big = [x for x in materials if half < x <= capacity - k]
        small = sum(x for x in materials if k <= x <= half)
        room = len(big) * capacity - sum(big)
        best = max(best, len(alone) + len(big) + max(0, -(-(small - room) // capacity)))
    return best


def _flight(m: cp_model.CpModel, problem: Problem, able: Mapping[int, Sequence[Vehicle]],
            start: Mapping[int, cp_model.IntVar], dur: Mapping[int, int], c: int
            ) -> cp_model.IntervalVar:
    """A fixed-length window round chunk c's print covering the longest way in and out."""
    lead = max(units(problem.out_s[(v.name, c)]) for v in able[c])
    hops = [units(x) for (_, _, b), x in problem.transfer_s.items() if b == c]
    lead = max([lead] + [h + units(HOVER_MAX) for h in hops])
    tail = max(units(problem.back_s[(v.name, c)]) for v in able[c])
    return m.new_interval_var(start[c] - lead, lead + dur[c] + tail, start[c] + dur[c] + tail,
                            f"flight{c}_{len(m.proto.constraints)}")


