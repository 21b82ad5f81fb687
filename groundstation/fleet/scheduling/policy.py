"""The fleet's rules in one place, for the forecast and the flight alike.

The forecast (:mod:`.forecast`) is this policy driven by a simulated clock and simulated
vehicles; the runner (:mod:`groundstation.fleet.run.runner`) is the same policy driven by the
real links. Whatever one of them decides from a number or a rule here, the other decides the
same way, so the expected schedule cannot deadlock where the flight would not, or the reverse.

What lives here:

* the space one UAV occupies (:class:`UavShape` with the mission's ``run.body_radius``),
* transit geometry: every UAV has its own transit altitude, stacked one step (extruder, body,
  rod, separation and a margin) apart above the highest body position of any print path,
* the transit timing (trapezoidal profile, :data:`TRANSIT_SPEED`, :data:`TRANSIT_ACCEL`),
* the battery model (``battery_wh`` spent at :data:`HOVER_POWER_W`),
* when the live hold rule applies (parallel allocation with at least two UAVs in the air) and
  what it decides, deadlocks included (:meth:`FleetPolicy.decide_live`),
* the service decision (:meth:`FleetPolicy.needs_service`).

Every duration here is vehicle time (s); the runner converts nothing but wall-clock bounds.

Pure: numpy only, no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .allocation import Allocator, UavRecord
from .deconfliction import (
    LiveUav,
    UavShape,
    evenly_resampled,
    live_actions,
    tracks_clearance,
    uav_distance,
)

HOVER_POWER_W = 250.0  # the emulator's default hover power: endurance = energy / power
TRANSIT_SPEED = 0.6  # m/s: take-off, transit and return legs
TRANSIT_ACCEL = 0.4  # m/s^2
ALTITUDE_MARGIN = 0.1  # m added to each altitude step over the bare separation (sampling slack)
LIVE_MARGIN = 0.05  # m the live rule keeps over the separation
LOOKAHEAD = 2.0  # s of each UAV's reference the live rule checks ahead
IDLE_HOVER_MAX = 15.0  # s an idle UAV hovers above its pad for the next chunk before it lands
PLAN_SLACK = 5.0  # s either way the pre-dispatch check allows a sortie to drift
# s of vehicle time between two allocation rounds when nothing changed (a refused sortie is
# tried again so often); forecast and runner alike
DISPATCH_PERIOD = 2.0
# s of vehicle time between two decisions of the live rule in flight (the forecast decides at
# each of its steps)
LIVE_PERIOD = 0.25
# What a sortie spends beyond its transit profiles, as the runner flies it and the emulator
# answers (measured on the three-rings flight of tests/test_run_fleet_schedule.py, where every
# land-service-take-off cycle came out 6.8 s longer than planned without them):
# leaving the pad: arming, the take-off leg (0.5 m/s climb, 1 s hold) and the transit's end
# hold, against the plain transit profile (3.0 s); back on the pad: touch-down to disarmed
# (the land detector, 2.6 s) and the service handing the UAV back (1.2 s).
TAKEOFF_OVERHEAD = 3.0
LANDING_OVERHEAD = 3.8
FORECAST_STEP = 0.5  # s between the samples of a forecast track
STEP_ASIDE_AFTER = 20.0  # s a printer may gain no ground before it steps aside (step_aside)
RUN_UP = 1.0  # s of its path a printer coming back from a step aside retraces, extruder off


@dataclass(frozen=True)
class TransitModel:
    """How transits are flown: speed and acceleration of the trapezoidal profile (m/s, m/s^2)."""

    speed: float = TRANSIT_SPEED
    accel: float = TRANSIT_ACCEL

    def time(self, length: float) -> float:
        """Duration of one straight segment from rest to rest (s)."""
        a, v = self.accel, self.speed
        if length <= v * v / a:
            return 2.0 * float(np.sqrt(max(length, 0.0) / a))
        return length / v + v / a


def endurance_s(battery_wh: float, hover_power_w: float = HOVER_POWER_W) -> float:
    """Seconds of flight a full battery gives at hover power."""
    return battery_wh * 3600.0 / hover_power_w


def battery_drain_per_s(battery_wh: float, hover_power_w: float = HOVER_POWER_W) -> float:
    """Battery fraction used per second of flight (the allocator's estimate before telemetry
    refines it)."""
    return 1.0 / endurance_s(battery_wh, hover_power_w)


def shape_from_mission(mission: Any) -> UavShape:
    """The space one UAV of the mission occupies: body radius from ``run.body_radius``, the
    extruder's length, and the largest tilt the NMPC may command (roll and pitch bounds)."""
    n = mission.nmpc
    return UavShape(body_radius=mission.run.body_radius, extruder_length=mission.extruder.length,
                    max_tilt=max(abs(x) for x in (*n.u_min[1:], *n.u_max[1:])))


@dataclass(frozen=True)
class FleetPolicy:
    """The rules of one mission's fleet (see the module docstring)."""

    allocation: str = "parallel"
    separation: float = 1.0
    shape: UavShape = field(default_factory=UavShape)
    transit: TransitModel = field(default_factory=TransitModel)
    live_margin: float = LIVE_MARGIN
    lookahead: float = LOOKAHEAD
    takeoff_overhead: float = TAKEOFF_OVERHEAD  # s added to a sortie leaving the pad
    landing_overhead: float = LANDING_OVERHEAD  # s added to a sortie ending on the pad

    @classmethod
    def from_mission(cls, mission: Any) -> FleetPolicy:
        return cls(allocation=mission.run.allocation, separation=mission.run.separation,
                   shape=shape_from_mission(mission))

    # -- transit geometry ------------------------------------------------------------------------
    @property
    def altitude_step(self) -> float:
        """Vertical distance between two UAVs' transit altitudes (m): one UAV (extruder, body,
        rod) plus the separation, so two UAVs crossing at their own altitudes never meet."""
        s = self.shape
        return (s.extruder_length + s.body_radius + s.rod_radius + self.separation
                + ALTITUDE_MARGIN)

    def transit_altitude(self, index: int, print_top: float) -> float:
        """Transit altitude of the UAV with this fleet index (m), above ``print_top``, the
        highest body position of any print path: one step above it, then one step per UAV."""
        return print_top + (index + 1) * self.altitude_step

    def corridor_points(self, a: np.ndarray, b: np.ndarray, altitude: float) -> np.ndarray:
        """Climb from ``a`` to ``altitude``, cross, descend to ``b`` (never lower than either)."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        z = max(altitude, a[2], b[2])
        return np.array([a, [a[0], a[1], z], [b[0], b[1], z], b])

    def step_aside_points(self, here: np.ndarray, resume: np.ndarray, altitude: float,
                          refuge: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The way of a printer stepping aside (:meth:`step_aside`): straight up from ``here``
        to ``altitude`` and over to above ``refuge`` (its own pad), then back over to above
        ``resume`` and down to it.

        Why over its pad and not just straight up: a neighbour printing beside it (closer than
        the separation plus both bodies) climbs out past it at the end of its chunk, and two
        UAVs in columns that close can never pass each other vertically; the one up there
        could not come down either, with the neighbour still below (the forecast deadlock of
        docs/fleet.md). Nobody else climbs or descends over a UAV's own pad, and the stacked
        altitudes keep its crossings clear of every other transit."""
        here = np.asarray(here, dtype=float)
        over = np.array([refuge[0], refuge[1], max(altitude, here[2])])
        return (self.corridor_points(here, over, altitude),
                self.corridor_points(over, resume, altitude))

    def way_aside(self, here: np.ndarray, path: Any, at: float, altitude: float,
                  refuge: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """A printer stopped ``at`` s along its print ``path``: the points of its way up and
        over to its ``refuge`` and of its way back (:meth:`step_aside_points`), and where along
        the path it resumes, :data:`RUN_UP` s before where it stopped (forecast and runner
        alike)."""
        resume_s = max(0.0, at - RUN_UP)
        resume = np.asarray(path.sample(np.array([resume_s]))[0][0], dtype=float)
        return (*self.step_aside_points(here, resume, altitude, refuge), resume_s)

    def rejoin_clear(self, mine: tuple[np.ndarray, np.ndarray],
                     theirs: Sequence[tuple[np.ndarray, np.ndarray]]) -> bool:
        """Whether a printer waiting over its pad after a step aside may fly back: the rest of
        its sortie from now (``mine``: the way back, the rest of the print, home) passes the
        pre-dispatch check (:meth:`tracks_conflict`) against the rest of every other flying
        UAV's (``theirs``), as a chunk given out anew would. So the neighbour it made way for
        prints on and climbs out before it comes back: coming back beside it while that one
        still prints, each would stand in the other's way again, one a step on and a step
        back for ever (docs/fleet.md)."""
        return not any(self.tracks_conflict(mine, other) for other in theirs)

    @staticmethod
    def rejoin_yields_to(mine: tuple[float, str], theirs: tuple[float, str] | None) -> bool:
        """Whether a printer waiting to rejoin (``mine``: when it stepped aside, its name)
        checks its way back against another UAV's (:meth:`rejoin_clear`): always, unless that
        one waits to rejoin too (``theirs``, else None) and stepped aside later. Two waiting
        printers whose ways back cross would otherwise each wait for the other for ever; the
        first to step aside goes back first, the later one waits for it."""
        return theirs is None or theirs < mine

    def eta(self, position: np.ndarray, stage: np.ndarray, start: np.ndarray) -> float:
        """Estimated flight time (s) from ``position`` up to the staging point ``stage`` above a
        chunk and down to its approach point ``start`` (the allocator's ETA)."""
        p, t = np.asarray(position, dtype=float), self.transit
        return (t.time(abs(stage[2] - p[2])) + t.time(float(np.hypot(*(stage[:2] - p[:2]))))
                + t.time(stage[2] - start[2]))

    # -- the pre-dispatch check ------------------------------------------------------------------
    def tracks_conflict(self, mine: tuple[np.ndarray, np.ndarray],
                        theirs: tuple[np.ndarray, np.ndarray],
                        slack: float = PLAN_SLACK) -> bool:
        """Whether two forecast tracks ``(t, p)`` (same time origin; ``mine`` evenly spaced)
        come within ``separation + live_margin`` (plus each track's sampling error) when either
        runs ``slack`` s early or late: the check before a chunk is given out, a check in space
        and time (two sorties over the same wall may overlap if they are never there together).
        The live rule asks for the same distance, so sorties it lets go do not make each other
        wait."""
        need = (self.separation + self.live_margin + sampling_error(mine)
                + sampling_error(theirs))
        return tracks_clearance(mine, theirs, self.shape, slack, need) < need

    # -- the live rule ---------------------------------------------------------------------------
    def live_rule_applies(self, flying: int) -> bool:
        """Only UAVs printing together need it: in sequential mode one prints at a time and the
        stacked transit altitudes keep the others apart (two UAVs holding for each other near a
        pad after a failsafe landing would otherwise wait for ever)."""
        return self.allocation == "parallel" and flying > 1

    def decide_live(self, uavs: Sequence[LiveUav]) -> dict[str, str]:
        """``"go"``, ``"hold"``, ``"back"`` or ``"aside"`` for every UAV this step.

        The rule (:func:`deconfliction.live_actions`, ``back_off="in_way"``): in priority order a
        UAV goes on if its next stretch keeps ``separation + live_margin`` from the others; a
        UAV standing in a higher one's way backs off along its way back (``behind``) if that is
        clear. If nobody of a group that could meet moves (:meth:`held_groups`), the deadlock
        rule (:meth:`break_deadlock`) picks one of it.
        Then the step-aside rule (:meth:`step_aside`) may send one stalled printer up.
        """
        acts = live_actions(uavs, self.separation, self.shape, self.live_margin,
                            back_off="in_way")
        for group in self.held_groups(uavs, acts):
            self.break_deadlock(group, acts)
        self.step_aside(uavs, acts)
        return acts

    def held_groups(self, uavs: Sequence[LiveUav], acts: Mapping[str, str]
                    ) -> list[list[LiveUav]]:
        """The groups of UAVs that hold each other up while the rest of the fleet may move on.

        Two UAVs are in one group when they could meet this step: their clearance now is less
        than ``separation + live_margin`` plus how far each could move (its longest stretch,
        ahead or back). A group all of whose members hold is a deadlock even if UAVs elsewhere
        move (the pavilion: two printers on one wall held each other 420 s while the other two
        printed on, so "every UAV holds" never came). Any UAV outside a group stays beyond
        every member's reach, so the move the deadlock rule picks inside it cannot come near
        them."""
        need = self.separation + self.live_margin
        reach = [max([0.0] + [float(np.linalg.norm(np.asarray(p, float).reshape(-1, 3)
                                                   - np.asarray(u.position, float), axis=1).max())
                              for p in (u.ahead, u.behind) if p is not None and len(p)])
                 for u in uavs]
        group = list(range(len(uavs)))  # union-find over the "could meet" pairs

        def root(i: int) -> int:
            while group[i] != i:
                group[i] = group[group[i]]
                i = group[i]
            return i

        for i, a in enumerate(uavs):
            for j in range(i + 1, len(uavs)):
                b = uavs[j]
                gap = float(uav_distance(np.asarray(a.position, float),
                                         np.asarray(b.position, float), self.shape)[0])
                if gap < need + reach[i] + reach[j]:
                    group[root(i)] = root(j)
        members: dict[int, list[LiveUav]] = {}
        for i, u in enumerate(uavs):
            members.setdefault(root(i), []).append(u)
        return [g for g in members.values()
                if len(g) > 1 and all(acts.get(u.name) == "hold" for u in g)]

    def step_aside(self, uavs: Sequence[LiveUav], acts: dict[str, str]) -> None:
        """Two printers can block each other where neither can leave the other's way along
        its own path: one has just come down at the start of its chunk (no way back), or
        both are mid-layer and the deadlock rule moves one a step on and the live rule a step
        back, for ever, while others still move. So a printer that has gained no ground for
        :data:`STEP_ASIDE_AFTER` and is not let go now steps aside (``"aside"``: it holds
        this step, then climbs straight up to its own altitude with its extruder off, crosses
        to above its own pad (:meth:`step_aside_points`), waits there until the rest of its
        sortie clears the others' (:meth:`rejoin_clear`), comes back down to where it stopped
        and prints on from there). One at a time, the lowest by
        priority, and none while another is on its way up and moving: the printer it blocked
        is let go once it is out of the way, and both stepping aside would only lose time.
        One held on its way up (a printer beside its climb, which the live rule backs off and
        holds by turns) keeps nobody from stepping aside: the two waited for each other for
        1100 s on the pavilion, until the climber's battery ran out."""
        if any(u.stepping_aside and acts.get(u.name) == "go" for u in uavs):
            return
        stalled = [u for u in uavs if u.may_step_aside and acts.get(u.name) != "go"
                   and u.stalled_s >= STEP_ASIDE_AFTER]
        if stalled:
            acts[min(stalled, key=lambda u: (u.priority, u.name)).name] = "aside"

    def break_deadlock(self, uavs: Sequence[LiveUav], acts: dict[str, str]) -> None:
        """Every UAV of ``uavs`` (a group of :meth:`held_groups`) holds: none of them would
        ever move again. Documented rule, in two steps.

        1. The first UAV by priority whose next stretch keeps at least the clearance it has now
           from where the others stand (or the separation, if it has more) goes: moving it
           can only make room (two UAVs side by side, both moving parallel, for instance).
        2. Otherwise (two UAVs moving straight towards each other, such as one directly above
           another that climbs towards it) the lowest-priority UAV with a way back
           (``behind``) that increases its clearance backs off along it; priorities are
           distinct, so exactly one of the two yields and the other's way opens.
        """
        ordered = sorted(uavs, key=lambda x: (-x.priority, x.name))
        for u in ordered:
            others = [o.position for o in uavs if o is not u]
            if not others or len(u.ahead) == 0:
                continue
            here = self._clearance(u.position, others)
            along = self._clearance(u.ahead, others)
            if along >= min(here, self.separation) - 1e-6:
                acts[u.name] = "go"
                return
        for u in reversed(ordered):
            others = [o.position for o in uavs if o is not u]
            if not others or u.behind is None or len(u.behind) == 0:
                continue
            here = self._clearance(u.position, others)
            back = self._clearance(np.asarray(u.behind)[-1:], others)
            if back > here + 1e-6:
                acts[u.name] = "back"
                return

    def _clearance(self, points: np.ndarray, others: Sequence[np.ndarray]) -> float:
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        return min(float(uav_distance(pts, np.broadcast_to(p, pts.shape), self.shape).min())
                   for p in others)

    # -- service ---------------------------------------------------------------------------------
    def needs_service(self, allocator: Allocator, record: UavRecord,
                      fleet: Sequence[UavRecord] = (), soon: Collection[int] = ()) -> bool:
        """Whether a UAV idle on its pad is serviced now: not if it is as good as fresh, else
        the allocator's rule (no job would come to it, :meth:`Allocator.needs_service`)."""
        if Allocator.as_good_as_fresh(record):
            return False
        return allocator.needs_service(record, fleet, soon)


TIER = 1e6  # live priority tiers: printing, climbing out, at one's altitude, in a column
BACK_OFF_AFTER = 5.0  # s held on a transit before it gives way to everyone (breaks rings)
CLIMB_EPS = 1e-3  # m: a stretch ending this much higher than the UAV is a climb


def vertical_motion(here: np.ndarray, ahead: np.ndarray) -> str:
    """``"up"``, ``"down"`` or ``"level"``: where a UAV's next stretch takes it vertically
    (from where it is to the stretch's end; an empty stretch is level)."""
    pts = np.asarray(ahead, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return "level"
    dz = float(pts[-1, 2]) - float(np.asarray(here, dtype=float)[2])
    return "up" if dz > CLIMB_EPS else "down" if dz < -CLIMB_EPS else "level"


def print_started(path: Any, s: float) -> bool:
    """Whether a print ``s`` s along its path has reached its first bead: before it, on the
    way down to the chunk's start, nothing is laid and the UAV can still go back up."""
    beads = getattr(path, "extrude_intervals", None)  # the slicer's TimedPath keeps them
    if beads is None or len(beads) == 0:
        return True
    return s >= float(beads[0][0]) - 1e-9


def live_priority(kind: str, chain: float | None, at_altitude: bool, held_s: float,
                  motion: str = "level", started: bool = True) -> float:
    """Live priority of a UAV (higher goes first), for the forecast and the runner alike.

    ``kind``: ``"print"``, ``"stage"`` (waiting above a chunk), ``"transit"`` (on its way to a
    chunk, take-off and descent included) or ``"home"`` (no chunk); ``motion``: where its next
    stretch goes (:func:`vertical_motion`). Printing UAVs go first; then those climbing out to
    their altitude, which leave the structure and free the way of those coming; then those
    waiting or level at their own altitude; then those in a column or coming down into one.
    Within a tier the longest critical chain (``chain``, s) goes first. A UAV held for
    :data:`BACK_OFF_AFTER` on a transit gives way to all (a ring of UAVs waiting on each other
    opens), except a climbing one: an arrival it let pass would stand in its column again.

    The tier depends on the direction of the UAV's way, not on its altitude alone, so a UAV
    backing up its descent keeps its tier: one that ranked first at the top of its column and
    last one step down would go down and back up for ever (the livelock of docs/fleet.md).

    A print not ``started`` (:func:`print_started`: still coming down to its first bead) ranks
    as a transit coming down: it can go back up, while a printer beside it that is climbing
    out of its way, or printing, cannot wait for ever (the step-aside deadlock of
    docs/fleet.md: a printer stepping aside straight up below one coming down to its chunk).
    """
    p = chain if chain is not None else -1.0
    if kind == "print" and not started:
        kind = "transit"
    if kind == "print":
        return 3 * TIER + p
    if kind == "stage":
        return 2 * TIER + p
    if motion == "up" and not at_altitude:
        return 2.5 * TIER + p
    tier = 2 if at_altitude and motion != "down" else 1
    if kind == "home" and tier == 1:
        p = TIER / 2
    if held_s >= BACK_OFF_AFTER:
        tier = 0
    return tier * TIER + p


def stretch(path: Any, s: float, end: float, lookahead: float, step: float
            ) -> tuple[np.ndarray, np.ndarray | None]:
    """The live rule's view of a leg at progress ``s`` (s) of ``end``: the body positions over
    the next ``lookahead`` (ahead) and over the last ``step`` backwards (its way back; None at
    the leg's start)."""
    ahead = np.asarray(path.sample(np.linspace(s, min(end, s + lookahead), 6))[0], dtype=float)
    behind = None
    if s > 0:
        behind = np.asarray(path.sample(np.linspace(s, max(0.0, s - step), 3))[0], dtype=float)
    return ahead, behind


def sampling_error(track: tuple[np.ndarray, np.ndarray]) -> float:
    """Half the largest move between two samples of a track: how far it may be from them."""
    p = track[1]
    return 0.5 * float(np.linalg.norm(np.diff(p, axis=0), axis=1).max()) if len(p) > 1 else 0.0


def sample_track(pieces: Sequence[tuple[Any, float, float]], dt: float = FORECAST_STEP
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Evenly spaced ``(t, p)`` of flying ``pieces`` one after the other from t = 0: each piece
    is ``(path, from_s, to_s)``, a timed path flown between those times at the planned pace."""
    ts, ps, t = [], [], 0.0
    for path, s0, s1 in pieces:
        if s1 <= s0:
            continue
        tau = np.append(np.arange(s0, s1, dt), s1)
        ts.append(t + tau - s0)
        ps.append(np.asarray(path.sample(tau)[0], dtype=float))
        t += s1 - s0
    if not ts:
        return np.zeros(0), np.zeros((0, 3))
    t_all, keep = np.unique(np.concatenate(ts), return_index=True)
    return evenly_resampled(t_all, np.vstack(ps)[keep], dt)  # from t = 0


def print_top(paths: Sequence[Any]) -> float:
    """Highest body position of any print path (m)."""
    tops = [float(np.max(np.asarray(p.p)[:, 2])) for p in paths]
    return max(tops) if tops else -math.inf
