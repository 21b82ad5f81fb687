"""The fleet policy's deconfliction, driven by the real links: the space-time check before a
sortie is dispatched, the ETA that picks the UAV, and the live hold/back-off rule.

The decisions are the policy's (:class:`FleetPolicy`), the same the forecast takes; this module
only builds what the policy looks at from the links and pilots (planned and flying tracks, the
live view of each UAV).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..flight.legs import ChunkPath, PolylinePath, ReferencePath
from ..scheduling.allocation import Job, UavRecord
from ..scheduling.deconfliction import LiveUav, uav_distance
from ..scheduling.policy import (
    DISPATCH_PERIOD,
    LIVE_PERIOD,
    live_priority,
    print_started,
    sample_track,
    stretch,
    vertical_motion,
)
from .runtime import (
    BASE_HOVER,
    DECONFLICT_WALL_MAX,
    HELD_REPORT_AFTER,
    UavRuntime,
)

VERDICT_KEPT = DISPATCH_PERIOD / 2  # s of vehicle time a pre-dispatch verdict is reused

if TYPE_CHECKING:
    from .runner import MissionRunner


def _sortie_path(self: MissionRunner, chunk_id: int, start_layer: int) -> ChunkPath:
    chunk = self.chunks[chunk_id]
    first = chunk.path.layers()[0]
    return chunk.path.from_layer(start_layer) if start_layer > first else chunk.path


def _position(self: MissionRunner, u: UavRuntime) -> np.ndarray:
    return u.link.latest.position if u.link.latest is not None else u.base


def _planned_pieces(self: MissionRunner, u: UavRuntime, chunk_id: int, start_layer: int,
                    here: np.ndarray | None = None) -> list[tuple[ReferencePath, float, float]]:
    """What ``u`` would fly for the chunk from ``here`` (its position): the corridor to the
    approach point, the print, the corridor home."""
    path = self._sortie_path(chunk_id, start_layer)
    here = self._position(u) if here is None else here
    start = np.asarray(path.sample(np.array([0.0]))[0][0])
    out = self._corridor(u, here, start)
    return [(out, 0.0, out.duration), (path, 0.0, path.duration),
            *self._home_piece(u, np.asarray(path.sample(np.array([path.duration]))[0][0]))]


def _home_piece(self: MissionRunner, u: UavRuntime, here: np.ndarray
                ) -> list[tuple[ReferencePath, float, float]]:
    home = self._corridor(u, here, u.base + [0, 0, BASE_HOVER])
    return [(home, 0.0, home.duration)]


def _corridor(self: MissionRunner, u: UavRuntime, a: np.ndarray, b: np.ndarray) -> PolylinePath:
    t = self.policy.transit
    return PolylinePath(self.policy.corridor_points(a, b, self._transit_altitude(u)),
                        t.speed, t.accel)


def _flying_pieces(self: MissionRunner, u: UavRuntime) -> list[tuple[ReferencePath, float, float]]:
    """The rest of what a flying UAV will fly at the planned pace: its current leg, then
    the print of its chunk if it is on its way there, then home. A UAV given a chunk but
    not on its way there yet flies the planned sortie: from the end of its take-off, or
    from where it is when it was given the chunk on its way home (the way home ends there:
    :func:`parking._fly_home`); the rest of its way home would miss the chunk it goes to.

    A leg handed to the pilot but not begun yet (it begins on the next sample) is flown from
    its start, and a UAV whose print has just ended flies home from there: ignoring either
    made a check depend on which task the event loop ran first, so two runs of the quick
    demo gave its third chunk out 14 s apart."""
    leg, od = u.pilot.leg, u.link.latest
    if leg is None or od is None:
        return []
    t_rel = 0.0 if leg.t0 is None else min(max(0.0, od.t - leg.t0), leg.path.duration)
    pieces: list[tuple[ReferencePath, float, float]] = [(leg.path, t_rel, leg.path.duration)]
    end = np.asarray(leg.path.sample(np.array([leg.path.duration]))[0][0])
    chunk = u.record.current_chunk
    if chunk is not None and leg.chunk_id != chunk:
        layer = self.allocator.jobs[chunk].next_layer
        if leg.kind == "takeoff":
            return pieces + self._planned_pieces(u, chunk, layer, end)
        return self._planned_pieces(u, chunk, layer, np.asarray(od.position))
    if chunk is not None and leg.kind != "print":
        path = self._sortie_path(chunk, self.allocator.jobs[chunk].next_layer)
        pieces.append((path, 0.0, path.duration))
        end = np.asarray(path.sample(np.array([path.duration]))[0][0])
    if chunk is not None:
        pieces += self._home_piece(u, end)
    elif leg.kind == "print" and not u.link_lost:  # done: home from here, as it will fly
        # (not a lost UAV: its last sample is stale, its failsafe holds and lands it, and a
        # way home forecast from that sample would start anew at every check)
        pieces += self._home_piece(u, np.asarray(od.position))
    return pieces


def _conflicts(self: MissionRunner, candidate: tuple[int, int, str],
               busy: Sequence[tuple[int, int, str]]) -> bool:
    """The policy's pre-dispatch check (:meth:`FleetPolicy.tracks_conflict`, the same the
    forecast asks): the candidate sortie flown from now at the planned pace against every
    other UAV in the air (the rest of its legs) or just given a chunk (its planned sortie),
    either allowed to drift ``PLAN_SLACK`` s. Verdicts are kept for half the dispatch period
    of vehicle time (the loop also asks after every event, more often than the situation
    changes). Until 2026-12-25 they were kept for a second of wall time: 20 s of vehicle time
    at 20x, so a sortie refused once waited that long however soon the way cleared."""
    chunk_id, start_layer, name = candidate
    key = (candidate, tuple(sorted(busy)))
    me = self.uavs[name]
    now = self._t(me)
    cached = self._verdicts.get(key)
    if cached is not None and 0.0 <= now - cached[0] < VERDICT_KEPT:
        return cached[1]
    mine = sample_track(self._planned_pieces(me, chunk_id, start_layer))
    given = {o: (c, k) for c, k, o in busy}
    verdict = False
    for other in self.uavs.values():
        if other is me:
            continue
        if other.airborne and other.pilot.leg is not None:
            pieces = self._flying_pieces(other)
        elif other.name in given:
            pieces = self._planned_pieces(other, *given[other.name])
        else:
            continue
        if pieces and self.policy.tracks_conflict(mine, sample_track(pieces)):
            verdict = True
            break
    self._verdicts[key] = (now, verdict)
    return verdict


def _rejoin_clear(self: MissionRunner, u: UavRuntime,
                  pieces: list[tuple[ReferencePath, float, float]]) -> bool:
    """The policy's rejoin check after a step aside (:meth:`FleetPolicy.rejoin_clear`, as the
    forecast asks it): the rest of ``u``'s sortie (``pieces``: the way back, the rest of the
    print, home) at the planned pace against the rest of every other flying UAV's."""
    theirs = []
    key = u.rejoin_wait or (math.inf, u.name)
    for other in self.uavs.values():
        if (other is u or not other.airborne or other.pilot.leg is None
                or not self.policy.rejoin_yields_to(key, other.rejoin_wait)):
            continue
        flying = self._flying_pieces(other)
        if flying:
            theirs.append(sample_track(flying))
    return self.policy.rejoin_clear(sample_track(pieces), theirs)


def _eta(self: MissionRunner, record: UavRecord, job: Job) -> float:
    """The policy's ETA of this UAV to the job's approach point (as the forecast asks)."""
    u = self.uavs[record.name]
    start = np.asarray(self._sortie_path(job.chunk_id, job.next_layer).sample(
        np.array([0.0]))[0][0])
    stage = np.array([start[0], start[1], max(self._transit_altitude(u), start[2])])
    return self.policy.eta(self._position(u), stage, start)


async def _deconflict(self: MissionRunner) -> None:
    """The policy's live rule (:meth:`FleetPolicy.decide_live`) on the flying UAVs' next
    stretch of reference: a UAV that would come closer than the separation holds where it
    is (its leg clock stops, extruder off), one in a higher UAV's way backs off along its
    leg (the clock runs backwards), and the policy's deadlock rule lets one UAV move when
    all hold. Also measures the clearance flown."""
    while True:  # on the vehicle clock (LIVE_PERIOD), as the allocation (_clock_tick)
        await self._clock_tick(LIVE_PERIOD, DECONFLICT_WALL_MAX)
        self.deconflict_step()


def deconflict_step(self: MissionRunner) -> dict[str, str]:
    """One decision of the live rule for every flying UAV (returned, and applied to the
    pilots)."""
    flying = [u for u in self.uavs.values() if u.airborne and not u.link_lost
              and u.link.latest is not None and u.pilot.streaming]
    if not self.policy.live_rule_applies(len(flying)):
        for u in flying:
            u.pilot.set_held(False)
        return {u.name: "go" for u in flying}
    pos = {u.name: u.odometry.position for u in flying}
    names = sorted(pos)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            d = float(uav_distance(pos[a], pos[b], self.shape)[0])
            self.min_separation = min(self.min_separation, d)
    acts = self.policy.decide_live([self._live_view(u) for u in flying])
    for u in flying:
        act = acts.get(u.name, "go")
        if act != "go" and not u.pilot.held:
            self.deconflict_holds += 1
            u.held_since = self._t(u)
        if act == "aside":
            u.step_aside = True  # the sortie suspends the print and flies the way aside
        u.pilot.set_held(act != "go", back=act == "back")
        self._report_long_hold(u, act)
    return acts


def _report_long_hold(self: MissionRunner, u: UavRuntime, act: str) -> None:
    """Tell the operator, once per hold, of a UAV the live rule has kept from going on for
    :data:`HELD_REPORT_AFTER` s (it spends its battery where it waits)."""
    if act == "go" or u.held_since is None:
        u.hold_reported = False
        return
    held = self._t(u) - u.held_since
    if held >= HELD_REPORT_AFTER and not u.hold_reported:
        u.hold_reported = True
        leg = u.pilot.leg
        self._event("warning", f"{u.name} held {held:.0f} s by the live rule "
                               f"({leg.kind if leg is not None else 'no leg'}, battery "
                               f"{u.link.status.battery_fraction:.0%})")


def _live_view(self: MissionRunner, u: UavRuntime) -> LiveUav:
    """The UAV as the policy's live rule sees it (the forecast builds the same view)."""
    leg, od = u.pilot.leg, u.odometry
    here = od.position
    chunk = u.record.current_chunk
    chain = self.allocator.chain(chunk) if chunk is not None else None
    kind = "home" if chunk is None else ("print" if leg is not None and leg.kind == "print"
                                         else "transit")
    held_s = self._t(u) - u.held_since if u.pilot.held and u.held_since is not None else 0.0
    at_altitude = float(here[2]) >= self._transit_altitude(u) - 1e-3
    if leg is None or leg.t0 is None:
        return LiveUav(u.name, here, here[None, :],
                       live_priority(kind, chain, at_altitude, held_s))
    t_rel = min(max(0.0, od.t - leg.t0), leg.path.duration)
    ahead, behind = stretch(leg.path, t_rel, leg.path.duration, self.policy.lookahead,
                            LIVE_PERIOD)
    priority = live_priority(kind, chain, at_altitude, held_s, vertical_motion(here, ahead),
                             kind != "print" or print_started(leg.path, t_rel))
    return LiveUav(u.name, here, ahead, priority, behind,
                   may_step_aside=kind == "print" and not u.step_aside,
                   stalled_s=u.pilot.stalled_s,
                   stepping_aside=u.step_aside or leg.meta.get("aside") == "up")
