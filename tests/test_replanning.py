"""The runner's re-plan decisions (``fleet/run/replanning.py``) on a stand-in runner: how far
the flight is behind its plan, and when a re-plan after a drift is adopted or kept out."""

from __future__ import annotations

from types import SimpleNamespace

from groundstation.fleet.run import replanning
from groundstation.fleet.scheduling.allocation import Allocator, Job
from groundstation.fleet.scheduling.optimiser import OptimisedSchedule, PlannedSortie


class _Done:
    """A finished solve as the worker thread hands it back."""

    def __init__(self, result: OptimisedSchedule) -> None:
        self._result = result

    def result(self) -> tuple[OptimisedSchedule, float]:
        return self._result, 0.1


def _runner(plan_end: float = 1000.0) -> SimpleNamespace:
    jobs = {c: Job(c, c, (), 0.01, 50.0, 3) for c in (1, 2, 3)}
    allocator = Allocator(jobs, policy="parallel", plan={1: ("u1", 100.0), 2: ("u2", 120.0),
                                                         3: ("u1", 300.0)})
    allocator.jobs[1].done = True
    allocator.jobs[2].assigned_to = "u2"
    events: list[str] = []
    return SimpleNamespace(
        allocator=allocator, replans=[], events=events, _plan_made=0.0, _drift_floor=0.0,
        _plan_end=plan_end, _changed=SimpleNamespace(set=lambda: None),
        _event=lambda level, text: events.append(text),
        chunk_records={1: {"sorties": [{"start": 130.0}]}, 2: {"sorties": [{"start": 195.0}]}},
        chunks={c: SimpleNamespace(path=SimpleNamespace(layers=lambda: [0, 1, 2]))
                for c in (1, 2, 3)})


def _result(makespan: float) -> OptimisedSchedule:
    return OptimisedSchedule([PlannedSortie(3, "u2", 0.0, 20.0, 70.0, 90.0)], makespan,
                             makespan, "optimal", 0.1, 30.0, ["u1", "u2"])


def test_drift_is_the_latest_start_behind_its_plan() -> None:
    r = _runner()
    assert replanning._drift(r) == 75.0  # chunk 2: planned at 120 s, started at 195 s
    r._plan_made = 150.0  # a newer plan: chunk 1's start is not measured against it
    assert replanning._drift(r) == 75.0
    r._plan_made = 200.0
    assert replanning._drift(r) == 0.0


def test_a_drift_replan_is_adopted_only_when_it_ends_sooner() -> None:
    r = _runner(plan_end=1000.0)
    r._replan_meta = (200.0, "75 s behind the plan", 75.0)
    replanning._adopt(r, _Done(_result(900.0)))  # ends at 1100 s, the old one at ~1075 s
    assert r.replans[-1]["adopted"] is False and r._drift_floor == 75.0
    assert r.allocator.plan[3] == ("u1", 300.0)  # unchanged
    replanning._adopt(r, _Done(_result(800.0)))  # ends at 1000 s: sooner, adopted
    assert r.replans[-1]["adopted"] is True and r._drift_floor == 0.0
    assert r.allocator.plan == {3: ("u2", 220.0)}  # only the chunks still to give out
    assert r._plan_end == 1000.0


def test_a_replan_of_a_broken_plan_is_adopted_whatever_it_promises() -> None:
    r = _runner(plan_end=100.0)
    r._replan_meta = (200.0, "u1 out of the print", None)
    replanning._adopt(r, _Done(_result(5000.0)))
    assert r.replans[-1]["adopted"] is True and r.allocator.plan == {3: ("u2", 220.0)}
