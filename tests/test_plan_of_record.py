"""The optimised schedule as plan of record: the allocator follows it, falls back on the reactive
rules when a UAV drops out, and the forecast flown with it keeps the plan and the separation."""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
from pathlib import Path

import pytest
from test_schedule import box_chunk

from groundstation.fleet.scheduling.allocation import Allocator, Job, UavRecord, UavState
from groundstation.fleet.scheduling.forecast import (
    FleetUav,
    ScheduleSettings,
    check_dependencies,
    fleet_from_mission,
    settings_from_mission,
    simulate,
)
from groundstation.fleet.scheduling.optimised_plan import optimise
from groundstation.fleet.scheduling.optimiser import check
from groundstation.fleet.scheduling.policy import FleetPolicy
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parents[1]


def _quick_demo(schedule: str):
    """The quick demo flown in parallel on the optimised schedule (``schedule``), 2 s of
    solver time."""
    m = load_mission(ROOT / "missions" / "quick_demo.toml")
    return dataclasses.replace(m, run=dataclasses.replace(m.run, allocation="parallel",
                                                          schedule=schedule, optimiser_time=2))


def _jobs() -> dict[int, Job]:
    return {0: Job(0, 0, (), 0.01, 100.0, 5), 1: Job(1, 1, (), 0.01, 50.0, 5),
            2: Job(2, 2, (0,), 0.01, 80.0, 5)}


def _fleet() -> list[UavRecord]:
    return [UavRecord(n, material_m3=0.05, material_capacity_m3=0.05) for n in ("u0", "u1")]


def test_each_uav_takes_only_its_planned_chunks_in_order():
    plan = {0: ("u1", 0.0), 1: ("u0", 0.0), 2: ("u1", 200.0)}
    a = Allocator(_jobs(), policy="parallel", plan=plan)
    fleet = _fleet()
    given = {x.chunk_id: x.uav for x in a.assign(fleet)}
    assert given == {0: "u1", 1: "u0"}
    a.complete(1)
    fleet[0].state = UavState.IDLE
    assert a.assign(fleet) == []  # chunk 2 is u1's, and it is not ready yet
    a.complete(0)
    fleet[1].state = UavState.IDLE
    assert [(x.chunk_id, x.uav) for x in a.assign(fleet)] == [(2, "u1")]


def test_a_uav_takes_its_planned_run_unserviced_only_with_the_load_for_all_of_it():
    # u0's plan: chunk 0, then 1 straight on, landing after 1 (0.03 + 0.015 m^3 of a 0.05 load),
    # then 2 on a fresh load. With 0.04 m^3 left on its pad it could print chunk 0 but not the
    # run 0 -> 1, so it is serviced first, as the plan's landing was; without the plan's
    # landings it takes chunk 0 on the part-used load (and would land one chunk early)
    def run_jobs() -> dict[int, Job]:
        return {0: Job(0, 0, (), 0.03, 100.0, 5), 1: Job(1, 1, (), 0.015, 50.0, 5),
                2: Job(2, 2, (), 0.02, 80.0, 5)}

    plan = {0: ("u0", 0.0), 1: ("u0", 120.0), 2: ("u0", 300.0)}
    part_used = UavRecord("u0", material_m3=0.04, material_capacity_m3=0.05)
    blind = Allocator(run_jobs(), policy="parallel", plan=plan)
    assert [(x.chunk_id, x.uav) for x in blind.assign([part_used])] == [(0, "u0")]
    part_used.state = UavState.IDLE
    jobs = run_jobs()
    a = Allocator(jobs, policy="parallel", plan=plan, plan_lands=frozenset({1, 2}))
    assert [j.chunk_id for j in a.planned_run("u0", jobs[0])] == [0, 1]
    assert a.assign([part_used]) == []
    assert a.needs_service(part_used, [part_used])
    enough = UavRecord("u0", material_m3=0.046, material_capacity_m3=0.05)
    assert [(x.chunk_id, x.uav) for x in a.assign([enough])] == [(0, "u0")]
    # a run that starts on a fresh sortie after the landing: chunk 2 alone
    a.complete(0)
    a.complete(1)
    assert [j.chunk_id for j in a.planned_run("u0", jobs[2])] == [2]
    # a UAV the crew would not service (above SERVICED, here 96 % of its load) takes its chunk
    # even when its run needs more: refused, it would wait on its pad for ever
    heavy = Allocator({0: Job(0, 0, (), 0.04, 100.0, 5), 1: Job(1, 1, (), 0.009, 50.0, 5)},
                      policy="parallel", plan={0: ("u0", 0.0), 1: ("u0", 120.0)},
                      plan_lands=frozenset({1}))
    fresh = UavRecord("u0", material_m3=0.048, material_capacity_m3=0.05)
    assert not heavy.carries_planned_run(fresh, heavy.jobs[0])
    assert not FleetPolicy().needs_service(heavy, fresh, [fresh])
    assert [(x.chunk_id, x.uav) for x in heavy.assign([fresh])] == [(0, "u0")]


def test_a_chunk_of_a_uav_out_of_the_print_goes_to_another():
    plan = {0: ("u1", 0.0), 1: ("u0", 0.0), 2: ("u1", 200.0)}
    a = Allocator(_jobs(), policy="parallel", plan=plan)
    fleet = _fleet()
    a.assign(fleet)
    a.complete(0)
    a.complete(1)
    fleet[0].state = UavState.IDLE
    fleet[1].state = UavState.INACTIVE  # lost its link, say
    assert [(x.chunk_id, x.uav) for x in a.assign(fleet)] == [(2, "u0")]


@pytest.fixture(scope="module")
def mission():
    m = load_mission(ROOT / "missions" / "quick_demo.toml")
    return dataclasses.replace(m, slicer=dataclasses.replace(m.slicer, layer_height=0.05,
                                                             layer_hover=0.0))


def test_forecast_flies_the_optimised_plan(mission):
    # three chunks apart on the floor (0 and 1 too close to print together), two on top
    chunks = [box_chunk(mission, 0, (-2.0, 0.0), 0.0, 0.15),
              box_chunk(mission, 1, (-1.2, 0.0), 0.0, 0.15),
              box_chunk(mission, 2, (2.0, 0.0), 0.0, 0.15),
              box_chunk(mission, 3, (-2.0, 0.0), 0.15, 0.3, (0,)),
              box_chunk(mission, 4, (2.0, 0.0), 0.15, 0.3, (2,))]
    fleet = [FleetUav(f"u{i}", (x, -3.0, 0.0), 0.05, 1500.0)
             for i, x in enumerate((-4.0, 4.0, 0.0))]
    st = ScheduleSettings(step=0.5, service_time=30.0, max_time=4000.0)
    result, model, problem = optimise(chunks, fleet, st, time_limit=5)
    assert frozenset((0, 1)) in problem.conflicts and frozenset((0, 2)) not in problem.conflicts
    assert check(result, problem) == []
    assert result.lower_bound <= result.makespan
    flown = simulate(chunks, fleet, st, plan=result.plan_of_record())
    assert check_dependencies(flown, chunks) == []
    assert {s.chunk_id: s.uav for s in flown.sorties} == result.assignment()
    assert flown.min_separation() >= st.separation
    reactive = simulate(chunks, fleet, st)
    assert flown.makespan <= reactive.makespan * 1.25  # the plan costs little, if anything


def test_plan_writes_the_optimised_schedule_and_follows_it(tmp_path: Path):
    from groundstation.fleet.scheduling.forecast_output import forecast_schedule, optimised_text
    from groundstation.planning import plan_mission, write_plan_outputs

    m = _quick_demo("optimised")
    plan = write_plan_outputs(plan_mission(m), tmp_path)
    s = forecast_schedule(plan, m, tmp_path)
    assert s.optimised is not None and s.optimised.lower_bound <= s.optimised.makespan
    assert "proven lower bound" in optimised_text(s.optimised)
    assert {x.chunk_id: x.uav for x in s.sorties} == s.optimised.assignment()
    rows = (tmp_path / "optimised.csv").read_text().splitlines()
    assert len(rows) == 1 + len(plan.chunks)
    assert (tmp_path / "optimised.png").stat().st_size > 5000


def test_replan_starts_the_rest_after_supports_and_busy_uavs(mission):
    # a re-plan in flight: chunk 0 is still being printed (ends in 60 s), chunk 3 rests on it;
    # u0 is out of the print, u1 is busy for 100 s more, u2 is ready now
    from groundstation.fleet.scheduling.replan import AvailableUav, RemainingChunk, replan

    chunks = [box_chunk(mission, 2, (2.0, 0.0), 0.0, 0.15),
              box_chunk(mission, 3, (-2.0, 0.0), 0.15, 0.3, (0,)),
              box_chunk(mission, 4, (2.0, 0.0), 0.15, 0.3, (2,))]
    fleet = [FleetUav(f"u{i}", (x, -3.0, 0.0), 0.05, 1500.0)
             for i, x in enumerate((-4.0, 4.0, 0.0))]
    st = ScheduleSettings(step=0.5, service_time=30.0, max_time=4000.0)
    result = replan([RemainingChunk(chunks[0]), RemainingChunk(chunks[1], release_s=60.0),
                     RemainingChunk(chunks[2])],
                    [AvailableUav(fleet[1], ready_s=100.0), AvailableUav(fleet[2])], st,
                    time_limit=5)
    by_chunk = {s.chunk_id: s for s in result.sorties}
    assert set(by_chunk) == {2, 3, 4} and {s.uav for s in result.sorties} <= {"u1", "u2"}
    assert by_chunk[3].start >= 60.0  # after the support being printed now
    assert by_chunk[4].start >= by_chunk[2].end  # the dependency inside the rest holds
    for s in result.sorties:
        if s.uav == "u1" and s.from_pad:
            assert s.takeoff >= 100.0 - 1e-6  # not before it is free
    assert result.lower_bound <= result.makespan


def test_a_plan_of_record_the_forecast_cannot_fly_falls_back_on_the_reactive_forecast(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    # the live rule's livelock (docs/fleet.md) is stood in for: following the plan fails
    from groundstation.errors import FleetError
    from groundstation.fleet.scheduling import forecast_output
    from groundstation.planning import plan_mission, write_plan_outputs

    real = forecast_output.simulate

    def deadlocks_with_a_plan(chunks, fleet, settings, plan=None, plan_lands=None):
        if plan is not None:
            raise FleetError("deconfliction deadlock: no UAV moved for 600 s at t = 1 s")
        return real(chunks, fleet, settings)

    monkeypatch.setattr(forecast_output, "simulate", deadlocks_with_a_plan)
    m = _quick_demo("optimised")
    plan = write_plan_outputs(plan_mission(m), tmp_path)
    s = forecast_output.forecast_schedule(plan, m, tmp_path)
    assert s.optimised is not None and s.note is not None and "deadlock" in s.note
    assert {x.chunk_id for x in s.sorties} == {c.id for c in plan.chunks}
    assert (tmp_path / "schedule.csv").is_file() and (tmp_path / "optimised.csv").is_file()


def test_when_no_forecast_flies_the_model_schedule_is_still_written(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    from groundstation.errors import FleetError
    from groundstation.fleet.scheduling import forecast_output
    from groundstation.planning import plan_mission, write_plan_outputs

    def always_deadlocks(chunks, fleet, settings, plan=None, plan_lands=None):
        raise FleetError("deconfliction deadlock: no UAV moved for 600 s at t = 1 s")

    monkeypatch.setattr(forecast_output, "simulate", always_deadlocks)
    m = _quick_demo("optimised")
    plan = write_plan_outputs(plan_mission(m), tmp_path)
    with pytest.raises(FleetError, match="no expected schedule.*the reactive one too"):
        forecast_output.forecast_schedule(plan, m, tmp_path)
    assert (tmp_path / "optimised.csv").is_file() and (tmp_path / "optimised.png").is_file()


def _floor_chunks(mission):
    return [box_chunk(mission, 0, (-2.0, 0.0), 0.0, 0.15),
            box_chunk(mission, 1, (2.0, 0.0), 0.0, 0.15),
            box_chunk(mission, 2, (-2.0, 0.0), 0.15, 0.3, (0,)),
            box_chunk(mission, 3, (2.0, 0.0), 0.15, 0.3, (1,))]


def test_best_keeps_the_plan_of_record_only_when_its_forecast_pays(mission):
    from groundstation.fleet.scheduling.optimised_plan import choose

    chunks = _floor_chunks(mission)
    fleet = [FleetUav(f"u{i}", (x, -3.0, 0.0), 0.05, 1500.0) for i, x in enumerate((-4.0, 4.0))]
    st = ScheduleSettings(step=0.5, service_time=30.0, max_time=4000.0)
    result, _, _ = optimise(chunks, fleet, st, time_limit=5)
    good = choose(chunks, fleet, st, result)
    reactive = simulate(chunks, fleet, st)
    assert good.record == result.plan_of_record() and good.note is None
    assert good.forecast is not None and good.forecast.makespan <= reactive.makespan
    # a plan that gives every chunk to u0, one after the other, forecasts far longer than the
    # reactive policy with both UAVs: it is shown, not followed
    serial = dataclasses.replace(result, sorties=[
        dataclasses.replace(s, uav="u0", start=200.0 * i, end=200.0 * i + 1.0)
        for i, s in enumerate(sorted(result.sorties, key=lambda s: s.chunk_id))])
    bad = choose(chunks, fleet, st, serial)
    assert bad.record is None and bad.optimised is serial
    assert bad.forecast is not None and bad.forecast.makespan == pytest.approx(reactive.makespan)
    assert bad.note is not None and "not followed" in bad.note and "reactive policy" in bad.note


def test_best_through_the_mission_forecasts_beside_the_solver(tmp_path: Path):
    # the reactive forecast runs in a worker process while the solver works; the choice and
    # the forecast written come out the same as choose() in this process
    from groundstation.fleet.scheduling.forecast import chunks_from_slices
    from groundstation.fleet.scheduling.forecast_output import forecast_schedule
    from groundstation.fleet.scheduling.optimised_plan import plan_of_record
    from groundstation.planning import plan_mission, write_plan_outputs
    from groundstation.slicing import slice_plan

    m = _quick_demo("best")
    plan = write_plan_outputs(plan_mission(m), tmp_path)
    s = forecast_schedule(plan, m, tmp_path)
    assert s.optimised is not None
    followed = {x.chunk_id: x.uav for x in s.sorties} == s.optimised.assignment()
    assert followed or (s.note is not None and "not followed" in s.note)
    chunks = chunks_from_slices(plan, slice_plan(plan, m))
    choice = plan_of_record(m, chunks)
    assert choice.forecast is not None and choice.optimised is not None
    assert (choice.record is None) == (choice.note is not None)
    if choice.record is None:
        planned = simulate(chunks, fleet_from_mission(m), settings_from_mission(m),
                           plan=choice.optimised.plan_of_record())
        assert planned.makespan > choice.forecast.makespan


def _dies_in_a_worker(x: int) -> int:
    if multiprocessing.parent_process() is not None:
        os._exit(1)  # a worker that crashes before it answers
    return x + 1


def test_a_background_worker_that_dies_is_replaced_by_the_call_here():
    # a multiprocessing.Pool re-spawned such a worker for ever (a script on stdin hung so)
    from groundstation.fleet.scheduling.optimised_plan import _Background

    assert _Background(_dies_in_a_worker, 1).result() == 2
    assert _Background(divmod, 7, 2).result() == (3, 1)  # and a worker that answers is heard
