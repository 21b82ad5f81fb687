"""Re-optimising the plan of record in flight, when the flight has broken it.

With ``run.schedule = "optimised"`` the allocator follows the plan of record. When a UAV with
chunks still planned for it drops out of the print, or a chunk is handed back part-printed, the
allocator falls back on the reactive rules at once (nothing waits), and this module asks
:func:`..scheduling.replan.replan` for a new plan of the rest from the fleet as it is now. The
solve runs in a worker thread, so the pilots fly on meanwhile; the new plan is adopted as soon
as it is solved (for the chunks not given out in the meantime), logged, and listed in
``summary.json`` under ``replans``. A re-plan that fails leaves the reactive fallback in charge.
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


def _broken(self: MissionRunner) -> tuple[frozenset[str], frozenset[int]]:
    """What breaks the plan of record now: UAVs out of the print that still have planned
    chunks, and chunks handed back part-printed (waiting for anyone)."""
    plan = self.allocator.plan or {}
    pending = {j.chunk_id for j in self.allocator.pending()}
    out = frozenset(u.name for u in self.uavs.values()
                    if u.record.state is UavState.INACTIVE
                    and any(plan.get(c, ("",))[0] == u.name for c in pending))
    handed = frozenset(j.chunk_id for j in self.allocator.pending() if _part_printed(self, j))
    return out, handed


def _part_printed(self: MissionRunner, job: Job) -> bool:
    return job.next_layer > self.chunks[job.chunk_id].path.layers()[0]


def _maybe_replan(self: MissionRunner) -> None:
    """Start a re-plan when the plan of record is newly broken (called by the allocation
    loop); adopt a finished one."""
    if self.optimised is None or self.allocator.finished:
        return
    task = self._replan_task
    if task is not None:
        if not task.done():
            return
        self._replan_task = None
        _adopt(self, task)
    broken = _broken(self)
    if broken == BROKEN_NONE or broken == self._replan_key:
        return
    self._replan_key = broken
    chunks, fleet, now = _situation(self)
    if not chunks or not fleet:
        return
    reason = ", ".join([f"{n} out of the print" for n in sorted(broken[0])]
                       + [f"chunk {c} handed back" for c in sorted(broken[1])])
    settings = settings_from_mission(self.mission)
    limit = min(REPLAN_TIME, self.mission.run.optimiser_time)
    self._event("info", f"re-optimising the plan of record ({reason}): "
                        f"{len(chunks)} chunk(s), {len(fleet)} UAV(s)")
    started = time.monotonic()

    def solve() -> tuple:
        # one solver thread: the other core keeps the pilots flying
        return replan(chunks, fleet, settings, limit, workers=1), time.monotonic() - started

    self._replan_task = asyncio.ensure_future(asyncio.to_thread(solve))
    self._replan_meta = (now, reason)


def _adopt(self: MissionRunner, task: asyncio.Future) -> None:
    now, reason = self._replan_meta
    try:
        result, wall = task.result()
    except FleetError as exc:
        self._event("warning", f"re-plan failed ({exc.message}); the reactive rules go on")
        return
    pending = {j.chunk_id for j in self.allocator.pending()}
    plan = {c: (uav, now + start) for c, (uav, start) in result.plan_of_record().items()
            if c in pending}
    self.allocator.plan = plan
    jobs = self.allocator.jobs
    self.allocator.planned_layer = {c: jobs[c].next_layer for c in plan
                                    if _part_printed(self, jobs[c])}
    self.replans.append({"t": round(now, 2), "reason": reason, "chunks": len(plan),
                         "makespan_s": round(result.makespan, 1),
                         "lower_bound_s": round(result.lower_bound, 1),
                         "status": result.status, "solve_wall_s": round(wall, 2),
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
    printing = {j.chunk_id: j for j in jobs.values() if j.assigned_to is not None and not j.done}
    ends = {c: j.duration_s for c, j in printing.items()}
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
