"""Pure fleet logic: allocation rules, deposition markers, tracking statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.fleet.flight.deposition import MarkerEmitter, extruder_tip, rotation_matrix
from groundstation.fleet.flight.tracking import AxisErrors
from groundstation.fleet.scheduling.allocation import Allocator, Job, UavRecord, UavState


def jobs_chain() -> dict[int, Job]:
    # 0 and 1 on the floor, 2 rests on 0, 3 rests on 1 and 2
    deps = {0: (), 1: (), 2: (0,), 3: (1, 2)}
    return {i: Job(i, order=i, depends_on=d, material_m3=0.01, duration_s=100.0, layers=5)
            for i, d in deps.items()}


def fleet(n: int, material: float = 0.05) -> list[UavRecord]:
    return [UavRecord(f"u{i}", material_m3=material, material_capacity_m3=material)
            for i in range(n)]


def test_sequential_is_the_papers_rule() -> None:
    alloc = Allocator(jobs_chain(), policy="sequential")
    uavs = fleet(2)
    first = alloc.assign(uavs)
    assert [(a.uav, a.chunk_id) for a in first] == [("u0", 0)]
    assert alloc.assign(uavs) == []  # someone is printing: nobody else starts
    alloc.complete(0)
    uavs[0].state = UavState.IDLE
    uavs[0].material_m3 -= 0.01
    nxt = alloc.assign(uavs)
    assert [(a.uav, a.chunk_id) for a in nxt] == [("u1", 1)]  # the fuller UAV takes it
    for cid in (1, 2, 3):
        alloc.complete(cid)
    assert alloc.finished


def test_parallel_respects_dependencies_and_prefers_critical_path() -> None:
    alloc = Allocator(jobs_chain(), policy="parallel")
    uavs = fleet(3)
    got = alloc.assign(uavs)
    # 0 heads the chain 0 -> 2 -> 3 (300 s), 1 only 1 -> 3 (200 s): 0 goes first
    assert [a.chunk_id for a in got] == [0, 1]
    assert uavs[2].state is UavState.IDLE  # nothing else is ready
    alloc.complete(1)
    assert alloc.assign(uavs) == []  # 2 still waits for 0, 3 for 2
    alloc.complete(0)
    assert [a.chunk_id for a in alloc.assign(uavs)] == [2]


def test_eligibility_material_and_battery() -> None:
    alloc = Allocator(jobs_chain(), policy="sequential", battery_reserve=0.25)
    low_material = UavRecord("a", material_m3=0.005, material_capacity_m3=0.05)
    low_battery = UavRecord("b", material_m3=0.05, material_capacity_m3=0.05,
                            battery_fraction=0.3, battery_drain_per_s=0.001)
    assert alloc.assign([low_material, low_battery]) == []  # 0.3 - 0.1 < 0.25
    ok = UavRecord("c", material_m3=0.05, material_capacity_m3=0.05)
    assert [a.uav for a in alloc.assign([low_material, low_battery, ok])] == ["c"]


def test_interrupted_chunk_resumes_at_its_layer() -> None:
    alloc = Allocator(jobs_chain(), policy="sequential")
    uavs = fleet(2)
    alloc.assign(uavs)
    alloc.interrupt(0, next_layer=3, material_m3=0.004, duration_s=40.0)
    uavs[0].state = UavState.RETURNING
    again = alloc.assign(uavs)
    assert [(a.uav, a.chunk_id, a.start_layer) for a in again] == [("u1", 0, 3)]


def test_impossible_jobs_are_named() -> None:
    alloc = Allocator(jobs_chain())
    assert [j.chunk_id for j in alloc.impossible(fleet(2, material=0.005))] == [0, 1, 2, 3]
    assert alloc.impossible(fleet(2)) == []
    with pytest.raises(ValueError):
        Allocator(jobs_chain(), policy="chaos")


def test_extruder_tip_follows_attitude() -> None:
    level = np.array([1.0, 0, 0, 0])
    assert np.allclose(extruder_tip([1, 2, 3], level, 0.5), [1, 2, 2.5])
    # roll by +0.2 rad about x: the tip swings towards +y (body z tilts to -y)
    q = np.array([math.cos(0.1), math.sin(0.1), 0, 0])
    tip = extruder_tip([0, 0, 1], q, 0.5)
    assert tip[1] == pytest.approx(0.5 * math.sin(0.2))
    assert tip[2] == pytest.approx(1 - 0.5 * math.cos(0.2))
    assert np.allclose(rotation_matrix(q) @ rotation_matrix(q).T, np.eye(3))


def test_markers_spaced_at_most_one_diameter_and_only_while_extruding() -> None:
    em = MarkerEmitter(radius=0.003, spray_offset=0.1)
    down = np.array([0, 0, -1.0])
    pts = [em.update(np.array([x, 0, 1.0]), down, True) for x in np.linspace(0, 0.5, 37)]
    markers = np.vstack(pts)
    gaps = np.linalg.norm(np.diff(markers, axis=0), axis=1)
    assert gaps.max() <= 0.006 + 1e-9
    assert np.allclose(markers[:, 2], 0.9)  # spray offset below the tip
    assert markers[0, 0] == 0 and markers[-1, 0] > 0.49
    assert len(em.update(np.array([0.6, 0, 1.0]), down, False)) == 0
    restart = em.update(np.array([0.7, 0, 1.0]), down, True)
    assert np.allclose(restart, [[0.7, 0, 0.9]])  # a new bead, not a line across the gap


def test_axis_errors() -> None:
    e = AxisErrors()
    assert e.summary() == {}
    for i in range(100):
        e.add(np.zeros(3), np.array([0.01 * (i % 10), -0.02, 0.0]))
    s = e.summary()
    assert s["y"]["mean"] == pytest.approx(0.02) and s["y"]["max"] == pytest.approx(0.02)
    assert s["x"]["max"] == pytest.approx(0.09) and s["z"]["p95"] == 0.0


def test_marker_store_grows_and_keeps_order() -> None:
    from groundstation.fleet.flight.deposition import MarkerStore

    store = MarkerStore(capacity=2)
    batches = [np.full((k, 3), float(k)) for k in (1, 3, 0, 5)]
    for b in batches:
        store.add(b)
    assert len(store) == 9
    assert np.array_equal(store.points, np.vstack(batches))
    with pytest.raises(ValueError):
        store.points[0, 0] = 1.0  # a view for the log, not for editing


def test_needs_service_waits_only_for_a_job_that_comes_to_it() -> None:
    jobs = {0: Job(0, 0, (), 0.041, 100.0, 5), 1: Job(1, 1, (0,), 0.045, 100.0, 5)}
    alloc = Allocator(jobs, policy="parallel")
    back = UavRecord("back", material_m3=0.044, material_capacity_m3=0.05)
    assert not alloc.needs_service(back, [back])  # chunk 0 fits: it waits for it
    full = UavRecord("full", material_m3=0.05, material_capacity_m3=0.05)
    assert alloc.needs_service(back, [back, full])  # the fuller one would take it
    alloc.assign([full])
    assert alloc.needs_service(back, [back, full])  # only chunk 1 is left and it does not fit
    assert not alloc.needs_service(full, [back, full])  # a full UAV is never serviced
    low = UavRecord("low", material_m3=0.05, material_capacity_m3=0.05, battery_fraction=0.3,
                    battery_drain_per_s=0.001)
    alloc2 = Allocator({0: Job(0, 0, (), 0.041, 100.0, 5)}, policy="parallel")
    assert alloc2.needs_service(low, [low])  # battery: 0.3 - 0.1 is below the reserve


def test_needs_service_counts_chunks_that_finish_soon() -> None:
    alloc = Allocator(jobs_chain(), policy="parallel")
    printer = UavRecord("p", material_m3=0.05, material_capacity_m3=0.05)
    other = UavRecord("q", material_m3=0.05, material_capacity_m3=0.05)
    alloc.assign([printer, other])  # 0 and 1 are printed
    back = UavRecord("b", material_m3=0.012, material_capacity_m3=0.05)
    assert alloc.needs_service(back, [printer, other, back])  # nothing ready for it
    # chunk 0 ends before a service would: chunk 2 (0.01) becomes ready and fits
    assert not alloc.needs_service(back, [printer, other, back], soon={0})
