"""Deconfliction geometry: clearance between UAV shapes, working volumes, the live rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.fleet.scheduling.allocation import Allocator, Job, UavRecord
from groundstation.fleet.scheduling.deconfliction import (
    LiveUav,
    UavShape,
    WorkingVolume,
    live_actions,
    min_separation,
    uav_distance,
    volumes_conflict,
)

SHAPE = UavShape(body_radius=0.3, extruder_length=0.5, extruder_radius=0.02, max_tilt=0.0)


def test_clearance_side_by_side_and_stacked() -> None:
    # same height, 2 m apart: body to body
    assert uav_distance([0, 0, 1], [2, 0, 1], SHAPE)[0] == pytest.approx(1.4)
    # straight above by 1 m: the upper extruder tip (0.5 below its body) to the lower body
    assert uav_distance([0, 0, 2], [0, 0, 1], SHAPE)[0] == pytest.approx(0.5 - 0.3 - 0.02)
    # the tilt margin widens the extruder rod
    tilted = UavShape(max_tilt=0.2)
    assert tilted.rod_radius == pytest.approx(0.02 + 0.5 * math.sin(0.2))
    # vectorised and symmetric
    a = np.random.default_rng(1).uniform(-2, 2, (50, 3))
    b = np.random.default_rng(2).uniform(-2, 2, (50, 3))
    assert np.allclose(uav_distance(a, b, SHAPE), uav_distance(b, a, SHAPE))


def test_working_volumes_conflict_within_the_separation() -> None:
    line = np.array([[0.0, 0, 1], [1.0, 0, 1]])
    near = WorkingVolume.from_paths([line + [0, 1.5, 0]], SHAPE)  # 1.5 - 0.6 = 0.9 m apart
    far = WorkingVolume.from_paths([line + [0, 1.7, 0]], SHAPE)  # 1.1 m apart
    base = WorkingVolume.from_paths([line], SHAPE)
    assert volumes_conflict(base, near, 1.0)
    assert not volumes_conflict(base, far, 1.0)
    # the sampling tolerance is on the safe side: 1.02 m clearance with 0.05 m tolerance
    close_call = WorkingVolume.from_paths([line + [0, 1.62, 0]], SHAPE)
    assert volumes_conflict(base, close_call, 1.0)


def test_live_rule_lower_priority_waits() -> None:
    # head-on along x, 2.2 m apart (1.6 m clear), each about to move 0.5 m towards the other
    a = LiveUav("a", np.array([0.0, 0, 1]), np.array([[0.5, 0, 1]]), priority=10)
    b = LiveUav("b", np.array([2.2, 0, 1]), np.array([[1.7, 0, 1]]), priority=1)
    assert live_actions([a, b], 1.0, SHAPE) == {"a": "go", "b": "hold"}
    # a smaller separation lets both go
    assert live_actions([a, b], 0.3, SHAPE) == {"a": "go", "b": "go"}
    # a lower-priority UAV standing in the way holds the higher one too
    c = LiveUav("c", np.array([0.5, 1.2, 1]), np.zeros((0, 3)), priority=0)
    d = LiveUav("d", np.array([0.5, 0, 1]), np.array([[0.5, 0.3, 1]]), priority=5)
    assert live_actions([c, d], 1.0, SHAPE) == {"c": "hold", "d": "hold"}
    # given a way back that is clear, the held one backs off instead
    b2 = LiveUav("b", b.position, b.ahead, 1, behind=np.array([[2.5, 0, 1]]))
    assert live_actions([a, b2], 1.0, SHAPE) == {"a": "go", "b": "back"}


def test_min_separation_on_tracks() -> None:
    t = np.linspace(0, 10, 11)
    pa = np.column_stack([t * 0.1, np.zeros(11), np.ones(11)])
    pb = np.column_stack([t * 0.1, np.full(11, 2.0), np.ones(11)])
    assert min_separation({"a": (t, pa), "b": (t, pb)}, SHAPE) == pytest.approx(1.4)
    late = (t + 100, pb - [0, 2.0, 0])  # same place but never at the same time
    assert min_separation({"a": (t, pa), "b": late}, SHAPE) == math.inf
    # b on its pad next to a's way between two sorties (a gap in its samples): not counted
    parked = (np.concatenate([t[:2], t[-2:]]),
              np.array([[0.5, 0.8, 1.0], [0.5, 0.8, 1.0], [0.5, 0.8, 1.0], [0.5, 0.8, 1.0]]))
    assert min_separation({"a": (t, pa), "b": parked}, SHAPE) == pytest.approx(
        float(uav_distance(pa[1], parked[1][0], SHAPE)[0]))


def test_allocator_skips_conflicting_chunks() -> None:
    jobs = {i: Job(i, order=i, depends_on=(), material_m3=0.01, duration_s=100.0, layers=5)
            for i in range(3)}
    # chunk 1 conflicts with chunk 0 whoever flies them; 2 conflicts with nothing
    seen = []

    def conflicts(candidate, busy):
        seen.append((candidate, tuple(busy)))
        return candidate[0] == 1 and any(b[0] == 0 for b in busy)

    alloc = Allocator(jobs, policy="parallel", conflicts=conflicts)
    uavs = [UavRecord(f"u{i}", material_m3=0.05, material_capacity_m3=0.05) for i in range(3)]
    got = alloc.assign(uavs)
    assert sorted(a.chunk_id for a in got) == [0, 2]
    assert all(b[2] != c[2] for c, busy in seen for b in busy)  # UAV names are passed on
    alloc.complete(0)
    uavs[0].state = uavs[0].state.IDLE
    assert [a.chunk_id for a in alloc.assign(uavs)] == [1]


def test_sequential_allocation_waits_for_the_way_to_clear_and_keeps_the_order() -> None:
    """The paper's rule gives out the next chunk in order once nothing prints; a UAV still in
    the air (flying home past the next one's pad) can stand in that sortie's way: the chunk
    then waits for it, and no later chunk jumps the queue."""
    jobs = {i: Job(i, order=i, depends_on=(), material_m3=0.01, duration_s=100.0, layers=5)
            for i in range(3)}
    in_the_way = [True]

    def conflicts(candidate, busy):
        return in_the_way[0]

    alloc = Allocator(jobs, policy="sequential", conflicts=conflicts)
    uavs = [UavRecord(f"u{i}", material_m3=0.05, material_capacity_m3=0.05) for i in range(2)]
    assert alloc.assign(uavs) == []
    in_the_way[0] = False
    assert [a.chunk_id for a in alloc.assign(uavs)] == [0]


def test_partial_sorties_end_before_the_first_layer_that_does_not_fit() -> None:
    costs = tuple((k, 0.01, 10.0) for k in range(10))
    job = Job(0, 0, (), 0.1, 100.0, 10, layer_costs=costs)
    alloc = Allocator({0: job}, policy="parallel", partial=True)
    u = UavRecord("u", material_m3=0.035, material_capacity_m3=0.035)
    (a,) = alloc.assign([u])
    assert (a.start_layer, a.end_layer) == (0, 3)
    alloc.interrupt_at(0, 3)
    assert job.material_m3 == pytest.approx(0.07) and job.duration_s == pytest.approx(70.0)
    assert Allocator({0: Job(0, 0, (), 0.1, 100.0, 10, layer_costs=costs)},
                     partial=False).assign([u]) == []


def test_tracks_clearance_in_space_and_time() -> None:
    from groundstation.fleet.scheduling.deconfliction import tracks_clearance

    t = np.arange(0.0, 20.0, 0.5)
    # a crosses x = 0 at t = 10, b stands at x = 0, 2 m to the side, from t = 12 on
    a = (t, np.column_stack([(t - 10) * 0.2, np.zeros_like(t), np.ones_like(t)]))
    tb = np.arange(12.0, 30.0, 0.5)
    b = (tb, np.tile([0.0, 0.6, 1.0], (len(tb), 1)))
    late = tracks_clearance(a, b, SHAPE)  # when b arrives a is 0.4 m past: 0.72 - 0.6
    assert late == pytest.approx(np.hypot(0.4, 0.6) - 0.6, abs=1e-6)
    # with 2 s of slack b may be there when a passes: the clearance is the worst case
    assert tracks_clearance(a, b, SHAPE, slack=2.0) == pytest.approx(0.0, abs=1e-6)
    far = (tb, np.tile([0.0, 5.0, 1.0], (len(tb), 1)))
    assert tracks_clearance(a, far, SHAPE, slack=2.0, limit=1.0) == 1.0


def _clearance_by_brute_force(a, b, shape, slack):
    """The check spelled out: every shift of a, b interpolated where it exists."""
    ta, pa = a
    tb, pb = b
    dt = ta[1] - ta[0]
    best = math.inf
    for shift in np.arange(-slack, slack + 1e-9, dt):
        t = ta + shift
        inside = (t >= tb[0]) & (t <= tb[-1])
        if inside.any():
            qb = np.column_stack([np.interp(t[inside], tb, pb[:, k]) for k in range(3)])
            best = min(best, float(uav_distance(pa[inside], qb, shape).min()))
    return best


def test_tracks_clearance_matches_the_check_spelled_out() -> None:
    from groundstation.fleet.scheduling.deconfliction import tracks_clearance

    rng = np.random.default_rng(7)
    for case in range(40):
        ta = rng.uniform(0.0, 5.0) + 0.5 * np.arange(rng.integers(2, 60))
        tb = np.sort(rng.uniform(0.0, 40.0, rng.integers(1, 50)))
        tb = np.unique(tb)
        pa = np.cumsum(rng.normal(0.0, 0.3, (len(ta), 3)), axis=0)
        pb = pa[0] + rng.normal(0.0, 1.5, 3) + np.cumsum(rng.normal(0.0, 0.3, (len(tb), 3)),
                                                         axis=0)
        slack = float(rng.choice([0.0, 1.0, 2.5, 5.0]))
        want = _clearance_by_brute_force((ta, pa), (tb, pb), SHAPE, slack)
        got = tracks_clearance((ta, pa), (tb, pb), SHAPE, slack)
        assert got == pytest.approx(want, abs=1e-9), case
        # with a limit: the same below it, the limit above it
        assert tracks_clearance((ta, pa), (tb, pb), SHAPE, slack, limit=1.0) == \
            pytest.approx(min(want, 1.0), abs=1e-9), case
    # a track not evenly spaced is resampled at its first spacing, not misread
    ta = np.array([0.0, 0.5, 1.0, 3.0, 3.5])
    pa = np.column_stack([ta, np.zeros(5), np.ones(5)])
    tb = np.array([2.0, 2.0 + 1e-9])
    pb = np.array([[2.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    assert tracks_clearance((ta, pa), (tb, pb), SHAPE) == pytest.approx(0.0 - 0.6, abs=1e-6)
