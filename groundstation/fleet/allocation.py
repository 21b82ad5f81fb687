"""Who prints which chunk next: the paper's reactive rule and a parallel variant.

Pure logic over small records, so it is tested without any vehicle. The runner calls
:meth:`Allocator.assign` whenever something changes (a UAV became idle, a chunk finished) and
acts on the returned assignments.

* ``sequential`` (the paper, Sec. "Task Allocation"): chunks in P_ord; an idle UAV gets the next
  chunk only while no other UAV is printing; each chunk is printed by exactly one UAV.
* ``parallel``: a chunk is ready once every chunk it rests on is printed; ready chunks go to idle
  UAVs, longest remaining dependency chain first (the critical path bounds the makespan, so it
  is started as early as possible), ties broken by P_ord.

A UAV is eligible only with enough material for the chunk's remaining layers and enough battery
for its estimated duration above the reserve. A chunk no UAV could ever carry is reported at
once, not retried forever.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache


class UavState(enum.Enum):
    IDLE = "idle"  # in the air or on the pad, ready for a chunk
    PRINTING = "printing"
    RETURNING = "returning"  # flying home (done, low battery or material, aborted)
    SERVICING = "servicing"  # landed at base, battery and material being renewed
    INACTIVE = "inactive"  # out of the print (failed, lost, or nothing left to do)


@dataclass
class Job:
    """A chunk to print, or the rest of one (``next_layer`` > 0 after a hand-over)."""

    chunk_id: int
    order: int
    depends_on: tuple[int, ...]
    material_m3: float  # for the remaining layers
    duration_s: float  # estimated flight time for the remaining layers
    layers: int
    next_layer: int = 0
    done: bool = False
    assigned_to: str | None = None


@dataclass
class UavRecord:
    """What the allocator needs to know about one UAV."""

    name: str
    state: UavState = UavState.IDLE
    material_m3: float = 0.0
    material_capacity_m3: float = 0.0
    battery_fraction: float = 1.0
    battery_drain_per_s: float = 1.0 / 900.0  # estimate, refined from telemetry by the runner
    current_chunk: int | None = None


@dataclass(frozen=True)
class Assignment:
    uav: str
    chunk_id: int
    start_layer: int


@dataclass
class Allocator:
    """Hands chunks to UAVs; see the module docstring for the rules."""

    jobs: dict[int, Job]
    policy: str = "sequential"
    battery_reserve: float = 0.25
    history: list[Assignment] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.policy not in ("sequential", "parallel"):
            raise ValueError(f"unknown allocation policy {self.policy!r}")
        self._chain = self._critical_chains()

    # -- queries ---------------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return all(j.done for j in self.jobs.values())

    def pending(self) -> list[Job]:
        """Jobs not done and not being printed, in P_ord."""
        return sorted((j for j in self.jobs.values() if not j.done and j.assigned_to is None),
                      key=lambda j: j.order)

    def ready(self) -> list[Job]:
        """Pending jobs whose supports are all printed."""
        return [j for j in self.pending()
                if all(self.jobs[d].done for d in j.depends_on if d in self.jobs)]

    def can_carry(self, uav: UavRecord, job: Job) -> bool:
        """Enough material and battery (above the reserve) for the job's remaining layers."""
        battery_after = uav.battery_fraction - uav.battery_drain_per_s * job.duration_s
        return uav.material_m3 >= job.material_m3 and battery_after >= self.battery_reserve

    def impossible(self, fleet: Iterable[UavRecord]) -> list[Job]:
        """Jobs that even a freshly serviced UAV of this fleet could not print in one sortie."""
        fleet = list(fleet)
        capacity = max((u.material_capacity_m3 for u in fleet), default=0.0)
        return [j for j in self.jobs.values() if not j.done and j.material_m3 > capacity]

    # -- decisions -------------------------------------------------------------------------------
    def assign(self, fleet: Sequence[UavRecord]) -> list[Assignment]:
        """New assignments for the current situation (possibly none)."""
        idle = [u for u in fleet if u.state is UavState.IDLE]
        printing = [u for u in fleet if u.state is UavState.PRINTING]
        out: list[Assignment] = []
        if self.policy == "sequential":
            if printing or not idle:
                return out
            queue = self.pending()[:1]  # the paper: strictly the next chunk in P_ord
            queue = [j for j in queue if all(self.jobs[d].done for d in j.depends_on
                                             if d in self.jobs)]
        else:
            queue = sorted(self.ready(), key=lambda j: (-self._chain[j.chunk_id], j.order))
        for job in queue:
            candidates = [u for u in idle if self.can_carry(u, job)]
            if not candidates:
                continue
            # the fullest UAV takes it: it keeps the others' loads for the chunks that follow
            uav = max(candidates, key=lambda u: (u.material_m3, u.battery_fraction))
            idle.remove(uav)
            out.append(self._give(uav, job))
            if self.policy == "sequential":
                break
        return out

    def complete(self, chunk_id: int) -> None:
        """The chunk is fully printed."""
        job = self.jobs[chunk_id]
        job.done, job.assigned_to = True, None

    def interrupt(self, chunk_id: int, next_layer: int, material_m3: float,
                  duration_s: float) -> None:
        """The chunk stopped after ``next_layer - 1``; what remains goes back to the queue."""
        job = self.jobs[chunk_id]
        job.assigned_to = None
        job.next_layer = next_layer
        job.material_m3 = material_m3
        job.duration_s = duration_s

    # -- internals -------------------------------------------------------------------------------
    def _give(self, uav: UavRecord, job: Job) -> Assignment:
        job.assigned_to = uav.name
        uav.state = UavState.PRINTING
        uav.current_chunk = job.chunk_id
        a = Assignment(uav.name, job.chunk_id, job.next_layer)
        self.history.append(a)
        return a

    def _critical_chains(self) -> dict[int, float]:
        """Longest duration of any chain of chunks that rest on this one, itself included."""
        dependants: dict[int, list[int]] = {i: [] for i in self.jobs}
        for job in self.jobs.values():
            for d in job.depends_on:
                if d in dependants:
                    dependants[d].append(job.chunk_id)

        @cache
        def chain(i: int) -> float:
            return self.jobs[i].duration_s + max((chain(k) for k in dependants[i]), default=0.0)

        return {i: chain(i) for i in self.jobs}
