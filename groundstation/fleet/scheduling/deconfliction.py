"""Keeping UAVs apart: what a UAV occupies, the volume a sortie sweeps, and the live wait rule.

A UAV flies level enough that its occupied space is a body sphere (radius ``body_radius`` around
the body centre, propellers included) and the extruder below it: a vertical rod from the body
centre down to the tip, ``extruder_length`` long, ``extruder_radius`` thick plus what a tilt of
``max_tilt`` swings it sideways. Two UAVs are ``separation`` apart when the closest points of
these shapes are, so bodies and extruders both count.

Three uses, all pure numpy:

* :func:`uav_distance`: clearance between UAVs at given body positions (vectorised), used by the
  schedule simulation and the benchmark to measure the minimum separation actually flown.
* :class:`WorkingVolume` and :func:`volumes_conflict`: the space a sortie sweeps (transit in,
  print, transit out), sampled along its timed paths. Two sorties whose volumes keep the
  separation can run at the same time whatever their relative timing; the live rule checks
  each UAV's next stretch this way. (The allocator's check before handing out a chunk is in
  space and time: :func:`tracks_clearance`, through the fleet policy.)
* :func:`live_actions`: each control step, the next stretch of every
  UAV's reference is checked against the others'; where two would come closer than the
  separation the lower-priority UAV holds at its current point or backs off along its own way,
  so drift, slow-downs and delays cannot cause a conflict.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .clearance_kernel import evenly_spaced, horizontal_gap, shifted_clearance

Sortie = tuple[int, int, str]  # chunk_id, start_layer, uav name
SWEEP_STEP = 0.05  # m between the samples of a swept volume (its error is at most half of it)
# m a UAV standing in a higher one's way may come closer to that way while moving out of it (a
# liveness rule only: the separation from every decided UAV is checked in full). Climbing
# straight up beside a UAV whose way lies a few cm higher passes a millimetre closer to it on
# its way out; without this slack a printer stepping aside on the pavilion was held there 420 s.
WAY_SLACK = 0.02


@dataclass(frozen=True)
class UavShape:
    """The space one UAV occupies around its body centre (m, rad)."""

    body_radius: float = 0.3
    extruder_length: float = 0.5
    extruder_radius: float = 0.02
    max_tilt: float = 0.2  # the NMPC's attitude bound: the tip swings l_ex sin(tilt) sideways

    @property
    def rod_radius(self) -> float:
        """Extruder radius including the sideways swing of the tip at the largest tilt."""
        return self.extruder_radius + self.extruder_length * math.sin(self.max_tilt)

    @property
    def reach(self) -> float:
        """Largest horizontal extent from the body axis (for broad-phase searches)."""
        return max(self.body_radius, self.rod_radius)


def _vertical_gap(a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray,
                  b_hi: np.ndarray) -> np.ndarray:
    """Vertical distance between z intervals [a_lo, a_hi] and [b_lo, b_hi] (0 if they overlap)."""
    gap: np.ndarray = np.maximum(0.0, np.maximum(a_lo - b_hi, b_lo - a_hi))
    return gap


def uav_distance(pa: np.ndarray, pb: np.ndarray, shape: UavShape = UavShape(),
                 shape_b: UavShape | None = None) -> np.ndarray:
    """Clearance (m) between UAVs with body centres ``pa`` and ``pb`` ((n, 3) each, or (3,)).

    Each UAV is its body sphere plus its extruder rod; the clearance is the smallest of the four
    part-to-part distances (negative when they overlap). Both parts are vertical segments with
    a radius (the sphere is a segment of length zero), so the distance is exact.
    """
    sb = shape_b or shape
    pa = np.atleast_2d(np.asarray(pa, dtype=float))
    pb = np.atleast_2d(np.asarray(pb, dtype=float))
    dxy = np.hypot(pa[:, 0] - pb[:, 0], pa[:, 1] - pb[:, 1])
    za, zb = pa[:, 2], pb[:, 2]
    parts_a = ((za, za, shape.body_radius), (za - shape.extruder_length, za, shape.rod_radius))
    parts_b = ((zb, zb, sb.body_radius), (zb - sb.extruder_length, zb, sb.rod_radius))
    best = np.full(len(dxy), np.inf)
    for lo_a, hi_a, ra in parts_a:
        for lo_b, hi_b, rb in parts_b:
            gap = _vertical_gap(lo_a, hi_a, lo_b, hi_b)
            best = np.minimum(best, np.hypot(dxy, gap) - ra - rb)
    return best


def resample_polyline(points: np.ndarray, step: float = SWEEP_STEP) -> np.ndarray:
    """Points along a polyline no more than ``step`` apart (the corners kept)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) < 2:
        return pts.copy()
    seg = np.diff(pts, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step).astype(int))
    # every segment i split into n[i] equal parts, all segments at once
    which = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(len(which)) - np.repeat(np.cumsum(n) - n, n) + 1) / np.repeat(n, n)
    return np.vstack([pts[:1], pts[which] + seg[which] * frac[:, None]])


def thin_points(points: np.ndarray, step: float = SWEEP_STEP) -> np.ndarray:
    """The polyline through ``points`` resampled at most ``step`` apart, without the repeats
    of a UAV standing still (a held UAV's samples are all one point)."""
    dense = resample_polyline(np.asarray(points, dtype=float).reshape(-1, 3), step)
    if len(dense) < 2:
        return dense
    moved = np.linalg.norm(np.diff(dense, axis=0), axis=1) > 1e-9
    kept: np.ndarray = dense[np.concatenate([[True], moved])]
    return kept


@dataclass
class WorkingVolume:
    """The body positions a sortie passes through, at most ``SWEEP_STEP`` apart.

    With the shape, this is the volume swept by body and extruder. ``tolerance`` covers the
    sampling (half a step), so a check on the samples is a check on the continuous sweep.
    """

    points: np.ndarray
    shape: UavShape = field(default_factory=UavShape)
    tolerance: float = SWEEP_STEP / 2
    _tree: cKDTree | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_paths(cls, paths: Iterable[np.ndarray], shape: UavShape = UavShape()
                   ) -> WorkingVolume:
        """The volume swept along consecutive body-position polylines (transit, print, ...)."""
        parts = [thin_points(p) for p in paths if len(p)]
        pts = np.vstack(parts) if parts else np.zeros((0, 3))
        return cls(pts, shape)

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.points[:, :2]) if len(self.points) else cKDTree(
                np.zeros((0, 2)))
        return self._tree

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds of the body centres."""
        return self.points.min(axis=0), self.points.max(axis=0)


def volume_clearance(a: WorkingVolume, b: WorkingVolume, limit: float) -> float:
    """Smallest clearance between any UAV pose of ``a`` and any of ``b``, less the tolerances.

    Only pairs whose horizontal distance could give a clearance below ``limit`` are examined;
    if there are none the result is ``limit`` (the volumes are at least that far apart).
    """
    if len(a.points) == 0 or len(b.points) == 0:
        return limit
    reach = limit + a.shape.reach + b.shape.reach + a.tolerance + b.tolerance
    lo_a, hi_a = a.bounds()
    lo_b, hi_b = b.bounds()
    if np.any(lo_a[:2] - hi_b[:2] > reach) or np.any(lo_b[:2] - hi_a[:2] > reach):
        return limit
    if len(a.points) * len(b.points) <= 4096:
        ia, ib = (g.ravel() for g in np.meshgrid(np.arange(len(a.points)),
                                                  np.arange(len(b.points)), indexing="ij"))
    else:
        pairs = a.tree.sparse_distance_matrix(b.tree, reach, output_type="ndarray")
        if len(pairs) == 0:
            return limit
        ia, ib = pairs["i"], pairs["j"]
    d = uav_distance(a.points[ia], b.points[ib], a.shape, b.shape) - a.tolerance - b.tolerance
    return float(min(limit, d.min()))


def volumes_conflict(a: WorkingVolume, b: WorkingVolume, separation: float) -> bool:
    """True if two UAVs sweeping ``a`` and ``b`` could ever come closer than ``separation``."""
    return volume_clearance(a, b, separation + 1e-9) < separation


# -- the live rule -------------------------------------------------------------------------------
@dataclass(frozen=True)
class LiveUav:
    """One UAV as the live check sees it each control step.

    ``position``: where it is now (body centre). ``ahead``: the body positions its reference
    goes through over the look-ahead (from its current progress; empty when it holds still).
    ``priority``: higher goes first (the runner uses the chunk's critical-chain length).
    """

    name: str
    position: np.ndarray
    ahead: np.ndarray
    priority: float
    behind: np.ndarray | None = None  # the way back to a safe point (reverse of the last stretch)
    may_step_aside: bool = False  # printing: it may leave its path straight up and come back
    stalled_s: float = 0.0  # s its leg has gone without new ground
    stepping_aside: bool = False  # on its way up out of another printer's way


def live_actions(uavs: Sequence[LiveUav], separation: float, shape: UavShape = UavShape(),
                 margin: float = 0.05, back_off: str = "held") -> dict[str, str]:
    """What each UAV does this step: ``"go"`` on along its stretch, ``"hold"``, or ``"back"``.

    UAVs are taken in priority order. A UAV may move along ``ahead`` only if that stretch keeps
    ``separation + margin`` from where every UAV already decided goes (its stretch if it moves,
    its current point if it holds) and from where every lower-priority UAV stands now. Otherwise
    it holds, which is safe because its current point was cleared the step before. A held UAV
    given a ``behind`` stretch (a way back to a safe point) backs off along it when that is
    clear in the same sense: with ``back_off="held"`` whenever it holds, with ``"in_way"`` only
    when it stands in the way of a higher-priority UAV that could otherwise move (that UAV
    waits for it, so one of the two must give way or both would wait for ever).
    """
    if back_off not in ("held", "in_way"):
        raise ValueError(f"unknown back-off rule {back_off!r}")
    need = separation + margin
    ordered = sorted(uavs, key=lambda u: (-u.priority, u.name))
    standing = {o.name: WorkingVolume(np.asarray(o.position, float).reshape(1, 3), shape, 0.0)
                for o in ordered}
    decided: list[WorkingVolume] = []
    wanted: dict[str, list[WorkingVolume]] = {}  # stretches of higher UAVs a UAV stands in
    acts: dict[str, str] = {}

    def free_way(stretch: WorkingVolume, lower: Sequence[LiveUav],
                 way: Sequence[WorkingVolume] = (), here: WorkingVolume | None = None
                 ) -> tuple[bool, set[str]]:
        """Whether ``stretch`` clears the decided UAVs and keeps out of ``way`` (the stretches
        of higher UAVs the UAV at ``here`` stands in: it may move only where it comes no
        deeper into them, so one that climbs or slides out of a way is let go), and which
        lower UAVs stand in it."""
        if not all(volume_clearance(stretch, d, need) >= need for d in decided):
            return False, set()
        for w in way:
            in_way = volume_clearance(here, w, need) if here is not None else need
            # the stretch's sampling tolerance is a safety margin, and safety is the decided
            # UAVs' check: here it would make even a move straight away look deeper in
            if volume_clearance(stretch, w, need) + stretch.tolerance + WAY_SLACK < in_way:
                return False, set()
        return True, {o.name for o in lower
                      if volume_clearance(stretch, standing[o.name], need) < need}

    for idx, u in enumerate(ordered):
        here = np.asarray(u.position, dtype=float).reshape(1, 3)
        ahead = np.asarray(u.ahead, dtype=float).reshape(-1, 3)
        lower = ordered[idx + 1:]
        # in a higher UAV's way, it may only move on where that UAV wants to go
        blocking = wanted.get(u.name, [])
        if len(ahead):
            moving = WorkingVolume.from_paths([np.vstack([here, ahead])], shape)
            clear, blockers = free_way(moving, lower, blocking, standing[u.name])
            if clear and not blockers:
                acts[u.name] = "go"
                decided.append(moving)
                continue
            for b in blockers:
                wanted.setdefault(b, []).append(moving)
        if u.behind is not None and len(u.behind) and (back_off == "held" or blocking):
            back = WorkingVolume.from_paths([np.vstack([here, u.behind])], shape)
            clear, blockers = free_way(back, lower)
            if clear and not blockers:
                acts[u.name] = "back"
                decided.append(back)
                continue
            for b in blockers:
                wanted.setdefault(b, []).append(back)
        acts[u.name] = "hold"
        decided.append(standing[u.name])
    return acts


def _in_flight(ts: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Which of the times ``t`` (within ``ts``'s span) a track sampled at ``ts`` was flying:
    at a sample, or between two samples no more than one and a half sampling steps apart (a
    longer gap is time on the pad, between sorties)."""
    if len(ts) < 2:
        return np.isin(t, ts)
    gap = 1.5 * float(np.min(np.diff(ts)))
    i = np.clip(np.searchsorted(ts, t), 1, len(ts) - 1)
    flying: np.ndarray = (ts[i] - ts[i - 1] <= gap + 1e-9) | np.isin(t, ts)
    return flying


def min_separation(tracks: Mapping[str, tuple[np.ndarray, np.ndarray]],
                   shape: UavShape = UavShape()) -> float:
    """Smallest clearance between any two UAVs flown at the same time.

    ``tracks[name] = (t, p)``: sample times (s, increasing, evenly spaced while flying) and
    body positions. Each pair is compared on the union of their time samples (positions
    interpolated), only where both fly: a UAV on its pad between two sorties (a gap in its
    samples) is not counted, nor interpolated across.
    """
    names = sorted(tracks)
    best = math.inf
    for i, a in enumerate(names):
        ta, pa = tracks[a]
        for b in names[i + 1:]:
            tb, pb = tracks[b]
            lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
            if hi < lo:
                continue
            t = np.unique(np.concatenate([ta[(ta >= lo) & (ta <= hi)],
                                          tb[(tb >= lo) & (tb <= hi)], [lo, hi]]))
            t = t[_in_flight(ta, t) & _in_flight(tb, t)]
            if len(t) == 0:
                continue
            qa = np.column_stack([np.interp(t, ta, pa[:, k]) for k in range(3)])
            qb = np.column_stack([np.interp(t, tb, pb[:, k]) for k in range(3)])
            best = min(best, float(uav_distance(qa, qb, shape).min()))
    return best


def evenly_resampled(t: np.ndarray, p: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """A track ``(t, p)`` at evenly spaced times ``dt`` apart from its first (positions
    interpolated): the form :func:`tracks_clearance` wants for its first track."""
    grid = np.arange(t[0], t[-1] + 1e-9, dt)
    return grid, np.column_stack([np.interp(grid, t, p[:, k]) for k in range(3)])


def tracks_clearance(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray],
                     shape: UavShape = UavShape(), slack: float = 0.0,
                     limit: float = math.inf) -> float:
    """Smallest clearance between two forecast tracks when either may run ``slack`` s early
    or late against the other (a check in space and time, with room for drift).

    ``a`` and ``b`` are ``(t, p)``: increasing times (s) and body positions; ``a``'s times
    should be evenly spaced (if not, ``a`` is resampled at its first spacing), ``b`` is
    interpolated at them shifted by every multiple of that spacing up to ``slack``. Only times
    where both tracks exist count. Pairs of samples farther
    apart horizontally than ``limit`` plus the UAV's reach are skipped (``limit`` is returned
    if nothing comes that close).
    """
    ta, pa = a
    tb, pb = b
    if len(ta) == 0 or len(tb) == 0:
        return limit
    reach = limit + 2 * shape.reach
    pa = np.ascontiguousarray(pa, dtype=float)
    pb = np.ascontiguousarray(pb, dtype=float)
    tb = np.ascontiguousarray(tb, dtype=float)
    # tracks whose horizontal extents stay farther apart than that never come close
    if horizontal_gap(pa, pb) >= reach:
        return limit
    dt = float(ta[1] - ta[0]) if len(ta) > 1 else max(slack, 1.0)
    if not evenly_spaced(np.ascontiguousarray(ta, dtype=float)):
        ta, pa = evenly_resampled(ta, pa, dt)
    shifts = np.arange(-slack, slack + 1e-9, dt) if slack > 0 else np.zeros(1)
    best = shifted_clearance(pa, float(ta[0] + shifts[0]), dt, len(shifts), tb, pb, reach,
                             shape.body_radius, shape.rod_radius, shape.extruder_length,
                             shape.body_radius, shape.rod_radius, shape.extruder_length)
    return min(limit, best)
