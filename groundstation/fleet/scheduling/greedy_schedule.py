"""A first schedule for the model, built chunk by chunk (a list scheduler).

CP-SAT starts from it, so the optimised schedule is never worse, and it is the answer when
the solver's time runs out before its first solution. Among the chunks whose supports are
placed, the one that can start soonest goes first (the longest remaining chain among near
ties), to the UAV that can start it soonest: straight on from its last chunk when load,
battery and :data:`.schedule_model.HOVER_MAX` allow, or after landing, a service and a new
take-off; never sooner than a conflicting chunk placed before lets it.

One pass of such a rule can be led astray by a single early choice, so :func:`best_greedy`
runs it several times with other tie windows and randomly perturbed chain lengths (seeded:
the same problem gives the same schedule), keeps the shortest and can polish it with a local
search on the same priorities. CP-SAT seldom improves on this start on the larger plans (not
at all on the pavilion's 90 chunks in 120 s on eight workers), so this is where the
schedule's quality comes from there.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from .schedule_model import HOVER_MAX, RESOLUTION, PlannedSortie, Problem, Vehicle, units


@dataclass
class Placement:
    uav: str
    start: int  # model units
    previous: int | None  # the chunk flown just before, straight on; None: from the pad
    lands: bool = False


@dataclass
class _UavState:
    """A UAV while the greedy schedule grows: last chunk (None: on the pad), pad free at,
    material and flight since take-off (model units, material in m^3)."""

    last: int | None = None
    pad_free: int = 0
    material: float = 0.0
    air: int = 0


TIES_S = 10.0  # s: chunks that can start this close together count as a tie
TRIES = 48  # passes of best_greedy
TIE_WINDOWS = (5.0, 10.0, 20.0, 30.0, 45.0, 60.0)  # s, tried by best_greedy
JITTER = 0.3  # relative perturbation of the chain lengths in best_greedy
POLISH_MOVES = (1, 2, 3, 5, 8)  # chunks whose weight one polish pass changes
POLISH_SCALE = 0.5  # relative change of a weight in one polish pass


def greedy(problem: Problem, able: Mapping[int, Sequence[Vehicle]] | None = None,
           ties_s: float = TIES_S, weights: Mapping[int, float] | None = None
           ) -> dict[int, Placement]:
    """A feasible schedule of the model in model units, built chunk by chunk (the solver's
    first solution): among the chunks whose supports are placed and that can start within
    ``ties_s`` of the soonest, the longest remaining chain (times ``weights``, if given)
    first; it goes to the UAV that can start printing it soonest, either straight on from its
    last chunk (if load and battery allow) or after landing, a service and a new take-off, and
    no sooner than any conflicting chunk placed before lets it."""
    tasks = {t.chunk_id: t for t in problem.tasks}
    if able is None:
        able = {c: [v for v in problem.vehicles if problem.can_fly(v, t)]
                for c, t in tasks.items()}
    dur = {c: units(t.print_s) for c, t in tasks.items()}
    out = {k: units(x) for k, x in problem.out_s.items()}
    back = {k: units(x) for k, x in problem.back_s.items()}
    service, ap = units(problem.service_time), units(problem.approach)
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

    near = _neighbours(problem.conflicts, tasks)
    wide = _neighbours(problem.flight_conflicts, tasks)
    lead = {c: max(out[(v.name, c)] for v in able[c]) for c in tasks}
    for (_, _, b), x in problem.transfer_s.items():
        if b in lead and wide[b]:
            lead[b] = max(lead[b], units(x) + units(HOVER_MAX))
    trail = {c: max(back[(v.name, c)] for v in able[c]) for c in tasks}
    placed: dict[int, Placement] = {}
    state = {v.name: _UavState(pad_free=units(v.ready_s)) for v in problem.vehicles}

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

    ties = max(1, units(ties_s))

    def earliest(c: int) -> tuple[int, str | None, int | None]:
        after = max([placed[d].start + dur[d] for d in tasks[c].depends_on if d in placed]
                    + [units(tasks[c].release_s)])
        best: tuple[int, str | None, int | None] = (0, None, None)
        for v in able[c]:
            st = state[v.name]
            last, pad_free, material, air = st.last, st.pad_free, st.material, st.air
            options: list[tuple[int, int | None]] = []
            if last is None:
                options.append((max(after, pad_free + out[(v.name, c)]), None))
            else:
                e = placed[last].start + dur[last]
                options.append((max(after, e + back[(v.name, last)] + service
                                    + out[(v.name, c)]), None))
                hop = problem.transfer_s.get((v.name, last, c))
                if hop is not None and material + tasks[c].material_m3 <= v.material_m3:
                    options.append((max(after, e + units(hop)), last))
            for s0, prev in options:
                s = clear(c, s0)
                if prev is not None:
                    e = placed[prev].start + dur[prev]
                    if air + (s - e) + dur[c] + back[(v.name, c)] > units(v.usable_s) or \
                            s > s0 + units(HOVER_MAX):
                        continue
                if best[1] is None or s < best[0]:
                    best = (s, v.name, prev)
        return best

    while len(placed) < len(tasks):
        ready = [c for c in tasks if c not in placed
                 and all(d in placed or d not in tasks for d in tasks[c].depends_on)]
        best: tuple[tuple[int, float, int], int, tuple[int, str | None, int | None]] | None = None
        for c in ready:
            option = earliest(c)
            # the chunk that can start soonest; among near ties, the longest chain
            key = (option[0] // ties, -tail(c) * (weights[c] if weights else 1.0), c)
            if option[1] is not None and (best is None or key < best[0]):
                best = (key, c, option)
        assert best is not None, "no ready chunk can be placed"
        _, c, chosen = best
        s, name, prev = chosen
        assert name is not None
        last = state[name].last
        if prev is None and last is not None:
            placed[last].lands = True
        placed[c] = Placement(name, s, prev)
        st = state[name]
        if prev is None:
            st.material, st.air = tasks[c].material_m3, out[(name, c)] + dur[c]
        else:
            st.material += tasks[c].material_m3
            st.air += s - (placed[prev].start + dur[prev]) + dur[c]
        st.last = c
        if prev is None and last is None:
            st.pad_free = 0
    for st in state.values():
        if st.last is not None:
            placed[st.last].lands = True
    return placed


def best_greedy(problem: Problem, able: Mapping[int, Sequence[Vehicle]] | None = None,
                tries: int = TRIES, seed: int = 0, polish: int = 0,
                stop: Callable[[], bool] | None = None) -> dict[int, Placement]:
    """The shortest of up to ``tries`` greedy schedules: the plain rule first, then other tie
    windows, every other pass with each chain length scaled by a random factor within
    :data:`JITTER` (``seed``: repeatable). An unperturbed pass is the same every time, so
    each tie window is tried so only once.

    Then up to ``polish`` passes of a local search from the best pass (:func:`_polish`),
    ended early when ``stop()`` says so (the caller's time budget; without it, or when it
    never fires, the result is repeatable)."""
    dur = {t.chunk_id: units(t.print_s) for t in problem.tasks}
    back = {k: units(x) for k, x in problem.back_s.items()}
    rng = random.Random(seed)
    best = greedy(problem, able)
    best_end = makespan_of(best, dur, back)
    best_rule: tuple[float, dict[int, float] | None] = (TIES_S, None)
    plain = {TIES_S}
    for i in range(1, tries):
        window = TIE_WINDOWS[i % len(TIE_WINDOWS)]
        weights = None
        if i % 2:
            weights = {t.chunk_id: rng.uniform(1 - JITTER, 1 + JITTER) for t in problem.tasks}
        elif window in plain:
            continue
        else:
            plain.add(window)
        plan = greedy(problem, able, window, weights)
        end = makespan_of(plan, dur, back)
        if end < best_end:
            best, best_end, best_rule = plan, end, (window, weights)
    if polish > 0:
        best = _polish(problem, able, best, best_rule, polish, rng, stop)
    return best


def _polish(problem: Problem, able: Mapping[int, Sequence[Vehicle]] | None,
            plan: dict[int, Placement], rule: tuple[float, dict[int, float] | None],
            passes: int, rng: random.Random, stop: Callable[[], bool] | None
            ) -> dict[int, Placement]:
    """A (1+1) local search on the list scheduler's priorities: each pass scales the chain
    weights of a few chunks (:data:`POLISH_MOVES`) by a factor within :data:`POLISH_SCALE`,
    now and then tries another tie window, and keeps the change when the schedule ends no
    later (an equal end is kept too, so the search walks across plateaus). On the pavilion
    with four UAVs the best of the 48 passes ends at 3945 s, 200 passes more at 3920 s; with
    eight, 2887 and 2823 s."""
    dur = {t.chunk_id: units(t.print_s) for t in problem.tasks}
    back = {k: units(x) for k, x in problem.back_s.items()}
    ids = sorted(dur)
    window, given = rule
    weights = dict(given) if given else dict.fromkeys(ids, 1.0)
    end = makespan_of(plan, dur, back)
    for _ in range(passes):
        if stop is not None and stop():
            break
        trial = dict(weights)
        for c in rng.sample(ids, min(len(ids), rng.choice(POLISH_MOVES))):
            trial[c] *= rng.uniform(1 - POLISH_SCALE, 1 + POLISH_SCALE)
        ties = window if rng.random() < 0.8 else rng.choice(TIE_WINDOWS)
        candidate = greedy(problem, able, ties, trial)
        value = makespan_of(candidate, dur, back)
        if value <= end:
            plan, end, weights, window = candidate, value, trial, ties
    return plan


def makespan_of(plan: Mapping[int, Placement], dur: Mapping[int, int],
                back: Mapping[tuple[str, int], int]) -> int:
    """The last landing of a greedy schedule (model units)."""
    return max((g.start + dur[c] + back[(g.uav, c)] for c, g in plan.items() if g.lands),
               default=0)


def greedy_sorties(plan: Mapping[int, Placement], problem: Problem, dur: Mapping[int, int],
                   out: Mapping[tuple[str, int], int], back: Mapping[tuple[str, int], int]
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




def _neighbours(pairs: frozenset[frozenset[int]], tasks: Mapping[int, object]
                ) -> dict[int, set[int]]:
    """Each task's partners in ``pairs`` (pairs naming a chunk outside ``tasks`` are dropped)."""
    near: dict[int, set[int]] = {c: set() for c in tasks}
    for pair in pairs:
        a, b = sorted(pair)
        if a in near and b in near:
            near[a].add(b)
            near[b].add(a)
    return near
