"""The optimised schedule of a real plan: geometry in, constraint model solved, tracks out.

:mod:`.optimiser` knows only durations, loads and conflict pairs; this module measures them
on the sliced plan with the same sortie geometry the forecast and the runner fly
(:class:`.sortie_space.SortieSpace`: own transit altitude, staging point above the chunk,
descent, print, climb-out, home):

* transit out = pad to the staging point at the UAV's altitude, then down to the print start;
  transit back = print end up to the altitude and home; both from the policy's transit model;
* two chunks *conflict* when their working volumes (print path plus the columns above its ends
  up to the lowest transit altitude, swept by body and extruder) come within the separation
  plus the live margin: they may not print at the same time. The model widens each print by
  the descent time (``approach``) for this check, so a UAV coming down is kept apart too;
* battery per sortie: endurance above the reserve; material per sortie: the UAV's load.

The result is also turned into a forecast :class:`.forecast.Schedule` (sorties, services and
the flown tracks sampled at the planned pace), so the table, the Gantt chart and the clearance
measurement are the forecast's own.
"""

from __future__ import annotations

import dataclasses
import pickle
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar, cast

import numpy as np

from ...errors import FleetError
from ...slicing.timed_path import TimedPath
from ..flight.legs import PolylinePath
from .deconfliction import WorkingVolume, resample_polyline, uav_distance, volume_clearance
from .forecast import ChunkWork, FleetUav, Schedule, ScheduleSettings, SortieRecord, simulate
from .optimiser import (
    DEFAULT_TIME_LIMIT,
    OptimisedSchedule,
    Problem,
    Task,
    Vehicle,
    solve,
)
from .sortie_space import ChunkPaths, SortieSpace

_T = TypeVar("_T")


class _Leg(Protocol):
    """One leg of a sortie as the tracks sample it (a transit, the print path, a hover)."""

    @property
    def duration(self) -> float: ...

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, ...]: ...


def _timed(chunk: ChunkWork) -> TimedPath:
    """The chunk's path, the slicer's TimedPath (``ChunkWork.path`` is typed loosely)."""
    return cast(TimedPath, chunk.path)


@dataclass
class SortieGeometry:
    """The fleet's sortie space over one plan, and what the model was built from."""

    space: SortieSpace
    paths: ChunkPaths
    fleet: tuple[FleetUav, ...]
    chunks: dict[int, ChunkWork]
    transit_speed: float
    transit_accel: float

    def legs(self, uav: FleetUav, chunk_id: int, came_from: int | None = None
             ) -> tuple[PolylinePath, PolylinePath, TimedPath, PolylinePath]:
        """Out to the staging point (from the pad, or from the end of chunk ``came_from``),
        down, the print path, home: the sortie as flown."""
        path = self.paths.get(chunk_id, self._first_layer(chunk_id))
        start = np.asarray(path.p)[0]
        end = np.asarray(path.p)[-1]
        stage = self.space.staging_point(uav.name, chunk_id, self._first_layer(chunk_id))
        here = np.asarray(uav.base, dtype=float) if came_from is None else self.end_of(came_from)
        out = (self.space.from_pad(uav.name, here, stage) if came_from is None
               else self.space.corridor(uav.name, here, stage))
        down = PolylinePath(np.array([stage, start]), self.transit_speed, self.transit_accel)
        home = self.space.to_pad(uav.name, end, np.asarray(uav.base, dtype=float))
        return (out, down, path, home)

    def end_of(self, chunk_id: int) -> np.ndarray:
        end: np.ndarray = np.asarray(self.paths.get(chunk_id, self._first_layer(chunk_id)).p)[-1]
        return end

    def start_of(self, chunk_id: int) -> np.ndarray:
        start: np.ndarray = np.asarray(
            self.paths.get(chunk_id, self._first_layer(chunk_id)).p)[0]
        return start

    def transfers(self, uav: FleetUav) -> dict[tuple[int, int], float]:
        """(a, b) -> time from the end of chunk a's print to the start of b's, straight on:
        climb to the UAV's altitude, cross, descend (the corridor's segments, each from rest
        to rest as :class:`PolylinePath` flies them)."""
        ids = sorted(self.chunks)
        alt = self.space.altitude(uav.name)
        ends = np.array([self.end_of(c) for c in ids])
        starts = np.array([self.start_of(c) for c in ids])
        z = np.maximum(alt, np.maximum(ends[:, None, 2], starts[None, :, 2]))
        t = self.space.transit.time
        time = np.vectorize(t)
        climb = time(z - ends[:, None, 2])
        cross = time(np.hypot(ends[:, None, 0] - starts[None, :, 0],
                              ends[:, None, 1] - starts[None, :, 1]))
        down = time(z - starts[None, :, 2])
        total = climb + cross + down
        return {(a, b): float(total[i, j]) for i, a in enumerate(ids) for j, b in enumerate(ids)
                if a != b}

    def _first_layer(self, chunk_id: int) -> int:
        return _timed(self.chunks[chunk_id]).layers()[0]


@dataclass(frozen=True)
class _Hover:
    """Waiting at one point (above a chunk whose supports are not printed yet)."""

    point: np.ndarray
    duration: float

    def sample(self, tau: np.ndarray) -> tuple[np.ndarray]:
        return (np.repeat(np.asarray(self.point, dtype=float)[None, :], len(tau), axis=0),)


def sortie_geometry(chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav],
                    settings: ScheduleSettings) -> SortieGeometry:
    paths = ChunkPaths({c.chunk_id: _timed(c) for c in chunks})
    policy = settings.fleet_policy()
    space = SortieSpace(paths, [u.name for u in fleet], policy)
    return SortieGeometry(space, paths, tuple(fleet), {c.chunk_id: c for c in chunks},
                          settings.transit_speed, settings.transit_accel)


VOLUME_STEP = 0.2  # m between the samples of a chunk's working volume (the conflict check)


def chunk_volumes(geometry: SortieGeometry, step: float = VOLUME_STEP
                  ) -> dict[int, WorkingVolume]:
    """Each chunk's working volume: its print path and the columns above its two ends up to
    the lowest transit altitude (where descending and climbing UAVs pass printing ones),
    sampled ``step`` apart (half of it is added as tolerance, so the check stays safe)."""
    space = geometry.space
    lowest = space.policy.transit_altitude(0, space.top)
    out = {}
    for cid in geometry.chunks:
        p = np.asarray(geometry.paths.get(cid, geometry._first_layer(cid)).p, dtype=float)
        columns = [np.array([q, [q[0], q[1], max(lowest, q[2])]]) for q in (p[0], p[-1])]
        parts = [_every(x, step) for x in (p, *columns)]
        pts = np.vstack([q for q, _ in parts])
        out[cid] = WorkingVolume(pts, space.shape, tolerance=max(g for _, g in parts) / 2)
    return out


def _every(points: np.ndarray, step: float) -> tuple[np.ndarray, float]:
    """Samples of a densely sampled polyline about ``step`` apart along it, the ends kept, and
    the largest distance left between two kept neighbours (vectorised: print paths are long)."""
    pts = resample_polyline(points, step) if len(points) == 2 else np.asarray(points, float)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    keep = np.flatnonzero(np.diff(np.floor(arc / step), prepend=-1.0) > 0)
    keep = np.union1d(keep, [len(pts) - 1])
    kept = pts[keep]
    gap = float(np.linalg.norm(np.diff(kept, axis=0), axis=1).max()) if len(kept) > 1 else 0.0
    return kept, gap


def conflict_pairs(geometry: SortieGeometry, settings: ScheduleSettings
                   ) -> frozenset[frozenset[int]]:
    """Chunk pairs whose working volumes come within ``separation + live_margin``."""
    volumes = chunk_volumes(geometry)
    need = settings.separation + settings.live_margin
    ids = sorted(volumes)
    return frozenset(frozenset((a, b)) for i, a in enumerate(ids) for b in ids[i + 1:]
                     if volume_clearance(volumes[a], volumes[b], need + 1e-9) < need)


def build_problem(chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav],
                  settings: ScheduleSettings) -> tuple[Problem, SortieGeometry]:
    """The constraint model's inputs measured on the plan (see the module docstring)."""
    geometry = sortie_geometry(chunks, fleet, settings)
    out_s, back_s = {}, {}
    for u in fleet:
        for c in chunks:
            out, down, _, home = geometry.legs(u, c.chunk_id)
            out_s[(u.name, c.chunk_id)] = out.duration + down.duration
            back_s[(u.name, c.chunk_id)] = home.duration
    space = geometry.space
    lowest = space.policy.transit_altitude(0, space.top)
    starts = [float(np.asarray(_timed(c).p)[0][2]) for c in chunks]
    approach = space.transit.time(lowest - min(starts))
    tasks = tuple(Task(c.chunk_id, float(_timed(c).duration), c.material_m3, tuple(c.depends_on))
                  for c in chunks)
    vehicles = tuple(Vehicle(u.name, u.material_m3, u.endurance_s * (1 - settings.battery_reserve))
                     for u in fleet)
    transfer = {(u.name, a, b): x for u in fleet for (a, b), x in geometry.transfers(u).items()}
    problem = Problem(tasks, vehicles, out_s, back_s, conflicts=conflict_pairs(geometry, settings),
                      service_time=settings.service_time, approach=approach, transfer_s=transfer)
    return problem, geometry


def to_schedule(result: OptimisedSchedule, geometry: SortieGeometry,
                settings: ScheduleSettings) -> Schedule:
    """The optimised schedule as a forecast :class:`Schedule`, with tracks at the planned pace
    (each UAV takes off so as to reach the print start exactly at the planned time)."""
    by_name = {u.name: u for u in geometry.fleet}
    dt = settings.forecast_step
    pieces: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {u.name: [] for u in geometry.fleet}
    records = []
    previous: dict[str, int] = {}
    for s in sorted(result.sorties, key=lambda s: s.start):
        uav = by_name[s.uav]
        came = None if s.from_pad else previous.get(s.uav)
        legs = geometry.legs(uav, s.chunk_id, came)
        previous[s.uav] = s.chunk_id
        flown: list[_Leg] = list(legs if s.lands else legs[:3])
        t = s.start - legs[0].duration - legs[1].duration
        if came is not None:  # left the previous chunk at its end and may hover above this one
            t = s.takeoff
            hover = s.start - legs[1].duration - (t + legs[0].duration)
            flown = [legs[0], _Hover(legs[0].end_position, max(0.0, hover)), *flown[1:]]
        for leg in flown:
            tau = np.append(np.arange(0.0, leg.duration, dt), leg.duration)
            pieces[s.uav].append((t + tau, np.asarray(leg.sample(tau)[0], dtype=float)))
            t += leg.duration
        path = legs[2]
        records.append(SortieRecord(s.chunk_id, s.uav, s.start, s.end, path.layers()[0],
                                    path.layers()[-1] + 1, list(path.layers()), takeoff=s.takeoff,
                                    home=s.home))
    tracks = {}
    for name, parts in pieces.items():
        if parts:
            parts.sort(key=lambda p: p[0][0])
            t_all, keep = np.unique(np.concatenate([p[0] for p in parts]), return_index=True)
            tracks[name] = (t_all, np.vstack([p[1] for p in parts])[keep])
    return Schedule("optimised", records, result.services(), {u.name: 0.0 for u in geometry.fleet},
                    tracks, result.makespan, [u.name for u in geometry.fleet], settings.shape)


def meeting_sorties(schedule: Schedule, separation: float) -> frozenset[frozenset[int]]:
    """Chunk pairs whose sorties, flown at the planned pace, come within ``separation`` of
    each other anywhere (transits included)."""
    out = set()
    flights = [(s, schedule.tracks[s.uav]) for s in schedule.sorties]
    for i, (a, (ta, pa)) in enumerate(flights):
        for b, (tb, pb) in flights[i + 1:]:
            lo, hi = max(a.takeoff, b.takeoff), min(a.home, b.home)
            if a.uav == b.uav or hi <= lo:
                continue
            t = np.unique(np.concatenate([ta[(ta >= lo) & (ta <= hi)],
                                          tb[(tb >= lo) & (tb <= hi)], [lo, hi]]))
            qa = np.column_stack([np.interp(t, ta, pa[:, k]) for k in range(3)])
            qb = np.column_stack([np.interp(t, tb, pb[:, k]) for k in range(3)])
            if float(uav_distance(qa, qb, schedule.shape).min()) < separation:
                out.add(frozenset((a.chunk_id, b.chunk_id)))
    return frozenset(out)


MAX_ROUNDS = 8  # solves with transit pairs added before giving up on a clean schedule


def optimise(chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav], settings: ScheduleSettings,
             time_limit: float = DEFAULT_TIME_LIMIT, workers: int = 2,
             rounds: int = 1) -> tuple[OptimisedSchedule, Schedule, Problem]:
    """Solve the model for the plan; return the solver's result, the same as a forecast
    schedule, and the model.

    The model keeps printing chunks apart; transits are checked on the solution's tracks
    afterwards: where two sorties meet (a UAV's column crossing another's altitude near a
    corner), the pair may not be in the air together and the model is solved again from the
    last schedule, up to ``rounds`` times (the first round gets ``time_limit``, later
    ones a quarter of it). The lower bound is the first round's: the later constraints forbid more
    than safety needs, so their bounds would not be proven for the real problem.

    One round is the default, and what the runner and the forecast use: a pair that met is
    kept apart for the whole of both sorties, which costs far more than the live rule's waits
    (five chunks and three UAVs in ``tests/test_plan_of_record.py``: 182 s after one round,
    flown in 179 s, against 322 s after four, flown in 218-252 s; the pavilion with eight
    UAVs: 2887 s against 3801 s), and the flight keeps transits apart by the live rule anyway.
    """
    problem, geometry = build_problem(chunks, fleet, settings)
    bound: float | None = None
    need = settings.separation + settings.live_margin
    for round_ in range(max(1, rounds)):
        result = solve(problem, time_limit=time_limit if round_ == 0 else time_limit / 4,
                       workers=workers, bound_time=5.0 if round_ == 0 else 0.0)
        bound = result.lower_bound if bound is None else bound
        schedule = to_schedule(result, geometry, settings)
        meeting = meeting_sorties(schedule, need) - problem.flight_conflicts
        if not meeting:
            break
        problem = dataclasses.replace(problem,
                                      flight_conflicts=problem.flight_conflicts | meeting)
    assert bound is not None  # set in the first round
    result.lower_bound = min(bound, result.makespan)
    result.rounds = round_ + 1
    return result, schedule, problem


class _RunLike(Protocol):
    """What the plan of record reads of the mission's run section."""

    @property
    def allocation(self) -> str: ...
    @property
    def schedule(self) -> str: ...
    @property
    def optimiser_time(self) -> float: ...


class MissionLike(Protocol):
    """What the plan of record reads of a mission (its run section)."""

    @property
    def run(self) -> _RunLike: ...


class SchedulableChunk(Protocol):
    """A chunk the plan of record schedules (the runner's prepared one or the forecast's)."""

    @property
    def chunk_id(self) -> int: ...
    @property
    def order(self) -> int: ...
    @property
    def depends_on(self) -> Iterable[int]: ...
    @property
    def path(self) -> object: ...
    @property
    def material_m3(self) -> float: ...


@dataclass
class PlanChoice:
    """What the allocator follows, and why (:func:`plan_of_record`)."""

    record: dict[int, tuple[str, float]] | None  # chunk -> (UAV, planned start); None: reactive
    optimised: OptimisedSchedule | None  # the solver's schedule, also when it is not followed
    forecast: Schedule | None = None  # the forecast of the rule chosen (``"best"`` makes one)
    note: str | None = None  # for the operator: why the optimised schedule is not followed
    source: str | None = None  # for the log: solved now, or read from the plan record store

    @property
    def lands(self) -> frozenset[int] | None:
        """The chunks after which the followed plan lands (:attr:`.allocation.Allocator.
        plan_lands`); None when no plan is followed."""
        if self.record is None or self.optimised is None:
            return None
        return self.optimised.landings()


def solves_a_plan(run: _RunLike) -> bool:
    """Whether the run section asks for a plan of record (parallel, optimised or best)."""
    return run.allocation == "parallel" and run.schedule != "reactive"


def plan_of_record(mission: MissionLike, chunks: Sequence[SchedulableChunk]) -> PlanChoice:
    """The plan of record the runner and the forecast follow (``run.schedule``, parallel
    allocation): ``"optimised"``: the optimised schedule's chunk -> (UAV, planned start);
    ``"best"``: the same only when its forecast ends no later than the reactive policy's
    (:func:`choose`); ``"reactive"`` or sequential allocation: none. ``chunks``: anything with
    ``chunk_id``, ``order``, ``depends_on``, ``path`` and ``material_m3`` (the runner's
    prepared chunks or the forecast's)."""
    from .forecast import fleet_from_mission, settings_from_mission

    run = mission.run
    if not solves_a_plan(run) or not chunks:
        return PlanChoice(None, None)
    work = [ChunkWork(c.chunk_id, c.order, tuple(c.depends_on), c.path, c.material_m3)
            for c in chunks]
    fleet, settings = fleet_from_mission(mission), settings_from_mission(mission)
    # "best": the reactive forecast does not need the schedule, so it runs beside the solver
    reactive = (_Background(reactive_forecast, work, fleet, settings)
                if run.schedule == "best" else None)
    try:
        result, _, _ = optimise(work, fleet, settings, time_limit=run.optimiser_time)
        if reactive is None:
            return PlanChoice(result.plan_of_record(), result)
        return choose(work, fleet, settings, result, reactive.result)
    finally:
        if reactive is not None:
            reactive.close()


def choose(chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav], settings: ScheduleSettings,
           result: OptimisedSchedule,
           reactive: Callable[[], tuple[Schedule | None, str | None]] | None = None
           ) -> PlanChoice:
    """Follow the optimised schedule only if that pays: forecast the print both ways and
    keep the plan of record when its forecast ends no later than the reactive policy's.

    The model keeps chunks apart by static working volumes, the flight by a check in space
    and time on the transits too, so a schedule that is short in the model can make UAVs wait
    for each other in flight (the pavilion with eight UAVs: 2887 s in the model, 3817 s
    forecast as the plan of record, 3001 s reactive). A forecast that fails (a deadlock of
    the live rule) counts as the longest; if both fail the plan of record stands.
    ``reactive``: gives the reactive forecast (:func:`reactive_forecast`) if it is already
    under way."""
    record = result.plan_of_record()
    planned, failed = None, []
    try:
        planned = simulate(chunks, fleet, settings, plan=record, plan_lands=result.landings())
    except FleetError as exc:
        failed.append(f"the forecast following it failed ({exc.message})")
    other, error = reactive() if reactive is not None else \
        reactive_forecast(chunks, fleet, settings)
    if other is None:
        failed.append(f"the reactive forecast failed ({error})")
        return PlanChoice(record, result, planned, "; ".join(failed))
    if planned is not None and planned.makespan <= other.makespan:
        return PlanChoice(record, result, planned)
    why = (f"the forecast following it ends at {planned.makespan:.0f} s, the reactive "
           f"policy's at {other.makespan:.0f} s" if planned is not None else failed[0])
    return PlanChoice(None, result, other,
                      f"the optimised schedule is not followed: {why}; the reactive policy "
                      "flies (run.schedule = \"best\")")


def reactive_forecast(chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav],
                      settings: ScheduleSettings) -> tuple[Schedule | None, str | None]:
    """The reactive policy's forecast, or None and the reason it failed (as text: it may
    come back from a worker process)."""
    try:
        return simulate(chunks, fleet, settings), None
    except FleetError as exc:
        return None, exc.message


class _Background(Generic[_T]):
    """``fn(*args)`` computed in a worker process (spawned: numba's threads do not survive a
    fork) while this one goes on; where no process can be started, or the worker dies before
    it answers (a crash, or a main module a spawned process cannot import, such as a script
    on stdin), the call runs here when its result is asked for.

    One process and a pipe rather than a ``multiprocessing.Pool``: a pool replaces a worker
    that dies at start-up with another for ever, and the result never comes."""

    def __init__(self, fn: Callable[..., _T], *args: object) -> None:
        import multiprocessing

        self._fn, self._args = fn, args
        self._proc: Any = None
        ctx = multiprocessing.get_context("spawn")
        self._recv, send = ctx.Pipe(duplex=False)
        try:
            proc = ctx.Process(target=_deliver, args=(send, fn, args), daemon=True)
            proc.start()
            self._proc = proc
        except (OSError, RuntimeError):
            self._recv.close()
        finally:
            send.close()

    def result(self) -> _T:
        try:
            while self._proc is not None:
                if self._recv.poll(0.1):
                    return cast(_T, self._recv.recv())
                if not self._proc.is_alive() and not self._recv.poll(0):
                    break  # ended without an answer
        except (OSError, EOFError, pickle.UnpicklingError):  # the worker died mid-answer
            pass
        finally:
            self.close()
        return self._fn(*self._args)

    def close(self) -> None:
        """Stop the worker (a result not asked for is dropped)."""
        if self._proc is not None:
            if self._proc.is_alive():
                self._proc.terminate()
            self._proc.join(timeout=5)
            self._proc = None
            self._recv.close()


def _deliver(conn: Any, fn: Callable[..., object], args: tuple[object, ...]) -> None:
    """The worker process's body: compute and send the result back."""
    conn.send(fn(*args))
    conn.close()


def geometry_schedule(result: OptimisedSchedule, chunks: Sequence[ChunkWork],
                      fleet: Sequence[FleetUav], settings: ScheduleSettings) -> Schedule:
    """An optimised schedule as a forecast :class:`Schedule` (table, Gantt, tracks)."""
    return to_schedule(result, sortie_geometry(chunks, fleet, settings), settings)
