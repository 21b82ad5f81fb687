"""The expected schedule of a print: a simulation of the fleet flying the plan.

Inputs are the plan's chunks with their sliced timed paths, the fleet (bases, material loads,
battery endurance) and the run settings (allocation policy, separation, battery reserve, service
time at the base, transit speed). The simulation uses the same :class:`Allocator` as the live
runner, so the forecast follows the same rules, and the same live wait rule
(:func:`deconfliction.live_waits`), so it also shows the waits deconfliction costs.

Time advances in fixed steps (``step``, 0.5 s by default). Each step every flying UAV moves along
its current leg unless the live rule tells it to hold; a leg ending is an event (chunk done or
stopped at a layer, UAV home, service over) after which the allocator is asked again. A
``Slowdown`` makes one UAV progress slower than planned for a while (a stand-in for drift,
wind or a slow extruder) to show that the wait rule keeps the separation.

Sorties (take-off or idle at the base, transit, print, return): a UAV climbs at its base to its
own transit altitude (altitudes are stacked one UAV height plus the separation apart, above all
print paths, so transits never meet), crosses, descends to the chunk's approach point, prints,
climbs back and returns to its pad. It is serviced there (``service_time``: battery swap and
material refill) when it cannot carry the remaining work. A chunk larger than a full load is
printed in several sorties that hand over at a layer boundary.

Pure and deterministic: no clock, no randomness, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import FleetError
from .allocation import Allocator, Assignment, Job, UavRecord, UavState
from .deconfliction import (
    LiveUav,
    UavShape,
    WorkingVolume,
    live_actions,
    make_conflict_predicate,
    min_separation,
)
from .legs import PolylinePath

BACK_OFF_AFTER = 5.0  # s held on a transit leg before backing off towards its safe altitude
HOVER_POWER_W = 250.0  # the emulator's default hover power: battery endurance = energy / power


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
    service_time: float = 120.0  # battery swap and material refill at the base (s)
    transit_speed: float = 0.6
    transit_accel: float = 0.4
    step: float = 0.5  # simulation step (s)
    lookahead: float = 2.0  # stretch of reference checked by the live rule each step (s)
    shape: UavShape = field(default_factory=UavShape)
    deconflict: bool = True  # live wait rule and working-volume check in parallel mode
    volume_check: bool = True  # the allocator's working-volume check (with deconflict)
    max_time: float = 48 * 3600.0  # give up (a deadlock or a fleet that cannot finish)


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
                "wait_s": round(sum(self.waits.values()), 1)}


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


class _Paths:
    """Timed paths per chunk and start layer (a resumed chunk re-plans its approach)."""

    def __init__(self, chunks: dict[int, ChunkWork]) -> None:
        self.chunks = chunks
        self._cache: dict[tuple[int, int], object] = {}

    def get(self, chunk_id: int, start_layer: int) -> object:
        path = self.chunks[chunk_id].path
        if start_layer <= path.layers()[0]:
            return path
        key = (chunk_id, start_layer)
        if key not in self._cache:
            self._cache[key] = path.from_layer(start_layer)
        return self._cache[key]


@dataclass
class _Leg:
    kind: str  # "out", "print", "home"
    path: object
    end: float  # duration flown on this path (a partial print stops early)
    chunk_id: int | None = None
    assignment: Assignment | None = None
    priority: float = 0.0
    s: float = 0.0  # progress along the path (s)
    t0: float = 0.0
    held: float = 0.0  # s held in a row by the live rule
    retreat: bool = False  # backing off to the transit altitude to clear another UAV's way


@dataclass
class _Uav:
    spec: FleetUav
    record: UavRecord
    index: int
    legs: list[_Leg] = field(default_factory=list)
    airborne: bool = False
    service_until: float | None = None
    sortie: SortieRecord | None = None
    t_log: list[float] = field(default_factory=list)
    p_log: list[np.ndarray] = field(default_factory=list)

    @property
    def base(self) -> np.ndarray:
        return np.asarray(self.spec.base, dtype=float)

    def position(self) -> np.ndarray:
        if not self.legs:
            return self.base
        leg = self.legs[0]
        return leg.path.sample(np.array([min(leg.s, leg.end)]))[0][0]


class ScheduleSimulation:
    """Simulates the print; see the module docstring. ``run()`` once."""

    def __init__(self, chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav],
                 settings: ScheduleSettings = ScheduleSettings(),
                 slowdowns: Sequence[Slowdown] = ()) -> None:
        if not fleet:
            raise FleetError("the schedule needs at least one UAV")
        if not chunks:
            raise FleetError("the schedule needs at least one chunk")
        self.settings = settings
        self.slowdowns = list(slowdowns)
        self.chunks = {c.chunk_id: c for c in chunks}
        self.paths = _Paths(self.chunks)
        jobs = {c.chunk_id: Job(c.chunk_id, c.order, tuple(c.depends_on), c.material_m3,
                                float(c.path.duration), len(c.path.layers()),
                                next_layer=c.path.layers()[0],
                                layer_costs=layer_costs(c.path, c.material_m3))
                for c in chunks}
        top = max(float(np.max(np.asarray(c.path.p)[:, 2])) for c in chunks)
        sh = settings.shape
        self.altitude_step = (sh.extruder_length + sh.body_radius + sh.rod_radius
                              + settings.separation + 0.1)
        self.transit_floor = top + self.altitude_step
        self.uavs = [_Uav(u, UavRecord(u.name, material_m3=u.material_m3,
                                       material_capacity_m3=u.material_m3,
                                       battery_drain_per_s=1.0 / u.endurance_s), i)
                     for i, u in enumerate(fleet)]
        conflicts = None
        if settings.deconflict and settings.volume_check and settings.policy == "parallel":
            conflicts = make_conflict_predicate(self._sortie_volume, settings.separation)
        self.allocator = Allocator(jobs, policy=settings.policy,
                                   battery_reserve=settings.battery_reserve,
                                   conflicts=conflicts, partial=True)
        impossible = self.allocator.impossible([u.record for u in self.uavs])
        if impossible:
            ids = ", ".join(str(j.chunk_id) for j in impossible)
            raise FleetError(f"no UAV of the fleet can carry a layer of chunk(s) {ids}")
        self.t = 0.0
        self.sorties: list[SortieRecord] = []
        self.services: list[tuple[str, float, float]] = []
        self.waits = {u.spec.name: 0.0 for u in self.uavs}

    # -- geometry of a sortie -------------------------------------------------------------------
    def _altitude(self, u: _Uav) -> float:
        return self.transit_floor + u.index * self.altitude_step

    def _corridor(self, u: _Uav, a: np.ndarray, b: np.ndarray) -> PolylinePath:
        z = max(self._altitude(u), a[2], b[2])
        pts = np.array([a, [a[0], a[1], z], [b[0], b[1], z], b])
        return PolylinePath(pts, self.settings.transit_speed, self.settings.transit_accel)

    def _sortie_volume(self, chunk_id: int, start_layer: int, uav: str) -> WorkingVolume:
        """Transit out, print path, transit home: the space the sortie may occupy."""
        u = next(x for x in self.uavs if x.spec.name == uav)
        path = self.paths.get(chunk_id, start_layer)
        p = np.asarray(path.p)
        out = self._corridor(u, u.base, p[0]).points
        home = self._corridor(u, p[-1], u.base).points
        # a partial sortie climbs home from any layer: the column above its path is covered by
        # the path's own approach and departure climbs plus the corridor samples
        return WorkingVolume.from_paths([out, p, home], self.settings.shape)

    # -- the loop --------------------------------------------------------------------------------
    def run(self) -> Schedule:
        st = self.settings
        self._dispatch()
        while not (self.allocator.finished and all(not u.legs and u.service_until is None
                                                    for u in self.uavs)):
            if self.t > st.max_time:
                raise FleetError(f"the schedule did not finish within {st.max_time:.0f} s "
                                 "(deconfliction deadlock or a fleet that cannot finish)")
            self._step()
            self._dispatch()
        return Schedule(st.policy, self.sorties, self.services, self.waits,
                        {u.spec.name: (np.asarray(u.t_log), np.asarray(u.p_log))
                         for u in self.uavs if u.t_log}, self.t,
                        [u.spec.name for u in self.uavs], st.shape)

    def _rate(self, name: str) -> float:
        rate = 1.0
        for s in self.slowdowns:
            if s.uav == name and s.start <= self.t < s.end:
                rate *= s.factor
        return rate

    def _step(self) -> None:
        st = self.settings
        flying = [u for u in self.uavs if u.legs]
        acts: dict[str, str] = {}
        if st.deconflict and len(flying) > 1:
            live = []
            for u in flying:
                leg = u.legs[0]
                ahead_t = np.linspace(leg.s, min(leg.end, leg.s + st.lookahead), 6)
                behind = None
                here = u.position()
                if leg.retreat and (leg.s <= 0 or here[2] >= leg.path.points[1][2] - 1e-3):
                    leg.retreat = False  # safe at its own transit altitude: wait there
                if leg.kind != "print" and (leg.retreat or leg.held >= BACK_OFF_AFTER) \
                        and leg.s > 0 and here[2] < leg.path.points[1][2] - 1e-3:
                    behind = leg.path.sample(np.linspace(leg.s, max(0.0, leg.s - st.step), 3))[0]
                ahead = np.zeros((0, 3)) if leg.retreat else leg.path.sample(ahead_t)[0]
                live.append(LiveUav(u.spec.name, here, ahead, leg.priority, behind))
            acts = live_actions(live, st.separation, st.shape)
        self.t += st.step
        for u in self.uavs:
            if u.service_until is not None and self.t >= u.service_until:
                self._serviced(u)
            if not u.legs:
                continue
            leg = u.legs[0]
            act = acts.get(u.spec.name, "go")
            if act == "go":
                leg.held = 0.0
                leg.s = min(leg.end, leg.s + st.step * self._rate(u.spec.name))
            else:
                self.waits[u.spec.name] += st.step
                leg.held += st.step
                if act == "back":
                    leg.s = max(0.0, leg.s - st.step)
                    leg.retreat = True
            u.record.battery_fraction -= u.record.battery_drain_per_s * st.step
            u.t_log.append(self.t)
            u.p_log.append(u.position())
            if leg.s >= leg.end - 1e-9:
                self._leg_done(u, leg)

    # -- events ----------------------------------------------------------------------------------
    def _dispatch(self) -> None:
        records = [u.record for u in self.uavs]
        for a in self.allocator.assign(records):
            u = next(x for x in self.uavs if x.spec.name == a.uav)
            self._start_sortie(u, a)

    def _start_sortie(self, u: _Uav, a: Assignment) -> None:
        path = self.paths.get(a.chunk_id, a.start_layer)
        priority = self.allocator.chain(a.chunk_id)
        start = np.asarray(path.p)[0]
        out = self._corridor(u, u.position(), start)
        u.legs = [_Leg("out", out, out.duration, a.chunk_id, a, priority, t0=self.t),
                  _Leg("print", path, stop_time(path, a.end_layer), a.chunk_id, a, priority)]
        u.airborne = True
        u.sortie = SortieRecord(a.chunk_id, u.spec.name, 0.0, 0.0, a.start_layer,
                                a.start_layer, [], takeoff=self.t)

    def _leg_done(self, u: _Uav, leg: _Leg) -> None:
        u.legs.pop(0)
        if leg.kind == "out":
            u.legs[0].t0 = self.t
            u.sortie.start = self.t
        elif leg.kind == "print":
            self._print_done(u, leg)
        elif leg.kind == "home":
            u.airborne = False
            if u.sortie is not None:
                u.sortie.home = self.t
                u.sortie = None
            self._at_base(u)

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
        u.record.state = UavState.RETURNING
        u.record.current_chunk = None
        here = leg.path.sample(np.array([leg.end]))[0][0]
        home = self._corridor(u, here, u.base)
        u.legs.append(_Leg("home", home, home.duration, priority=-1.0, t0=self.t))

    def _at_base(self, u: _Uav) -> None:
        """On the pad: serviced if it cannot carry what is left, else idle."""
        pending = [j for j in self.allocator.jobs.values() if not j.done and j.assigned_to is None]
        if not pending:
            u.record.state = UavState.INACTIVE if self.allocator.finished else UavState.IDLE
            return
        needs = max(pending, key=lambda j: j.material_m3)
        full = u.record.material_m3 >= min(needs.material_m3, u.record.material_capacity_m3)
        charged = (u.record.battery_fraction - u.record.battery_drain_per_s * needs.duration_s
                   >= self.settings.battery_reserve)
        if full and charged:
            u.record.state = UavState.IDLE
            return
        u.record.state = UavState.SERVICING
        u.service_until = self.t + self.settings.service_time
        self.services.append((u.spec.name, self.t, u.service_until))

    def _serviced(self, u: _Uav) -> None:
        u.service_until = None
        u.record.material_m3 = u.record.material_capacity_m3
        u.record.battery_fraction = 1.0
        u.record.state = UavState.IDLE


def fleet_from_mission(mission: object, hover_power_w: float = HOVER_POWER_W) -> list[FleetUav]:
    """The mission's UAVs, with the battery endurance from their energy at hover power."""
    return [FleetUav(u.name, tuple(u.base), u.material_m3,
                     u.battery_wh * 3600.0 / hover_power_w) for u in mission.fleet.uavs]


def settings_from_mission(mission: object, **changes: object) -> ScheduleSettings:
    """Schedule settings from the mission's run, extruder and NMPC sections."""
    shape = UavShape(extruder_length=mission.extruder.length,
                     max_tilt=max(abs(x) for x in (*mission.nmpc.u_min[1:],
                                                   *mission.nmpc.u_max[1:])))
    base = {"policy": mission.run.allocation, "separation": mission.run.separation,
            "battery_reserve": mission.run.battery_reserve, "shape": shape}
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
             slowdowns: Sequence[Slowdown] = ()) -> Schedule:
    """Run the schedule simulation once (see :class:`ScheduleSimulation`)."""
    return ScheduleSimulation(chunks, fleet, settings, slowdowns).run()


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
