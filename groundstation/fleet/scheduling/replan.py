"""Re-optimising the rest of a print when the flight has drifted from its plan of record.

The plan of record (:mod:`.optimised_plan`) is solved before take-off. When reality breaks it
(a UAV out of the print, a chunk handed back part-printed), the allocator falls back on the
reactive rules at once, and the runner asks this module for a new plan of the chunks still to
print, from the fleet as it is *now*:

* every chunk not printed and not being printed, a part-printed one from the layer it stopped
  at (its remaining path and material);
* a chunk resting on one still being printed is released at that print's estimated end;
* each UAV still in the print is ready to take off after its estimated busy time (the rest of
  its sortie, its way home and a service; a service if it stands on its pad not full).

The same constraint model then solves it (:func:`.optimiser.solve`, with ``release_s`` and
``ready_s``), for a short time limit. Times of the result count from *now*. Pure: no clock,
no I/O; the runner runs it off its event loop.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from .forecast import ChunkWork, FleetUav, ScheduleSettings
from .optimised_plan import build_problem
from .optimiser import OptimisedSchedule, solve

REPLAN_TIME = 5.0  # s of solver time for a re-plan (the fleet flies on meanwhile)


@dataclass(frozen=True)
class RemainingChunk:
    """A chunk still to print: its work from the layer it resumes at, and when it may start
    (s from now: the estimated end of supports still being printed)."""

    work: ChunkWork
    release_s: float = 0.0


@dataclass(frozen=True)
class AvailableUav:
    """A UAV still in the print and how soon (s from now) it can take off from its pad."""

    uav: FleetUav
    ready_s: float = 0.0


def replan(chunks: Sequence[RemainingChunk], fleet: Sequence[AvailableUav],
           settings: ScheduleSettings, time_limit: float = REPLAN_TIME, workers: int = 2
           ) -> OptimisedSchedule:
    """The optimised schedule of the remaining chunks on the available fleet (times from now).

    Dependencies on chunks outside ``chunks`` (printed, or being printed: their end is in the
    release) are dropped. Raises :class:`~groundstation.errors.FleetError` when no UAV left
    can print some chunk or no schedule was found.
    """
    ids = {c.work.chunk_id for c in chunks}
    work = [dataclasses.replace(c.work, depends_on=tuple(d for d in c.work.depends_on
                                                         if d in ids)) for c in chunks]
    problem, _ = build_problem(work, [a.uav for a in fleet], settings)
    release: Mapping[int, float] = {c.work.chunk_id: max(0.0, c.release_s) for c in chunks}
    ready = {a.uav.name: max(0.0, a.ready_s) for a in fleet}
    problem = dataclasses.replace(
        problem,
        tasks=tuple(dataclasses.replace(t, release_s=release[t.chunk_id]) for t in problem.tasks),
        vehicles=tuple(dataclasses.replace(v, ready_s=ready[v.name]) for v in problem.vehicles))
    # no polish: it is pure Python, and this solve runs in a thread beside the pilots
    return solve(problem, time_limit=time_limit, workers=workers,
                 bound_time=min(1.0, time_limit / 4), polish=0)
