"""The expected schedule of a print: a simulation of the fleet flying the plan.

Inputs are the plan's chunks with their sliced timed paths, the fleet (bases, material loads,
battery endurance) and the run settings (allocation policy, separation, battery reserve, service
time at the base, transit speed). It is the fleet policy (:mod:`.policy`: allocation, the live
hold rule and its deadlock rule, service decisions, transit geometry, battery and timing
models) driven by a simulated clock and simulated vehicles; the runner drives the same policy
with the real links, so the forecast also shows the waits deconfliction costs in flight.

Time advances in fixed steps (``step``, 0.5 s by default). Each step every flying UAV moves along
its current leg unless the live rule tells it to hold; a leg ending is an event (chunk done or
stopped at a layer, UAV home, service over) after which the allocator is asked again. A
``Slowdown`` makes one UAV progress slower than planned for a while (a stand-in for drift,
wind or a slow extruder) to show that the wait rule keeps the separation.

Sorties (see ``sortie_space.py``): climb at the pad to the UAV's own altitude, cross to above
the chunk, descend, print, climb out, cross home. A UAV on its way home is idle for the
allocator and may be sent straight to its next chunk. On the pad it is serviced
(``service_time``: battery swap and material refill) only when no job is coming to it
(:meth:`Allocator.needs_service`). A chunk larger than a full load is printed in several sorties
that hand over at a layer boundary.

Deconfliction: before a chunk is given out (in both modes: in sequential mode the next UAV waits
for the one flying home), the candidate sortie and every UAV in flight are forecast at their
planned pace and must keep ``separation + live_margin`` even if either runs ``plan_slack`` s
early or late (:func:`deconfliction.tracks_clearance`); the allocator asks again every
``dispatch_period``, so a chunk refused now goes out once it fits.
Each step the live rule (:meth:`FleetPolicy.decide_live`, parallel mode only, as in flight)
keeps the separation whatever the drift: priority to printing UAVs, then UAVs at their own
altitude, then those in a column (:func:`policy.live_priority`); a lower UAV in a higher one's
way backs off along its path, a UAV held for ``BACK_OFF_AFTER`` gives way to all, and when
every UAV holds the policy's deadlock rule lets one move. ``stall_limit`` s without any motion
is still reported (a :class:`FleetError`), never run out silently.

Pure and deterministic: no clock, no randomness, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ...errors import FleetError
from ..flight.legs import PolylinePath
from .allocation import Allocator, Assignment, Job, Sortie, UavRecord, UavState
from .deconfliction import LiveUav, UavShape, evenly_resampled, min_separation
from .policy import (
    DISPATCH_PERIOD,
    FORECAST_STEP,
    LANDING_OVERHEAD,
    LIVE_MARGIN,
    LOOKAHEAD,
    PLAN_SLACK,
    TAKEOFF_OVERHEAD,
    TRANSIT_ACCEL,
    TRANSIT_SPEED,
    FleetPolicy,
    TransitModel,
    endurance_s,
    live_priority,
    print_started,
    shape_from_mission,
    stretch,
    vertical_motion,
)
from .sortie_space import ChunkPaths, SortieSpace


@dataclass(frozen=True)
class ChunkWork:
    """One chunk as the scheduler sees it: supports, print order and its timed UAV path."""

    chunk_id: int
    order: int
    depends_on: tuple[int, ...]
    path: object  # the slicer's TimedPath (duration, sample, layer_at, layers, from_layer)
    material_m3: float


@dataclass(frozen=True)
class FleetUav:
    """One UAV of the fleet: its pad, material load and battery endurance in flight."""

    name: str
    base: tuple[float, float, float]
    material_m3: float
    endurance_s: float


@dataclass(frozen=True)
class ScheduleSettings:
    """How the simulated fleet flies (SI units)."""

    policy: str = "parallel"
    separation: float = 1.0
    battery_reserve: float = 0.25
    service_time: float = 30.0  # battery swap and material refill at the base (s)
    transit_speed: float = TRANSIT_SPEED
    transit_accel: float = TRANSIT_ACCEL
    step: float = 0.5  # simulation step (s)
    lookahead: float = LOOKAHEAD  # stretch of reference checked by the live rule each step (s)
    shape: UavShape = field(default_factory=UavShape)
    deconflict: bool = True  # live wait rule and working-volume check in parallel mode
    volume_check: bool = True  # the allocator's working-volume check (with deconflict)
    max_time: float = 48 * 3600.0  # give up (a fleet that cannot finish)
    live_margin: float = LIVE_MARGIN  # the live rule keeps separation + this (m)
    # a chunk whose supports end within this may be given out ahead (s); 0: off, the default,
    # because a UAV hovering above a chunk can block the climb-out of the one printing below
    stage_ahead: float = 0.0
    stall_limit: float = 600.0  # no UAV moved for this long: a deadlock, reported (s)
    plan_slack: float = PLAN_SLACK  # the forecast check allows this much drift either way (s)
    forecast_step: float = FORECAST_STEP  # time between forecast samples (s)
    dispatch_period: float = DISPATCH_PERIOD  # the allocator is asked at least this often (s)
    takeoff_overhead: float = TAKEOFF_OVERHEAD  # s a sortie from the pad takes beyond transit
    landing_overhead: float = LANDING_OVERHEAD  # s on the pad before a landed UAV is ready

    def fleet_policy(self) -> FleetPolicy:
        """The fleet policy these settings describe (the forecast's and the optimiser's)."""
        return FleetPolicy(self.policy, self.separation, self.shape,
                           TransitModel(self.transit_speed, self.transit_accel),
                           self.live_margin, self.lookahead, self.takeoff_overhead,
                           self.landing_overhead)


@dataclass(frozen=True)
class Slowdown:
    """Between ``start`` and ``end`` (s) the named UAV progresses at ``factor`` x the plan."""

    uav: str
    start: float
    end: float
    factor: float


@dataclass
class SortieRecord:
    """One print sortie: who printed which layers of which chunk, and when."""

    chunk_id: int
    uav: str
    start: float  # print path started (s)
    end: float  # print path ended (s)
    start_layer: int
    end_layer: int  # first layer not printed by this sortie
    layers: list[int]
    takeoff: float = 0.0  # left the base (or the hover point) for this sortie
    home: float = 0.0  # back at the base


@dataclass
class Schedule:
    """The outcome: sorties, services, waits, the flown tracks and the figures."""

    policy: str
    sorties: list[SortieRecord]
    services: list[tuple[str, float, float]]  # uav, start, end
    waits: dict[str, float]  # s spent holding for deconfliction, per UAV
    tracks: dict[str, tuple[np.ndarray, np.ndarray]]  # uav -> (t, body positions) in flight
    makespan: float
    uavs: list[str]
    shape: UavShape
    stage_waits: dict[str, float] = field(default_factory=dict)  # s above a chunk, per UAV
    optimised: object | None = None  # the optimised schedule it followed (optimiser.py), if any
    note: str | None = None  # what the forecast could not do as asked (forecast_output.py)
    record_source: str | None = None  # where its plan of record came from (plan_record_store)
    step_asides: list[tuple[str, float, int]] = field(default_factory=list)  # uav, t, chunk

    def table(self) -> list[dict]:
        """Rows chunk, UAV, start, end, layers (one per sortie, in start order)."""
        return [{"chunk": s.chunk_id, "uav": s.uav, "start_s": round(s.start, 1),
                 "end_s": round(s.end, 1), "start_layer": s.start_layer,
                 "end_layer": s.end_layer, "layers": len(s.layers)}
                for s in sorted(self.sorties, key=lambda s: (s.start, s.uav))]

    def utilisation(self) -> float:
        """Share of the fleet's time (makespan x UAVs) spent printing."""
        busy = sum(s.end - s.start for s in self.sorties)
        return busy / (self.makespan * len(self.uavs)) if self.makespan > 0 else 0.0

    def min_separation(self) -> float:
        """Smallest clearance between two flying UAVs over the whole schedule (m)."""
        return min_separation(self.tracks, self.shape)

    def figures(self) -> dict:
        return {"makespan_s": round(self.makespan, 1), "sorties": len(self.sorties),
                "services": len(self.services), "utilisation": round(self.utilisation(), 3),
                "wait_s": round(sum(self.waits.values()), 1),
                "stage_wait_s": round(sum(self.stage_waits.values()), 1),
                "step_asides": len(self.step_asides)}


# -- helpers over timed paths ---------------------------------------------------------------------
def layer_costs(path: object, material_m3: float) -> tuple[tuple[int, float, float], ...]:
    """(layer, material, duration) per printed layer of a timed path.

    Material is shared in proportion to extruding time (constant print speed and bead section);
    a layer's duration is the time the path spends on it (approach included).
    """
    t = np.asarray(path.t)
    dt = np.diff(t)
    layer = np.asarray(path.layer)[:-1]
    on = np.asarray(path.extrude)[:-1]
    layers = path.layers()
    ext = np.array([dt[(layer == k) & on].sum() for k in layers])
    dur = np.array([dt[layer == k].sum() for k in layers])
    share = ext / ext.sum() if ext.sum() > 0 else np.full(len(layers), 1.0 / max(1, len(layers)))
    return tuple((int(k), float(material_m3 * s), float(d))
                 for k, s, d in zip(layers, share, dur))


def stop_time(path: object, end_layer: int | None) -> float:
    """Time on ``path`` at which layer ``end_layer`` would start (the path's end if None)."""
    if end_layer is None:
        return float(path.duration)
    t = np.asarray(path.t)
    later = np.flatnonzero((np.asarray(path.layer) >= end_layer) & np.asarray(path.extrude))
    return float(t[later[0]]) if len(later) else float(path.duration)


@dataclass
class _Leg:
    # "out" (to the staging point), "stage", "descend", "print", "home"; "aside", "refuge"
    # and "rejoin": a printer stepping aside, up and over its pad, waiting there, and back to
    # where it stopped (policy.step_aside)
    kind: str
    path: object
    end: float  # duration flown on this path (a partial print stops early)
    chunk_id: int | None = None
    assignment: Assignment | None = None
    priority: float = 0.0  # the chunk's critical chain (-1 on the way home)
    s: float = 0.0  # progress along the path (s)
    held: float = 0.0  # s held in a row by the live rule
    furthest: float = 0.0  # furthest progress so far: backing off and coming back is no motion
    stalled: float = 0.0  # s in a row without new ground (the step-aside rule's measure)
    _at: tuple[float, np.ndarray] | None = field(default=None, repr=False)

    def position(self) -> np.ndarray:
        """Where the leg has the UAV now (asked several times a step: kept until it moves)."""
        s = min(self.s, self.end)
        if self._at is None or self._at[0] != s:
            self._at = (s, self.path.sample(np.array([s]))[0][0])
        return self._at[1]


@dataclass
class _Uav:
    spec: FleetUav
    record: UavRecord
    index: int
    legs: list[_Leg] = field(default_factory=list)
    # the transit flown out to the staging point: the way back of a UAV staged there or at
    # the top of its descent (in flight out, stage and descent are one leg)
    came_by: _Leg | None = None
    service_until: float | None = None
    sortie: SortieRecord | None = None
    t_log: list[float] = field(default_factory=list)
    p_log: list[np.ndarray] = field(default_factory=list)
    aside_since: float | None = None  # stepped aside then, and not back yet

    def rejoin_key(self) -> tuple[float, str] | None:
        """(when it stepped aside, name) while it waits over its pad to rejoin, else None."""
        waiting = bool(self.legs) and self.legs[0].kind == "refuge" and self.aside_since is not None
        return (float(self.aside_since), self.name) if waiting else None

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def base(self) -> np.ndarray:
        return np.asarray(self.spec.base, dtype=float)

    def position(self) -> np.ndarray:
        return self.legs[0].position() if self.legs else self.base


class ScheduleSimulation:
    """Simulates the print; see the module docstring. ``run()`` once."""

    def __init__(self, chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav],
                 settings: ScheduleSettings = ScheduleSettings(),
                 slowdowns: Sequence[Slowdown] = (),
                 plan: dict[int, tuple[str, float]] | None = None,
                 plan_lands: frozenset[int] | None = None) -> None:
        if not fleet:
            raise FleetError("the schedule needs at least one UAV")
        if not chunks:
            raise FleetError("the schedule needs at least one chunk")
        self.settings = settings
        self.slowdowns = list(slowdowns)
        self.chunks = {c.chunk_id: c for c in chunks}
        self.paths = ChunkPaths({c.chunk_id: c.path for c in chunks})
        self.policy = settings.fleet_policy()
        self.space = SortieSpace(self.paths, [u.name for u in fleet], self.policy)
        # fastest any UAV flies: transits or a print path (the live rule's broad phase)
        self._max_speed = max([settings.transit_speed] + [
            float(np.linalg.norm(np.asarray(c.path.v), axis=1).max()) for c in chunks
            if len(np.asarray(c.path.v))])
        jobs = {c.chunk_id: Job(c.chunk_id, c.order, tuple(c.depends_on), c.material_m3,
                                float(c.path.duration), len(c.path.layers()),
                                next_layer=c.path.layers()[0],
                                layer_costs=layer_costs(c.path, c.material_m3))
                for c in chunks}
        self.uavs = [_Uav(u, UavRecord(u.name, material_m3=u.material_m3,
                                       material_capacity_m3=u.material_m3,
                                       battery_drain_per_s=1.0 / u.endurance_s), i)
                     for i, u in enumerate(fleet)]
        self._by_name = {u.name: u for u in self.uavs}
        parallel = settings.policy == "parallel"
        self.checked = settings.deconflict and settings.volume_check
        # (UAV, chunk it was given this round and does not fly yet, or None) -> its forecast
        self._forecasts: dict[tuple[str, int | None], tuple[np.ndarray, np.ndarray]] = {}
        self._tracks: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}  # _candidate_track's
        self._changed = True
        self._last_dispatch = -math.inf
        self.allocator = Allocator(jobs, policy=settings.policy,
                                   battery_reserve=settings.battery_reserve,
                                   conflicts=self._conflicts if self.checked else None,
                                   partial=True, eta=self._eta if parallel else None,
                                   plan=plan if parallel else None,
                                   plan_lands=plan_lands if parallel and plan else None)
        impossible = self.allocator.impossible([u.record for u in self.uavs])
        if impossible:
            ids = ", ".join(str(j.chunk_id) for j in impossible)
            raise FleetError(f"no UAV of the fleet can carry a layer of chunk(s) {ids}")
        self.t = 0.0
        self.sorties: list[SortieRecord] = []
        self.services: list[tuple[str, float, float]] = []
        self.waits = {u.name: 0.0 for u in self.uavs}
        self.stage_waits = {u.name: 0.0 for u in self.uavs}
        self.step_asides: list[tuple[str, float, int]] = []
        self._still_since = 0.0

    # -- what the allocator asks -----------------------------------------------------------------
    def _eta(self, record: UavRecord, job: Job) -> float:
        u = self._by_name[record.name]
        return self.space.eta(u.name, u.position(), job.chunk_id, job.next_layer)

    def _conflicts(self, candidate: Sortie, busy: Sequence[Sortie]) -> bool:
        """Whether the candidate sortie, flown from now at the planned pace, would come within
        the check distance of any UAV in flight at its forecast pace, allowing either to run
        ``plan_slack`` s early or late (a check in space and time: two sorties over the same
        wall may overlap in time if they are never there together)."""
        chunk_id, start_layer, name = candidate
        mine = self._candidate_track(chunk_id, start_layer, name)
        st = self.settings
        given = {o: (c, k) for c, k, o in busy}  # includes those given out in this same round
        for other in self.uavs:
            if other.name == name:
                continue
            # keyed by what the UAV is going to fly: a UAV given a chunk earlier in this
            # round is still on its old legs (its way home), and its forecast of those would
            # let a neighbour's sortie through that its new one meets (the pavilion: a
            # printer stepped aside for 290 s, 2026-12-25)
            chunk = given.get(other.name, (None, 0))[0]
            to_fly = (chunk if chunk is not None and not any(
                leg.kind == "print" and leg.chunk_id == chunk for leg in other.legs) else None)
            theirs = self._forecasts.get((other.name, to_fly))
            if theirs is None:
                legs = (other.legs if to_fly is None else
                        self._planned_legs(*given[other.name], other.name))
                if not legs:
                    continue
                theirs = self._forecasts[(other.name, to_fly)] = self._forecast(other, legs)
            if self.policy.tracks_conflict(mine, theirs, st.plan_slack):
                return True
        return False

    def _candidate_track(self, chunk_id: int, start_layer: int, name: str
                         ) -> tuple[np.ndarray, np.ndarray]:
        """The forecast track of ``name`` flying the chunk if given it now (even time grid).

        A UAV waiting on its pad is asked about the same chunks at every dispatch, and its
        track only moves in time: tracks are kept relative to now, keyed by everything they
        depend on (where the UAV is, how far its load and battery carry it, how long it would
        wait above the chunk for its supports)."""
        u = self._by_name[name]
        job = self.allocator.jobs[chunk_id]
        end_layer = None if self.allocator.can_carry(u.record, job) else \
            self.allocator.carry_until(u.record, job)
        wait = self._support_end(chunk_id) - self.t if self.allocator.waiting_for(job) else 0.0
        key = (chunk_id, start_layer, name, end_layer, tuple(u.position()),
               round(wait, 6) if math.isfinite(wait) else math.inf)
        hit = self._tracks.get(key)
        if hit is None:
            if len(self._tracks) > 4096:  # UAVs asked while flying home leave one-off keys
                self._tracks.clear()
            t, p = self._forecast(u, self._planned_legs(chunk_id, start_layer, name),
                                  uniform=True)
            hit = self._tracks[key] = (t - self.t, p)
        return hit[0] + self.t, hit[1]

    def _planned_legs(self, chunk_id: int, start_layer: int, name: str) -> list[_Leg]:
        """The legs ``name`` would fly for the chunk if it were given it now."""
        u = self._by_name[name]
        job = self.allocator.jobs[chunk_id]
        end_layer = None if self.allocator.can_carry(u.record, job) else \
            self.allocator.carry_until(u.record, job)
        return self._sortie_legs(u, chunk_id, start_layer, end_layer,
                                 self.allocator.chain(chunk_id))

    def _clear_below(self, u: _Uav, chunk_id: int) -> bool:
        """A staged UAV descends once the chunk's supports are printed and the UAVs that printed
        them have climbed out to their altitudes (they leave the column it comes down)."""
        if self.allocator.waiting_for(self.allocator.jobs[chunk_id]):
            return False
        supports = set(self.allocator.jobs[chunk_id].depends_on)
        return not any(w is not u and w.legs and w.sortie is not None
                       and w.sortie.chunk_id in supports and w.legs[0].kind == "home"
                       and not self.space.at_altitude(w.name, w.position()) for w in self.uavs)

    def _rejoin_clear(self, u: _Uav) -> bool:
        """A printer waiting over its pad after a step aside flies back once the rest of its
        sortie clears the others' forecasts (:meth:`FleetPolicy.rejoin_clear`)."""
        mine = self._forecast(u, u.legs[1:], uniform=True)
        key = u.rejoin_key()
        assert key is not None
        theirs = []
        for o in self.uavs:
            if o is u or not o.legs or not self.policy.rejoin_yields_to(key, o.rejoin_key()):
                continue
            if (o.name, None) not in self._forecasts:
                self._forecasts[(o.name, None)] = self._forecast(o, o.legs)
            theirs.append(self._forecasts[(o.name, None)])
        return self.policy.rejoin_clear(mine, theirs)

    def _print_end(self, u: _Uav, chunk_id: int, depth: int = 0) -> float | None:
        """Forecast time at which ``u`` ends printing the chunk (None: it is not flying it)."""
        t = self.t
        for leg in u.legs:
            if leg.kind == "stage":
                t = max(t, self._support_end(leg.chunk_id, depth + 1))
            else:
                t += max(0.0, leg.end - leg.s)
            if leg.kind == "print" and leg.chunk_id == chunk_id:
                return t
        return None

    def _climb_out(self, w: _Uav) -> float:
        """Time for ``w`` to climb from the structure top to its altitude (upper bound)."""
        return self.space.transit.time(self.space.altitude(w.name) - self.paths.top() + 1.0)

    def _support_end(self, chunk_id: int, depth: int = 0) -> float:
        """Forecast time at which the chunk's unfinished supports are all printed."""
        if depth > len(self.uavs):
            return math.inf
        end = self.t
        for d in self.allocator.waiting_for(self.allocator.jobs[chunk_id]):
            ends = [e + self._climb_out(w) for w in self.uavs
                    if (e := self._print_end(w, d, depth)) is not None]
            end = max(end, max(ends) if ends else math.inf)
        return end

    def _forecast(self, u: _Uav, legs: Sequence[_Leg], uniform: bool = False
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Times and body positions of ``u`` flying ``legs`` from now at the planned pace, the
        way home included (``uniform``: on an even time grid)."""
        st = self.settings
        dt = st.forecast_step
        ts, ps = [], []
        t = self.t
        for leg in legs:
            if leg.kind == "stage":
                wait = max(0.0, self._support_end(leg.chunk_id) - t)
                wait = wait if math.isfinite(wait) else st.stage_ahead
                ts.append(np.array([t, t + wait]))
                ps.append(np.repeat(leg.position()[None, :], 2, axis=0))
                t += wait
                continue
            tau = np.append(np.arange(leg.s, leg.end, dt), leg.end)
            ts.append(t + tau - leg.s)
            ps.append(leg.path.sample(tau)[0])
            t += leg.end - leg.s
        if legs and legs[-1].kind == "print":
            last = legs[-1]
            home = self.space.corridor(u.name, last.path.sample(np.array([last.end]))[0][0],
                                       u.base)
            tau = np.append(np.arange(0.0, home.duration, dt), home.duration)
            ts.append(t + tau)
            ps.append(home.sample(tau)[0])
        if not ts:
            return np.zeros(0), np.zeros((0, 3))
        t_all, keep = np.unique(np.concatenate(ts), return_index=True)
        p_all = np.vstack(ps)[keep]
        if uniform:
            return evenly_resampled(t_all, p_all, dt)
        return t_all, p_all

    def _finishing_within(self, horizon: float) -> set[int]:
        """Chunks being flown whose print is expected to end within ``horizon`` s."""
        soon = set()
        for u in self.uavs:
            left = 0.0
            for leg in u.legs:
                if leg.kind == "stage":
                    break  # waiting on others: no forecast
                left += max(0.0, leg.end - leg.s)
                if leg.kind == "print":
                    if left <= horizon and leg.assignment.end_layer is None:
                        soon.add(leg.chunk_id)
                    break
        return soon

    # -- the loop --------------------------------------------------------------------------------
    def run(self) -> Schedule:
        st = self.settings
        self._dispatch()
        while not (self.allocator.finished and all(not u.legs and u.service_until is None
                                                    for u in self.uavs)):
            if self.t > st.max_time:
                raise FleetError(f"the schedule did not finish within {st.max_time:.0f} s "
                                 "(a fleet that cannot finish the print)")
            if self.t - self._still_since > st.stall_limit:
                raise FleetError(f"deconfliction deadlock: no UAV moved for {st.stall_limit:.0f} s"
                                 f" at t = {self.t:.0f} s")
            self._step()
            self._dispatch()
        return Schedule(st.policy, self.sorties, self.services, self.waits,
                        {u.name: (np.asarray(u.t_log), np.asarray(u.p_log))
                         for u in self.uavs if u.t_log}, self.t,
                        [u.name for u in self.uavs], st.shape, self.stage_waits,
                        step_asides=self.step_asides)

    def _rate(self, name: str) -> float:
        rate = 1.0
        for s in self.slowdowns:
            if s.uav == name and s.start <= self.t < s.end:
                rate *= s.factor
        return rate

    def _live_view(self, u: _Uav) -> LiveUav:
        """The UAV as the live rule sees it: where it is, its next stretch, its way back (the
        runner builds the same view from the pilot's leg with :func:`policy.stretch`)."""
        st = self.settings
        leg = u.legs[0]
        here = u.position()
        at_altitude = self.space.at_altitude(u.name, here)
        kind = {"out": "transit", "descend": "transit", "aside": "transit",
                "rejoin": "transit", "refuge": "transit"}.get(leg.kind, leg.kind)
        if leg.kind == "stage":
            ahead, behind = np.zeros((0, 3)), None
        elif leg.kind == "refuge":  # hovering over its pad, as the pilot between two legs
            ahead, behind = here[None, :], None
        else:
            ahead, behind = stretch(leg.path, leg.s, leg.end, st.lookahead, st.step)
        if behind is None and u.came_by is not None and leg.kind != "refuge":
            # staged, or at the top of its descent: its way back is the transit it came by,
            # as in flight, where out, stage and descent are one leg
            out = u.came_by
            behind = stretch(out.path, out.end, out.end, 0.0, st.step)[1]
        priority = live_priority(kind, None if leg.kind == "home" else leg.priority,
                                 at_altitude, leg.held, vertical_motion(here, ahead),
                                 leg.kind != "print" or print_started(leg.path, leg.s))
        return LiveUav(u.name, here, ahead, priority, behind,
                       may_step_aside=leg.kind == "print", stalled_s=leg.stalled,
                       stepping_aside=leg.kind == "aside")

    def _any_near(self, flying: Sequence[_Uav]) -> bool:
        """Whether two flying UAVs are close enough for the live rule to hold one of them:
        farther apart horizontally than the check distance, both UAVs' reach and what both can
        fly in the rule's lookahead (at the fastest speed of any leg), every UAV goes on, so
        the rule need not be asked (it is the forecast's busiest step)."""
        st = self.settings
        need = (st.separation + st.live_margin + 2 * st.shape.reach
                + 2 * self._max_speed * (st.lookahead + st.step))
        xy = np.array([u.position()[:2] for u in flying])
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        np.fill_diagonal(d, np.inf)
        return bool(d.min() <= need)

    def _step(self) -> None:
        st = self.settings
        flying = [u for u in self.uavs if u.legs]
        acts: dict[str, str] = {}
        if (st.deconflict and self.policy.live_rule_applies(len(flying))
                and self._any_near(flying)):
            acts = self.policy.decide_live([self._live_view(u) for u in flying])
        self.t += st.step
        for u in self.uavs:
            if u.service_until is not None and self.t >= u.service_until:
                self._serviced(u)
            if not u.legs:
                continue
            leg = u.legs[0]
            act = acts.get(u.name, "go")
            if leg.kind == "stage" and act != "back":
                self.stage_waits[u.name] += st.step
                self._still_since = self.t  # waiting on a print that goes on
            elif leg.kind == "refuge":
                self.waits[u.name] += st.step  # for the others to leave its way back
            elif act == "go":
                leg.held = 0.0
                leg.s = min(leg.end, leg.s + st.step * self._rate(u.name))
                if leg.s > leg.furthest or leg.end == 0.0:
                    # new ground: two UAVs taking turns to back off never count as motion
                    leg.furthest = leg.s
                    leg.stalled = 0.0
                    self._still_since = self.t
                else:
                    leg.stalled += st.step
            else:
                self.waits[u.name] += st.step
                leg.held += st.step
                leg.stalled += st.step
                if act == "aside":
                    self._step_aside(u, leg)
                    leg = u.legs[0]
                if act == "back" and leg.s <= 0.0 and u.came_by is not None:
                    leg = self._back_onto(u, u.came_by)
                if act == "back":  # the leg's clock runs backwards (extruder off), as in flight
                    leg.s = max(0.0, leg.s - st.step)
            u.record.battery_fraction -= u.record.battery_drain_per_s * st.step
            u.t_log.append(self.t)
            u.p_log.append(u.position())
            if leg.kind == "stage":
                if self._clear_below(u, leg.chunk_id):
                    u.legs.pop(0)
                    self._changed = True
            elif leg.kind == "refuge":
                if self._rejoin_clear(u):
                    u.legs.pop(0)
                    u.aside_since = None
            elif leg.s >= leg.end - 1e-9:
                self._leg_done(u, leg)

    # -- events ----------------------------------------------------------------------------------
    def _dispatch(self) -> None:
        """Ask the allocator after every event, and every ``dispatch_period`` in between (the
        forecasts move on: a sortie refused a moment ago may now fit)."""
        if not self._changed and self.t - self._last_dispatch < self.settings.dispatch_period:
            return
        self._changed, self._last_dispatch = False, self.t
        self._forecasts = {}
        records = [u.record for u in self.uavs]
        soon = self._finishing_within(self.settings.stage_ahead)
        for a in self.allocator.assign(records, soon):
            self._start_sortie(self._by_name[a.uav], a)
        self._service_idle()

    def _sortie_legs(self, u: _Uav, chunk_id: int, start_layer: int, end_layer: int | None,
                     priority: float, assignment: Assignment | None = None) -> list[_Leg]:
        """Out to the staging point, wait there for the supports, descend, print."""
        path = self.paths.get(chunk_id, start_layer)
        start = np.asarray(path.p)[0]
        stage = self.space.staging_point(u.name, chunk_id, start_layer)
        # the take-off and landing overheads are the optimiser's (optimised_plan), not
        # simulated here: holding a UAV 3 s at its staging point shifts the forecast onto a
        # live-rule livelock (a UAV staged in the column another climbs out of; see
        # docs/fleet.md)
        out = self.space.corridor(u.name, u.position(), stage)
        down = PolylinePath(np.array([stage, start]), self.settings.transit_speed,
                            self.settings.transit_accel)
        hover = PolylinePath(np.array([stage, stage]), 1.0, 1.0)
        return [_Leg("out", out, out.duration, chunk_id, assignment, priority),
                _Leg("stage", hover, 0.0, chunk_id, assignment, priority),
                _Leg("descend", down, down.duration, chunk_id, assignment, priority),
                _Leg("print", path, stop_time(path, end_layer), chunk_id, assignment, priority)]

    def _forget_forecasts(self, name: str) -> None:
        self._forecasts = {k: v for k, v in self._forecasts.items() if k[0] != name}

    def _start_sortie(self, u: _Uav, a: Assignment) -> None:
        if u.sortie is not None:  # called back on its way home: that trip ends here
            u.sortie.home = self.t
        u.legs = self._sortie_legs(u, a.chunk_id, a.start_layer, a.end_layer,
                                   self.allocator.chain(a.chunk_id), a)
        u.came_by = None
        u.sortie = SortieRecord(a.chunk_id, u.name, 0.0, 0.0, a.start_layer,
                                a.start_layer, [], takeoff=self.t)
        self._forget_forecasts(u.name)
        self._changed = True

    def _step_aside(self, u: _Uav, leg: _Leg) -> None:
        """The printer ``u`` steps aside (:meth:`FleetPolicy.step_aside`): up to its altitude,
        over its pad, waits there for its way back to clear, back to :data:`RUN_UP` s before
        where it stopped, and its print goes on from there."""
        st = self.settings
        up, back, resume_s = self.policy.way_aside(leg.position(), leg.path, leg.s,
                                                   self.space.altitude(u.name), u.base)
        out, rejoin = (PolylinePath(pts, st.transit_speed, st.transit_accel) for pts in (up, back))
        wait = PolylinePath(np.array([up[-1], up[-1]]), 1.0, 1.0)
        leg.s, leg.held, leg.stalled = resume_s, 0.0, 0.0
        u.legs[0:0] = [_Leg(kind, path, end, leg.chunk_id, leg.assignment, leg.priority)
                       for kind, path, end in (("aside", out, out.duration), ("refuge", wait, 0.0),
                                               ("rejoin", rejoin, rejoin.duration))]
        self.step_asides.append((u.name, self.t, leg.chunk_id))
        u.aside_since = self.t

    def _back_onto(self, u: _Uav, out: _Leg) -> _Leg:
        """A staged UAV, or one at the top of its descent, backs off onto the end of the
        transit it came by (flown again when it goes on; no new ground for the stall check)."""
        u.came_by = None
        out.held = u.legs[0].held
        u.legs.insert(0, out)
        return out

    def _leg_done(self, u: _Uav, leg: _Leg) -> None:
        u.legs.pop(0)
        self._changed = True
        # a stage ends in _step, keeping it
        u.came_by = leg if leg.kind in ("out", "aside") else None
        if leg.kind == "descend":
            u.sortie.start = self.t
        elif leg.kind == "print":
            self._print_done(u, leg)
        elif leg.kind == "home":
            if u.sortie is not None:
                u.sortie.home = self.t
                u.sortie = None
            u.record.state = UavState.INACTIVE if self.allocator.finished else UavState.IDLE

    def _print_done(self, u: _Uav, leg: _Leg) -> None:
        a = leg.assignment
        job = self.allocator.jobs[a.chunk_id]
        printed = [c for c in job.remaining_costs()
                   if a.end_layer is None or c[0] < a.end_layer]
        s = u.sortie
        s.end = self.t
        s.layers = [c[0] for c in printed]
        u.record.material_m3 -= sum(c[1] for c in printed)
        if a.end_layer is None:
            s.end_layer = job.layer_costs[-1][0] + 1
            self.allocator.complete(a.chunk_id)
        else:
            s.end_layer = a.end_layer
            self.allocator.interrupt_at(a.chunk_id, a.end_layer)
        self.sorties.append(s)
        here = leg.path.sample(np.array([leg.end]))[0][0]
        # on its way home it is free for the next chunk: it may be sent there straight away
        u.record.state = UavState.IDLE
        u.record.current_chunk = None
        home = self.space.corridor(u.name, here, u.base)
        u.legs.append(_Leg("home", home, home.duration, priority=-1.0))

    def _service_idle(self) -> None:
        """Every idle UAV on its pad that no job is coming to is serviced (the allocator's rule:
        :meth:`Allocator.needs_service`, with the chunks that end before a service would)."""
        records = [u.record for u in self.uavs]
        soon = None
        for u in self.uavs:
            if u.legs or u.service_until is not None or u.record.state is not UavState.IDLE:
                continue
            if soon is None:
                soon = self._finishing_within(self.settings.service_time)
            if self.policy.needs_service(self.allocator, u.record, records, soon):
                u.record.state = UavState.SERVICING
                u.service_until = self.t + self.settings.service_time
                self.services.append((u.name, self.t, u.service_until))

    def _serviced(self, u: _Uav) -> None:
        self._changed = True
        u.service_until = None
        u.record.material_m3 = u.record.material_capacity_m3
        u.record.battery_fraction = 1.0
        u.record.state = UavState.IDLE


def fleet_from_mission(mission: object) -> list[FleetUav]:
    """The mission's UAVs, with the policy's battery endurance (``battery_wh`` at hover power,
    the same model the runner starts from)."""
    return [FleetUav(u.name, tuple(u.base), u.material_m3, endurance_s(u.battery_wh))
            for u in mission.fleet.uavs]


def settings_from_mission(mission: object, **changes: object) -> ScheduleSettings:
    """Schedule settings from the mission's run, extruder and NMPC sections."""
    shape = shape_from_mission(mission)  # run.body_radius included, as in flight
    base = {"policy": mission.run.allocation, "separation": mission.run.separation,
            "battery_reserve": mission.run.battery_reserve,
            "service_time": mission.run.service_time, "shape": shape}
    base.update(changes)
    return ScheduleSettings(**base)


def chunks_from_slices(plan: object, slices: object) -> list[ChunkWork]:
    """Scheduler chunks from a plan and its slices (``PlanSlices``)."""
    out = []
    for s in slices.slices:
        c = plan.chunk(s.chunk_id)
        out.append(ChunkWork(c.id, c.order, tuple(c.depends_on), s.path, s.material_volume))
    return out


def simulate(chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav],
             settings: ScheduleSettings = ScheduleSettings(),
             slowdowns: Sequence[Slowdown] = (),
             plan: dict[int, tuple[str, float]] | None = None,
             plan_lands: frozenset[int] | None = None) -> Schedule:
    """Run the schedule simulation once (see :class:`ScheduleSimulation`); ``plan``: a plan of
    record the allocator follows (chunk id -> (UAV, planned start), parallel mode), and
    ``plan_lands`` the chunks after which it lands (:attr:`.allocation.Allocator.plan_lands`,
    :meth:`.schedule_model.OptimisedSchedule.landings`)."""
    return ScheduleSimulation(chunks, fleet, settings, slowdowns, plan, plan_lands).run()


def check_dependencies(schedule: Schedule, chunks: Sequence[ChunkWork]) -> list[str]:
    """Problems where a sortie started before every support of its chunk was finished."""
    finished = {}
    for s in schedule.sorties:
        finished[s.chunk_id] = max(finished.get(s.chunk_id, -math.inf), s.end)
    deps = {c.chunk_id: c.depends_on for c in chunks}
    return [f"chunk {s.chunk_id} started at {s.start:.1f} s before support {d} finished "
            f"({finished.get(d, math.inf):.1f} s)"
            for s in schedule.sorties for d in deps[s.chunk_id]
            if d in deps and finished.get(d, math.inf) > s.start + 1e-9]
