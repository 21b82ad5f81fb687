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

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..flight.legs import PolylinePath
from .deconfliction import WorkingVolume, volume_clearance
from .forecast import ChunkWork, FleetUav, Schedule, ScheduleSettings, SortieRecord
from .optimiser import (
    DEFAULT_TIME_LIMIT,
    OptimisedSchedule,
    Problem,
    Task,
    Vehicle,
    as_hint,
    solve,
)
from .policy import FleetPolicy, TransitModel
from .sortie_space import ChunkPaths, SortieSpace


@dataclass
class SortieGeometry:
    """The fleet's sortie space over one plan, and what the model was built from."""

    space: SortieSpace
    paths: ChunkPaths
    fleet: tuple[FleetUav, ...]
    chunks: dict[int, ChunkWork]
    transit_speed: float
    transit_accel: float

    def legs(self, uav: FleetUav, chunk_id: int) -> list[PolylinePath | object]:
        """Out to the staging point, down, the print path, home: the sortie as flown."""
        path = self.paths.get(chunk_id, self._first_layer(chunk_id))
        start = np.asarray(path.p)[0]
        end = np.asarray(path.p)[-1]
        stage = self.space.staging_point(uav.name, chunk_id, self._first_layer(chunk_id))
        out = self.space.corridor(uav.name, np.asarray(uav.base, dtype=float), stage)
        down = PolylinePath(np.array([stage, start]), self.transit_speed, self.transit_accel)
        home = self.space.corridor(uav.name, end, np.asarray(uav.base, dtype=float))
        return [out, down, path, home]

    def _first_layer(self, chunk_id: int) -> int:
        return self.chunks[chunk_id].path.layers()[0]


def sortie_geometry(chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav],
                    settings: ScheduleSettings) -> SortieGeometry:
    paths = ChunkPaths({c.chunk_id: c.path for c in chunks})
    policy = FleetPolicy(settings.policy, settings.separation, settings.shape,
                         TransitModel(settings.transit_speed, settings.transit_accel),
                         settings.live_margin, settings.lookahead)
    space = SortieSpace(paths, [u.name for u in fleet], policy)
    return SortieGeometry(space, paths, tuple(fleet), {c.chunk_id: c for c in chunks},
                          settings.transit_speed, settings.transit_accel)


def chunk_volumes(geometry: SortieGeometry) -> dict[int, WorkingVolume]:
    """Each chunk's working volume: its print path and the columns above its two ends up to
    the lowest transit altitude (where descending and climbing UAVs pass printing ones)."""
    space = geometry.space
    lowest = space.policy.transit_altitude(0, space.top)
    out = {}
    for cid in geometry.chunks:
        p = np.asarray(geometry.paths.get(cid, geometry._first_layer(cid)).p, dtype=float)
        columns = [np.array([q, [q[0], q[1], max(lowest, q[2])]]) for q in (p[0], p[-1])]
        out[cid] = WorkingVolume.from_paths([p, *columns], space.shape)
    return out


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
    starts = [float(np.asarray(c.path.p)[0][2]) for c in chunks]
    approach = space.transit.time(lowest - min(starts))
    tasks = tuple(Task(c.chunk_id, float(c.path.duration), c.material_m3, tuple(c.depends_on))
                  for c in chunks)
    vehicles = tuple(Vehicle(u.name, u.material_m3, u.endurance_s * (1 - settings.battery_reserve))
                     for u in fleet)
    problem = Problem(tasks, vehicles, out_s, back_s, conflict_pairs(geometry, settings),
                      settings.service_time, 0.0, approach)
    return problem, geometry


def to_schedule(result: OptimisedSchedule, geometry: SortieGeometry,
                settings: ScheduleSettings) -> Schedule:
    """The optimised schedule as a forecast :class:`Schedule`, with tracks at the planned pace
    (each UAV takes off so as to reach the print start exactly at the planned time)."""
    by_name = {u.name: u for u in geometry.fleet}
    dt = settings.forecast_step
    pieces: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {u.name: [] for u in geometry.fleet}
    records = []
    for s in result.sorties:
        uav = by_name[s.uav]
        legs = geometry.legs(uav, s.chunk_id)
        t = s.start - legs[0].duration - legs[1].duration
        for leg in legs:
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


def optimise(chunks: Sequence[ChunkWork], fleet: Sequence[FleetUav], settings: ScheduleSettings,
             hint: Schedule | None = None, time_limit: float = DEFAULT_TIME_LIMIT,
             workers: int = 2) -> tuple[OptimisedSchedule, Schedule, Problem]:
    """Solve the model for the plan (``hint``: a schedule to start from, e.g. the reactive
    forecast's); return the solver's result, the same as a forecast schedule, and the model."""
    problem, geometry = build_problem(chunks, fleet, settings)
    result = solve(problem, as_hint(hint.sorties) if hint is not None else None,
                   time_limit=time_limit, workers=workers)
    return result, to_schedule(result, geometry, settings), problem
