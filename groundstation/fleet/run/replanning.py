"""Re-optimising the plan of record in flight, when the flight has broken it.

With ``run.schedule = "optimised"`` the allocator follows the plan of record. Two things start
a re-plan of the rest (:func:`..scheduling.replan.replan`, from the fleet as it is now):

* the plan is broken: a UAV with chunks still planned for it drops out of the print, or a chunk
  is handed back part-printed. The allocator falls back on the reactive rules at once (nothing
  waits) and the new plan is adopted when it is solved;
* the flight has drifted: a sortie of the current plan started more than :data:`DRIFT` s after
  its planned time (slow sorties, services and take-offs add up). The new plan is adopted only
  when it pays: when it ends sooner than the current plan would, pushed back by that drift
  (after one that does not, the next waits for another :data:`DRIFT` s of lateness).

The solve runs in a worker thread, so the pilots fly on meanwhile; the adopted plan covers the
chunks not given out in the meantime. Every re-plan is logged and listed in ``summary.json``
under ``replans`` (adopted or not). A re-plan that fails leaves the allocator as it was.
"""

from __future__ import annotations

import asyncio
import time
from typing import TYPE_CHECKING

from ...errors import FleetError
from ..scheduling.allocation import Job, UavState
from ..scheduling.forecast import ChunkWork, fleet_from_mission, settings_from_mission
from ..scheduling.replan import REPLAN_TIME, AvailableUav, RemainingChunk, replan

if TYPE_CHECKING:
    from .runner import MissionRunner
    from .runtime import UavRuntime

BROKEN_NONE: tuple[frozenset[str], frozenset[int]] = (frozenset(), frozenset())
HOME_ESTIMATE = 20.0  # s: a UAV's way home and landing, for the re-plan's busy times
DRIFT = 60.0  # s a sortie may start behind the plan of record before the rest is re-planned


def _broken(self: MissionRunner) -> tuple[frozenset[str], frozenset[int]]:
    """What breaks the plan of record now: UAVs out of the print that still have planned
    chunks, and chunks handed back part-printed (waiting for anyone)."""
    plan = self.allocator.plan or {}
    pending = self.allocator.pending()
    out = frozenset(u.name for u in self.uavs.values()
                    if u.record.state is UavState.INACTIVE
                    and any(plan.get(j.chunk_id, ("",))[0] == u.name for j in pending))
    handed = frozenset(j.chunk_id for j in pending if _part_printed(self, j))
    return out, handed


def _part_printed(self: MissionRunner, job: Job) -> bool:
    return job.next_layer > self.chunks[job.chunk_id].path.layers()[0]


def _maybe_replan(self: MissionRunner) -> None:
    """Start a re-plan when the plan of record is newly broken or the flight has drifted
    from it (called by the allocation loop); adopt a finished one (see the module docstring)."""
    if self.optimised is None or self.allocator.finished:
        return
    task = self._replan_task
    if task is not None:
        if not task.done():
            return
        self._replan_task = None
        _adopt(self, task)
    broken = _broken(self)
    late: float | None = _drift(self)
    if broken != BROKEN_NONE and broken != self._replan_key:
        self._replan_key = broken
        reason = ", ".join([f"{n} out of the print" for n in sorted(broken[0])]
                           + [f"chunk {c} handed back" for c in sorted(broken[1])])
        late = None  # the plan is broken: the new one is adopted whatever it promises
    elif late is not None and late > self._drift_floor + DRIFT:
        reason = f"{late:.0f} s behind the plan"
    else:
        return
    chunks, fleet, now = _situation(self)
    if not chunks or not fleet:
        return
    self._plan_made = now  # a drift is measured against the newest plan only
    settings = settings_from_mission(self.mission)
    limit = min(REPLAN_TIME, self.mission.run.optimiser_time)
    self._event("info", f"re-optimising the plan of record ({reason}): "
                        f"{len(chunks)} chunk(s), {len(fleet)} UAV(s)")
    started = time.monotonic()

    def solve() -> tuple:
        # one solver thread: the other core keeps the pilots flying
        return replan(chunks, fleet, settings, limit, workers=1), time.monotonic() - started

    self._replan_task = asyncio.ensure_future(asyncio.to_thread(solve))
    self._replan_meta = (now, reason, late)


def _drift(self: MissionRunner) -> float:
    """How far (s) the latest sortie start of the current plan lies behind its planned time
    (sorties started since the plan was made; 0 when none has)."""
    plan = self.allocator.plan or {}
    late = 0.0
    for c, (_, planned) in plan.items():
        rec = self.chunk_records.get(c)
        if rec and rec["sorties"] and rec["sorties"][-1]["start"] >= self._plan_made:
            late = max(late, rec["sorties"][-1]["start"] - planned)
    return late


def _adopt(self: MissionRunner, task: asyncio.Future) -> None:
    now, reason, late = self._replan_meta
    try:
        result, wall = task.result()
    except FleetError as exc:
        self._event("warning", f"re-plan failed ({exc.message}); the plan stays as it was")
        return
    entry = {"t": round(now, 2), "reason": reason, "makespan_s": round(result.makespan, 1),
             "lower_bound_s": round(result.lower_bound, 1), "status": result.status,
             "solve_wall_s": round(wall, 2)}
    if late is not None:  # drift: only when it ends sooner than the old plan, pushed back
        old_end = self._plan_end + late
        entry["old_end_s"] = round(old_end, 1)
        if now + result.makespan >= old_end:
            self._drift_floor = late  # ask again only after another DRIFT s of lateness
            self.replans.append({**entry, "adopted": False})
            self._event("info", f"re-plan kept out: it ends at {now + result.makespan:.0f} s, "
                                f"the current plan at about {old_end:.0f} s")
            return
    pending = {j.chunk_id for j in self.allocator.pending()}
    plan = {c: (uav, now + start) for c, (uav, start) in result.plan_of_record().items()
            if c in pending}
    self.allocator.plan = plan
    self.allocator.plan_lands = result.landings()
    self._plan_end, self._drift_floor = now + result.makespan, 0.0
    # planned from the layer each chunk resumes at, part-printed or not
    self.allocator.planned_layer = {c: self.allocator.jobs[c].next_layer for c in plan}
    self.replans.append({**entry, "adopted": True, "chunks": len(plan),
                         "assignment": {str(c): u for c, (u, _) in sorted(plan.items())}})
    self._event("info", f"plan of record re-optimised ({result.status}): {len(plan)} chunk(s),"
                        f" the rest ends {result.makespan:.0f} s after t = {now:.0f} s")
    self._changed.set()


def _situation(self: MissionRunner) -> tuple[list[RemainingChunk], list[AvailableUav], float]:
    """The remaining chunks and the available fleet as the re-plan sees them (times from now).

    Busy times are estimates: a printing UAV is busy for its job's estimated duration, its
    way home and a service; a UAV flying home or being serviced for a service; one standing
    on its pad not full for a service."""
    now = self._now()
    service = self.mission.run.service_time
    jobs = self.allocator.jobs
    # a print under way ends, roughly, its job's estimated duration from now
    ends = {c: j.duration_s for c, j in jobs.items() if j.assigned_to is not None and not j.done}
    chunks = []
    for job in self.allocator.pending():
        chunk = self.chunks[job.chunk_id]
        path = chunk.path.from_layer(job.next_layer) if _part_printed(self, job) else chunk.path
        work = ChunkWork(job.chunk_id, job.order, tuple(job.depends_on), path, job.material_m3)
        release = max([ends[d] for d in job.depends_on if d in ends], default=0.0)
        chunks.append(RemainingChunk(work, release))
    specs = {f.name: f for f in fleet_from_mission(self.mission)}
    fleet = [AvailableUav(specs[u.name], _busy_for(self, u, jobs, service))
             for u in self.uavs.values()
             if u.record.state is not UavState.INACTIVE and not u.link_lost and not u.recall]
    return chunks, fleet, now


def _busy_for(self: MissionRunner, u: UavRuntime, jobs: dict[int, Job], service: float
              ) -> float:
    state = u.record.state
    if state is UavState.PRINTING and u.record.current_chunk in jobs:
        return jobs[u.record.current_chunk].duration_s + HOME_ESTIMATE + service
    if state is UavState.RETURNING:
        return HOME_ESTIMATE + service
    if state is UavState.SERVICING:
        return service
    return 0.0 if self.allocator.is_full(u.record) else service
