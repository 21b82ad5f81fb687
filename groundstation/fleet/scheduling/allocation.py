"""Who prints which chunk next: the paper's reactive rule and a parallel variant.

Pure logic over small records, so it is tested without any vehicle. The runner calls
:meth:`Allocator.assign` whenever something changes (a UAV became idle, a chunk finished) and
acts on the returned assignments.

* ``sequential`` (the paper, Sec. "Task Allocation"): chunks in P_ord; an idle UAV gets the next
  chunk only while no other UAV is printing; each chunk is printed by exactly one UAV.
* ``parallel``: a chunk is ready once every chunk it rests on is printed; ready chunks go to idle
  UAVs, longest remaining dependency chain first (the critical path bounds the makespan, so it
  is started as early as possible), ties broken by P_ord.

Service (:meth:`Allocator.needs_service`): a UAV idle on its pad is serviced only when no job
would come to it, counting the jobs that become ready before a service would end; the caller
asks again for every idle UAV on a pad whenever something changes.

A UAV is eligible only with enough material for the chunk's remaining layers and enough battery
for its estimated duration above the reserve. A chunk no UAV could ever carry is reported at
once, not retried forever.

Optional extensions (all off by default):

* ``eta``: an estimate of when a UAV could start a job; of the UAVs that can carry it the
  soonest takes it (a UAV flying home next to the chunk beats a full one on a far pad).
* ``assign(fleet, soon=...)``: jobs whose last supports are about to finish are given out ahead
  (``Assignment.waits_for``), so the UAV is there when they end.

* ``conflicts``: a predicate ``(candidate, busy) -> bool`` where ``candidate`` is a sortie
  ``(chunk_id, start_layer, uav)`` and ``busy`` lists the sorties being flown in the same form.
  A UAV is not given a chunk whose working volume (print path and transit corridors)
  conflicts with a busy sortie's or with a UAV's in the air (see ``deconfliction.py``); in
  sequential mode the next chunk in order then waits (it is never skipped).
* ``partial``: a chunk larger than a full load (material or battery) is handed out in pieces:
  the sortie ends after the last layer the UAV can carry (``Assignment.end_layer``), and the
  rest is resumed from that layer by whoever comes next. Needs ``Job.layer_costs``.
* ``plan``: a plan of record (parallel mode), chunk id -> (UAV, planned start), e.g. the
  optimised schedule's (:mod:`.optimiser`). Each UAV takes only its own chunks, in planned
  order, each once it is ready (and passes the conflict check); the queue runs in planned
  order. Reactive fallback: a chunk whose planned UAV is out of the print (inactive), or that
  was handed back part-printed, goes to whoever can take it, by the rules above, until a
  re-plan (``planned_layer`` names the layer it planned a part-printed chunk from). With
  ``plan_lands`` (the chunks after which the plan lands) a UAV that a service would help
  (below :data:`SERVICED`) takes its next planned chunk only with the load and battery for
  its planned run from there, else it is serviced first, as the plan's own landing was.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Collection, Iterable, Sequence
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
    # (layer, material m^3, duration s) of every layer, increasing; optional (partial sorties)
    layer_costs: tuple[tuple[int, float, float], ...] = ()

    def remaining_costs(self) -> list[tuple[int, float, float]]:
        """Layer costs from ``next_layer`` on."""
        return [c for c in self.layer_costs if c[0] >= self.next_layer]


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
    end_layer: int | None = None  # planned stop before this layer (partial sortie); None: all
    # supports still being printed when it was given out (``assign(soon=...)``): the UAV may fly
    # there but starts printing only once these are done
    waits_for: tuple[int, ...] = ()


SERVICED = 0.95  # battery and material fractions above which a service would add nothing

Sortie = tuple[int, int, str]  # chunk_id, start_layer, uav name
ConflictPredicate = Callable[[Sortie, Sequence[Sortie]], bool]
EtaEstimate = Callable[[UavRecord, Job], float]


@dataclass
class Allocator:
    """Hands chunks to UAVs; see the module docstring for the rules."""

    jobs: dict[int, Job]
    policy: str = "sequential"
    battery_reserve: float = 0.25
    history: list[Assignment] = field(default_factory=list)
    conflicts: ConflictPredicate | None = None
    partial: bool = False
    # estimated time (s) until the UAV could start printing the job; with it, of the UAVs that
    # can carry a job the soonest there takes it (ties: the fullest), else the fullest
    eta: EtaEstimate | None = None
    plan: dict[int, tuple[str, float]] | None = None  # plan of record (see the docstring)
    # the layer a plan entry was made from, for chunks a re-plan took up part-printed (else
    # an entry plans the whole chunk, and a chunk handed back part-printed is anyone's)
    planned_layer: dict[int, int] = field(default_factory=dict)
    # the chunks after which the plan of record lands (None: the plan does not say). With it
    # a UAV below SERVICED takes its next planned chunk only with the material and battery
    # for its planned run from there (:meth:`carries_planned_run`)
    plan_lands: frozenset[int] | None = None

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
        return self._carries(uav, job.material_m3, job.duration_s)

    def _carries(self, uav: UavRecord, material_m3: float, duration_s: float) -> bool:
        """``material_m3`` of material on board, and the battery above the reserve after
        ``duration_s`` of printing."""
        battery_after = uav.battery_fraction - uav.battery_drain_per_s * duration_s
        return uav.material_m3 >= material_m3 and battery_after >= self.battery_reserve

    def impossible(self, fleet: Iterable[UavRecord]) -> list[Job]:
        """Jobs that even a freshly serviced UAV of this fleet could not print in one sortie
        (with ``partial``: jobs with a single layer no such UAV could print)."""
        fleet = list(fleet)
        capacity = max((u.material_capacity_m3 for u in fleet), default=0.0)
        if self.partial:
            return [j for j in self.jobs.values() if not j.done and j.layer_costs
                    and max(c[1] for c in j.remaining_costs()) > capacity]
        return [j for j in self.jobs.values() if not j.done and j.material_m3 > capacity]

    def carry_until(self, uav: UavRecord, job: Job) -> int | None:
        """First layer of ``job`` the UAV cannot carry with its material and battery; None if
        it cannot print even the first remaining layer, ``job`` end if it carries them all."""
        material, battery = uav.material_m3, uav.battery_fraction
        costs = job.remaining_costs()
        for i, (layer, m, d) in enumerate(costs):
            material -= m
            battery -= uav.battery_drain_per_s * d
            if material < 0 or battery < self.battery_reserve:
                return None if i == 0 else layer
        return costs[-1][0] + 1 if costs else None

    def _fresh_could_carry(self, fleet: Sequence[UavRecord], job: Job) -> bool:
        """Whether a fully loaded and charged UAV of the fleet could print all of ``job``."""
        for u in fleet:
            if u.state is UavState.INACTIVE:
                continue
            fresh = UavRecord(u.name, material_m3=u.material_capacity_m3,
                              material_capacity_m3=u.material_capacity_m3,
                              battery_drain_per_s=u.battery_drain_per_s)
            if self.can_carry(fresh, job):
                return True
        return False

    def busy(self) -> list[Sortie]:
        """``(chunk_id, start_layer, uav)`` of the sorties being printed."""
        return [(j.chunk_id, j.next_layer, j.assigned_to) for j in self.jobs.values()
                if j.assigned_to is not None and not j.done]

    def interrupt_at(self, chunk_id: int, next_layer: int) -> None:
        """:meth:`interrupt` with the rest's material and duration taken from its layer costs."""
        job = self.jobs[chunk_id]
        rest = [c for c in job.layer_costs if c[0] >= next_layer]
        self.interrupt(chunk_id, next_layer, sum(c[1] for c in rest), sum(c[2] for c in rest))

    def chain(self, chunk_id: int) -> float:
        """Length (s) of the longest dependency chain starting at this chunk: its priority."""
        return self._chain[chunk_id]

    @staticmethod
    def as_good_as_fresh(uav: UavRecord) -> bool:
        """Battery and material above :data:`SERVICED`: the crew would not touch it."""
        return (uav.battery_fraction >= SERVICED
                and uav.material_m3 >= SERVICED * uav.material_capacity_m3)

    def is_full(self, uav: UavRecord) -> bool:
        """Full load and full battery: a service would add nothing."""
        return uav.material_m3 >= uav.material_capacity_m3 - 1e-12 and uav.battery_fraction >= 1.0

    def _queue(self, soon: Collection[int] = ()) -> list[Job]:
        """Jobs that can start now, or once the chunks in ``soon`` are printed, best first."""
        if self.policy == "sequential":
            # the paper: strictly the next chunk in P_ord, once the current one is done
            nxt = self.pending()[:1]
            return [j for j in nxt if all(self.jobs[d].done or d in soon
                                          for d in j.depends_on if d in self.jobs)]
        soon = set(soon)
        queue = [j for j in self.pending()
                 if all(self.jobs[d].done or d in soon for d in j.depends_on if d in self.jobs)]
        if self.plan is not None:
            return sorted(queue, key=lambda j: (self._planned(j)[1], j.order))
        return sorted(queue, key=lambda j: (-self._chain[j.chunk_id], j.order))

    def _planned(self, job: Job) -> tuple[str | None, float]:
        """(planned UAV, planned start) of a job; (None, inf) when the plan has no say: not in
        it, or handed back part-printed (then it is anyone's)."""
        entry = (self.plan or {}).get(job.chunk_id)
        first = job.layer_costs[0][0] if job.layer_costs else 0
        if entry is None or (job.next_layer > first
                             and self.planned_layer.get(job.chunk_id) != job.next_layer):
            return None, float("inf")
        return entry

    def planned_next(self, uav: str) -> Job | None:
        """The UAV's next chunk in the plan of record (not done, not being printed)."""
        mine = [j for j in self.pending() if self._planned(j)[0] == uav]
        return min(mine, key=lambda j: self._planned(j)[1]) if mine else None

    def _plan_allows(self, job: Job, uav: UavRecord, fleet: Sequence[UavRecord]) -> bool:
        """With a plan of record: the job is this UAV's next planned one, or its planned UAV
        is out of the print (reactive fallback), or the plan has no say."""
        if self.plan is None:
            return True
        owner = self._planned(job)[0]
        if owner is None:
            return True
        out = {u.name for u in fleet if u.state is UavState.INACTIVE}
        if owner in out or all(u.name != owner for u in fleet):
            return True
        nxt = self.planned_next(owner)
        # one the crew would not service takes its run as it is (else it would wait for ever)
        return (owner == uav.name and nxt is not None and nxt.chunk_id == job.chunk_id
                and (self.as_good_as_fresh(uav) or self.carries_planned_run(uav, job)))

    def planned_run(self, uav: str, job: Job) -> list[Job]:
        """The chunks the plan of record has ``uav`` print straight on from ``job``, ``job``
        first, up to the one after which it lands (:attr:`plan_lands`); just ``job`` when
        the plan does not say."""
        if self.plan_lands is None:
            return [job]
        mine = sorted((j for j in self.pending() if self._planned(j)[0] == uav),
                      key=lambda j: self._planned(j)[1])
        run: list[Job] = []
        for j in mine[next((i for i, j in enumerate(mine) if j is job), len(mine)):]:
            run.append(j)
            if j.chunk_id in self.plan_lands:
                break
        return run or [job]

    def carries_planned_run(self, uav: UavRecord, job: Job) -> bool:
        """Material and battery (above the reserve) for the UAV's planned run from ``job``
        (:meth:`planned_run`). Why: the plan's sortie lands where its load ends, so a UAV
        that would take the run's first chunk on a part-used load (on its pad, or called
        away on its way home) runs dry one chunk in and lands where the plan did not, the
        chunks after it on that UAV all late. The schedule model services every landing;
        so does a UAV that cannot carry its run (the pavilion with four UAVs, forecast
        following its 3920 s plan: 4142 s without this rule, 3995 s with it)."""
        run = self.planned_run(uav.name, job)
        # less a rounding slack: a sum of loads that fill the UAV exactly
        return self._carries(uav, sum(j.material_m3 for j in run) - 1e-12,
                             sum(j.duration_s for j in run))

    def _taker(self, job: Job, free: Sequence[UavRecord], fleet: Sequence[UavRecord]
               ) -> tuple[UavRecord, int | None] | None:
        """Which of ``free`` takes ``job`` (and the partial sortie's end layer), if any."""
        free = [u for u in free if self._plan_allows(job, u, fleet)]
        candidates = [u for u in free if self.can_carry(u, job)]
        if candidates:
            # the fullest UAV takes it: it keeps the others' loads for the chunks that follow;
            # with an ETA estimate the one that can start soonest (critical chains wait least)
            eta = self.eta
            if eta is not None and len(candidates) > 1:
                return min(candidates, key=lambda u: (eta(u, job), -u.material_m3,
                                                      -u.battery_fraction)), None
            return max(candidates, key=lambda u: (u.material_m3, u.battery_fraction)), None
        if self.partial and job.layer_costs and not self._fresh_could_carry(fleet, job):
            # too big for any full load: the UAV that reaches furthest prints what it can carry
            reach = {u.name: self.carry_until(u, job) for u in free}
            able = [u for u in free if reach[u.name] is not None]
            if able:
                best = max(able, key=lambda u: (reach[u.name], u.material_m3))
                return best, reach[best.name]
        return None

    def needs_service(self, uav: UavRecord, fleet: Sequence[UavRecord] = (),
                      soon: Collection[int] = ()) -> bool:
        """Whether a UAV standing idle on its pad should be serviced now rather than wait.

        It waits (False) while some job would come to it: the jobs that are ready now, or that
        will be once the chunks in ``soon`` are printed (the caller's forecast of the busy chunks
        that finish before a service started now would end), are handed out in priority order to
        the idle UAVs of ``fleet`` plus this one, as :meth:`assign` would (conflicts ignored);
        if this UAV receives one it waits. Otherwise it is serviced (True), unless a service
        would add nothing (full load, full battery) or nothing is left to print. Call it for
        every idle UAV on a pad whenever the situation changes, not only when it lands.
        """
        if self.is_full(uav) or not self.pending():
            return False
        free = [u for u in fleet if u.state is UavState.IDLE and u.name != uav.name] + [uav]
        everyone = list(fleet) if any(u.name == uav.name for u in fleet) else [*fleet, uav]
        for job in self._queue(soon):
            taken = self._taker(job, free, everyone)
            if taken is None:
                continue
            if taken[0].name == uav.name:
                return False
            free.remove(taken[0])
        return True

    # -- decisions -------------------------------------------------------------------------------
    def assign(self, fleet: Sequence[UavRecord], soon: Collection[int] = ()) -> list[Assignment]:
        """New assignments for the current situation (possibly none).

        ``soon`` (parallel mode): chunks being printed that are expected to end shortly. A job
        whose unfinished supports are all among them may be given out ahead, so its UAV is there
        when they end; such an assignment lists them in ``waits_for``, and the caller must not
        start printing before they are complete. The conflict predicate sees it as any other
        candidate (it can tell from ``jobs`` which supports the candidate still waits for).
        """
        idle = [u for u in fleet if u.state is UavState.IDLE]
        printing = [u for u in fleet if u.state is UavState.PRINTING]
        out: list[Assignment] = []
        if self.policy == "sequential" and (printing or not idle):
            return out
        busy = self.busy()
        for job in self._queue(soon if self.policy == "parallel" else ()):
            if not idle:
                break
            free = idle
            if self.conflicts is not None:
                free = [u for u in idle
                        if not self.conflicts((job.chunk_id, job.next_layer, u.name), busy)]
            taken = self._taker(job, free, fleet)
            if taken is None:
                continue
            uav, end_layer = taken
            idle.remove(uav)
            start = job.next_layer
            out.append(self._give(uav, job, end_layer))
            busy.append((job.chunk_id, start, uav.name))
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
    def waiting_for(self, job: Job) -> tuple[int, ...]:
        """The job's supports not printed yet."""
        return tuple(d for d in job.depends_on if d in self.jobs and not self.jobs[d].done)

    def _give(self, uav: UavRecord, job: Job, end_layer: int | None = None) -> Assignment:
        job.assigned_to = uav.name
        uav.state = UavState.PRINTING
        uav.current_chunk = job.chunk_id
        a = Assignment(uav.name, job.chunk_id, job.next_layer, end_layer, self.waiting_for(job))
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
