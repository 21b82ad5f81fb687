"""The schedule optimiser (CP-SAT) on small dependency graphs whose optimum is known by hand."""

from __future__ import annotations

import pytest

from groundstation.errors import FleetError
from groundstation.fleet.scheduling.greedy_schedule import best_greedy, makespan_of
from groundstation.fleet.scheduling.optimiser import (
    PlannedSortie,
    Problem,
    Task,
    Vehicle,
    check,
    critical_chain,
    flow_bound,
    greedy,
    lower_bound,
    per_uav_bound,
    shared_fleet_bound,
    solve,
    sorties_needed,
)


def _problem(tasks, vehicles, transit=5.0, **kw) -> Problem:
    out = {(v.name, t.chunk_id): transit for v in vehicles for t in tasks}
    return Problem(tuple(tasks), tuple(vehicles), out, dict(out), **kw)


def _uavs(n: int, load: float = 1.0, usable: float = 1e4) -> list[Vehicle]:
    return [Vehicle(f"u{i}", load, usable) for i in range(n)]


def test_diamond_graph_reaches_its_known_optimum():
    # 0 (100 s) carries 1 (50 s) and 2 (80 s), which carry 3 (40 s); two UAVs, transit 5 s each
    # way, no service: the chain 0 -> 2 -> 3 is 220 s of printing, so the optimum is
    # 5 + 220 + 5 = 230 s, with 1 printed beside 2 by the other UAV.
    tasks = [Task(0, 100, 0.1), Task(1, 50, 0.1, (0,)), Task(2, 80, 0.1, (0,)),
             Task(3, 40, 0.1, (1, 2))]
    p = _problem(tasks, _uavs(2), service_time=0.0)
    s = solve(p, time_limit=10)
    assert s.makespan == pytest.approx(230.0)
    assert s.lower_bound == pytest.approx(230.0)
    assert s.status == "optimal"
    assert check(s, p) == []
    assert critical_chain(p) == pytest.approx(230.0)
    by = {x.chunk_id: x for x in s.sorties}
    assert by[1].uav != by[2].uav  # they print side by side


def test_separation_conflict_forces_the_two_walls_apart_in_time():
    # two independent chunks of 100 s on two UAVs: 110 s together, but their working volumes
    # meet, so one must wait for the other: 5 + 100 + 100 + 5 = 210 s
    tasks = [Task(0, 100, 0.1), Task(1, 100, 0.1)]
    free = solve(_problem(tasks, _uavs(2), service_time=0.0), time_limit=10)
    assert free.makespan == pytest.approx(110.0)
    p = _problem(tasks, _uavs(2), service_time=0.0, conflicts=frozenset({frozenset((0, 1))}))
    s = solve(p, time_limit=10)
    assert s.makespan == pytest.approx(210.0)
    a, b = sorted(s.sorties, key=lambda x: x.start)
    assert b.start >= a.end - 1e-9
    assert check(s, p) == []


def test_service_on_the_pad_and_material_per_sortie():
    # one UAV, two chunks: fly, land, 30 s service, fly again: 2 x (5 + 60 + 5) + 30 = 170 s;
    # a chunk heavier than the small UAV's load must go to the large one
    tasks = [Task(0, 60, 0.05), Task(1, 60, 0.05)]
    p = _problem(tasks, _uavs(1), service_time=30.0)
    s = solve(p, time_limit=10)
    assert s.makespan == pytest.approx(170.0)
    assert s.services() == [("u0", pytest.approx(70.0), pytest.approx(100.0))]
    heavy = [Task(0, 60, 0.06), Task(1, 60, 0.01)]
    fleet = [Vehicle("small", 0.05, 1e4), Vehicle("large", 0.06, 1e4)]
    s = solve(_problem(heavy, fleet, service_time=30.0), time_limit=10)
    assert s.assignment()[0] == "large"


def test_battery_per_sortie_and_chunks_nobody_can_fly():
    # the short-endurance UAV cannot fly the long chunk (5 + 200 + 5 > 150 s usable)
    tasks = [Task(0, 200, 0.01), Task(1, 20, 0.01)]
    fleet = [Vehicle("short", 1.0, 150.0), Vehicle("long", 1.0, 1e4)]
    s = solve(_problem(tasks, fleet, service_time=0.0), time_limit=10)
    assert s.assignment()[0] == "long"
    with pytest.raises(FleetError, match="no UAV can print chunk"):
        solve(_problem([Task(0, 200, 2.0)], fleet), time_limit=5)


def test_lower_bound_never_above_the_schedule_on_a_larger_graph():
    # a ring of 12 chunks in two layers, each top chunk resting on two bottom ones, neighbours
    # in conflict; four UAVs
    tasks = [Task(i, 40 + 7 * (i % 3), 0.05) for i in range(6)]
    tasks += [Task(6 + i, 30 + 5 * (i % 2), 0.05, (i, (i + 1) % 6)) for i in range(6)]
    conflicts = frozenset(frozenset((i, (i + 1) % 6)) for i in range(6)) | frozenset(
        frozenset((6 + i, 6 + (i + 1) % 6)) for i in range(6))
    p = _problem(tasks, _uavs(4, load=0.06), service_time=30.0, conflicts=conflicts,
                 approach=2.0)
    s = solve(p, time_limit=5)
    assert s.lower_bound <= s.makespan + 1e-9
    assert s.lower_bound >= critical_chain(p) - 0.1 * len(tasks)
    assert check(s, p) == []


def test_check_catches_a_broken_schedule():
    tasks = [Task(0, 100, 0.1), Task(1, 50, 0.1, (0,))]
    p = _problem(tasks, _uavs(2), service_time=0.0, conflicts=frozenset({frozenset((0, 1))}))
    s = solve(p, time_limit=5)
    early = [PlannedSortie(1, "u1", 0.0, 5.0, 55.0, 60.0), *[x for x in s.sorties
                                                             if x.chunk_id == 0]]
    bad = type(s)(early, s.makespan, s.lower_bound, s.status, 0.0, 0.0, ["u0", "u1"])
    problems = check(bad, p)
    assert any("before its support" in m for m in problems)
    assert any("print together" in m for m in problems)


def test_straight_on_between_chunks_when_load_and_battery_allow():
    # one UAV, two chunks of 60 s, 2 s from one to the other: straight on is
    # 5 + 60 + 2 + 60 + 5 = 132 s; with a load for one chunk only it must land in between:
    # 2 x (5 + 60 + 5) + 30 = 170 s
    tasks = [Task(0, 60, 0.02), Task(1, 60, 0.02)]
    hops = {("u0", 0, 1): 2.0, ("u0", 1, 0): 2.0}
    big = _problem(tasks, _uavs(1, load=0.05), service_time=30.0, transfer_s=hops)
    s = solve(big, time_limit=10)
    assert s.makespan == pytest.approx(132.0)
    assert [x.lands for x in s.sorties] == [False, True]
    assert check(s, big) == []
    small = _problem(tasks, _uavs(1, load=0.03), service_time=30.0, transfer_s=hops)
    s = solve(small, time_limit=10)
    assert s.makespan == pytest.approx(170.0)
    assert check(s, small) == []
    # the battery too: 120 s usable cannot hold both prints in one flight (132 s)
    tired = _problem(tasks, _uavs(1, load=0.05, usable=120.0), service_time=30.0,
                     transfer_s=hops)
    assert solve(tired, time_limit=10).makespan == pytest.approx(170.0)


def _ring(n: int, step_s: float = 0.0) -> tuple[list[Task], Problem]:
    """A ring of ``n`` chunks, neighbours in conflict, with ``n`` on top each resting on two
    below; three UAVs flying straight on (3 s) where load and battery allow."""
    tasks = [Task(i, 40 + 7 * (i % 3), 0.02) for i in range(n)]
    tasks += [Task(n + i, 30 + step_s * (i % 2), 0.02, (i, (i + 1) % n)) for i in range(n)]
    conflicts = frozenset(frozenset((i, (i + 1) % n)) for i in range(n))
    fleet = _uavs(3, load=0.05, usable=400.0)
    hops = {(v.name, a.chunk_id, b.chunk_id): 3.0 for v in fleet for a in tasks for b in tasks
            if a is not b}
    return tasks, _problem(tasks, fleet, service_time=30.0, conflicts=conflicts, approach=2.0,
                           transfer_s=hops)


def test_greedy_first_solution_keeps_the_rules():
    tasks, p = _ring(6)
    plan = greedy(p)
    assert set(plan) == {t.chunk_id for t in tasks}
    s = solve(p, time_limit=5)
    assert check(s, p) == []
    greedy_end = max(g.start + 10 * t.print_s + 50 for t in tasks
                     for c, g in plan.items() if c == t.chunk_id and g.lands) * 0.1
    assert s.makespan <= greedy_end + 1e-6  # the solver starts from the greedy schedule
    assert s.lower_bound <= s.makespan


def test_sorties_needed_is_a_bin_packing_bound():
    assert sorties_needed([], 10) == 0
    assert sorties_needed([4, 4, 4], 10) == 2  # 12 over a load of 10
    # four chunks over half the load never share a sortie, though their total fits three
    assert sorties_needed([6, 6, 6, 6], 10) == 4
    # two over half, and the two halves fill neither's rest: 6 | 6 | 5 5
    assert sorties_needed([6, 6, 5, 5], 10) == 3
    assert sorties_needed([9, 1, 1], 10) == 2


def test_lower_bound_counts_the_way_home_and_the_service_of_every_sortie():
    # one UAV, three chunks of 0.6 m^3 on a load of 1 m^3: three sorties, whatever the 2 s
    # hops between the chunks offer; 3 x (5 + 100 + 5) + 2 x 20 s of service = 370 s
    tasks = [Task(i, 100, 0.6) for i in range(3)]
    hops = {("u0", a, b): 2.0 for a in range(3) for b in range(3) if a != b}
    p = _problem(tasks, _uavs(1), service_time=20.0, transfer_s=hops)
    assert lower_bound(p, time_limit=5) == pytest.approx(370.0)
    s = solve(p, time_limit=10)
    assert s.makespan == pytest.approx(370.0)
    # with a load for all three, straight on is the optimum and the bound still holds it
    light = _problem([Task(i, 100, 0.3) for i in range(3)], _uavs(1), service_time=20.0,
                     transfer_s=hops)
    assert lower_bound(light, time_limit=5) == pytest.approx(5 + 300 + 2 + 2 + 5)
    assert solve(light, time_limit=10).makespan == pytest.approx(314.0)


def test_best_greedy_is_repeatable_and_never_longer_than_one_pass():
    tasks, p = _ring(8, step_s=4.0)
    dur = {t.chunk_id: round(10 * t.print_s) for t in tasks}
    back = {k: round(10 * x) for k, x in p.back_s.items()}
    best = best_greedy(p, seed=3)
    assert best == best_greedy(p, seed=3)
    assert makespan_of(best, dur, back) <= makespan_of(greedy(p), dur, back)
    s = solve(p, time_limit=5)
    assert check(s, p) == []


def test_polishing_the_greedy_start_never_lengthens_it_and_stops_when_told():
    tasks, p = _ring(8, step_s=4.0)
    dur = {t.chunk_id: round(10 * t.print_s) for t in tasks}
    back = {k: round(10 * x) for k, x in p.back_s.items()}
    plain = best_greedy(p, seed=3)
    polished = best_greedy(p, seed=3, polish=40)
    assert polished == best_greedy(p, seed=3, polish=40)  # no stop: repeatable
    assert makespan_of(polished, dur, back) <= makespan_of(plain, dur, back)
    calls = []
    stopped = best_greedy(p, seed=3, polish=40, stop=lambda: calls.append(1) or True)
    assert stopped == plain and calls == [1]  # asked once, before its first pass


def test_per_uav_bound_counts_each_uavs_own_way_out():
    # two chunks of 100 s; uav u0's pad is 5 s from both, u1's 60 s (a far pad, a high transit
    # altitude), no hops, no service. Without UAV identities both chunks come from the near pad
    # side by side: 110 s. Each UAV's own work says otherwise: u0 flies both (2 x 110 s) or u1
    # flies one (60 + 100 + 60 s): 220 s, the optimum.
    tasks = (Task(0, 100, 0.1), Task(1, 100, 0.1))
    fleet = tuple(_uavs(2))
    way = {("u0", c): 5.0 for c in (0, 1)} | {("u1", c): 60.0 for c in (0, 1)}
    p = Problem(tasks, fleet, way, dict(way), service_time=0.0)
    assert shared_fleet_bound(p, time_limit=5) == pytest.approx(110.0)
    assert per_uav_bound(p, time_limit=5) == pytest.approx(220.0)
    assert lower_bound(p, time_limit=5) == pytest.approx(220.0)
    s = solve(p, time_limit=5)
    assert s.makespan == pytest.approx(220.0) and s.lower_bound == pytest.approx(220.0)
    # the hop between the chunks counts as the second one's way in when u0 flies straight on
    hops = {("u0", 0, 1): 2.0, ("u0", 1, 0): 2.0, ("u1", 0, 1): 2.0, ("u1", 1, 0): 2.0}
    on = Problem(tasks, fleet, way, dict(way), service_time=0.0, transfer_s=hops)
    assert per_uav_bound(on, time_limit=5) == pytest.approx(5 + 100 + 2 + 100 + 5)
    assert solve(on, time_limit=5).makespan == pytest.approx(212.0)


def test_flow_bound_counts_each_sortie_as_a_path_of_hops():
    # one UAV, three chunks of 100 s that fit one load; chunk 0 is 2 s from both others, which
    # are 50 s from each other and from 0 the other way. Counting each chunk's shortest way in
    # (2 s into 1 and into 2) proves 5 + 300 + 2 + 2 + 5 = 314 s, but one sortie is a path: it
    # hops 0 -> 1 and then 50 s on to 2 (362 s), or lands after 1 and flies 2 alone, 20 s of
    # service later (5 + 100 + 2 + 100 + 5 + 20 + 5 + 100 + 5 = 342 s), the optimum.
    tasks = [Task(i, 100, 0.3) for i in range(3)]
    hops = {("u0", a, b): 50.0 for a in range(3) for b in range(3) if a != b}
    hops[("u0", 0, 1)] = hops[("u0", 0, 2)] = 2.0
    p = _problem(tasks, _uavs(1), service_time=20.0, transfer_s=hops)
    assert per_uav_bound(p, time_limit=5) == pytest.approx(314.0)
    assert flow_bound(p, time_limit=5) == pytest.approx(342.0)
    s = solve(p, time_limit=10)
    assert s.makespan == pytest.approx(342.0) and s.lower_bound == pytest.approx(342.0)
    # a hop back to a chunk the first one rests on is never flown: 2 rests on 1, so 1's only
    # cheap way on is to 2 and nothing cheap enters 1 but from the pad
    stacked = _problem([Task(0, 100, 0.3), Task(1, 100, 0.3), Task(2, 100, 0.3, (1,))],
                       _uavs(1), service_time=20.0,
                       transfer_s=hops | {("u0", 2, 1): 2.0, ("u0", 1, 2): 2.0})
    assert flow_bound(stacked, time_limit=5) <= solve(stacked, time_limit=10).makespan + 1e-9
