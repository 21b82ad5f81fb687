"""Turn a tip path into the timed UAV reference the NMPC tracks.

Rules (the paper saw uneven deposition wherever the speed changed at segment ends):

* Printing runs at one constant speed. Each run gets a straight *run-up* before its first bead
  point and a *run-out* after its last one, extruder off, long enough (``v^2 / 2a``) to reach and
  leave the print speed there, so the speed never changes while material flows.
* Corners inside a run are rounded by a circular arc of radius ``v^2 / a`` (the acceleration
  limit) when that arc stays within ``corner_tolerance`` of the corner and fits the segments; a
  corner that is too sharp is rounded as far as allowed and taken at ``sqrt(a r)``, slowing down
  and speeding up at ``a`` on the straights around it; a reversal is a full stop.
* Travel stops at its ends and corners, lifts ``travel_lift`` above the higher end (or follows a
  higher G-code travel), and moves at ``travel_speed`` with the same acceleration limit.
* The UAV hovers ``layer_hover`` seconds before starting each new layer, starts above the first
  run-up at ``safe_height`` over the highest tip point and climbs back there at the end.
* Every straight piece follows a trapezoidal (or triangular) speed profile found by the usual
  forward/backward pass over the junction speeds, so speed is continuous and ``|a| <= a_max``
  along the path (plus the centripetal ``v^2/r <= a_max`` on arcs).

The UAV is at tip + (0, 0, l_ex): the tip hangs straight below the body.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import SlicingError
from .tip_path import TipPath

_INF = math.inf
_MIN_LEN = 1e-9


@dataclass(frozen=True)
class PathParams:
    """Everything the time parametrisation needs (SI units)."""

    extruder_length: float = 0.5
    print_speed: float = 0.1
    travel_speed: float = 0.3
    max_acceleration: float = 0.5
    corner_tolerance: float = 0.01
    safe_height: float = 1.0
    layer_hover: float = 1.0
    travel_lift: float = 0.05
    short_hop: float = 0.05
    dt: float = 0.02

    @classmethod
    def from_mission(cls, mission) -> PathParams:  # noqa: ANN001 - Mission, avoids a cycle
        s = mission.slicer
        return cls(extruder_length=mission.extruder.length, print_speed=s.print_speed,
                   travel_speed=s.travel_speed, max_acceleration=s.max_acceleration,
                   corner_tolerance=s.corner_tolerance, safe_height=s.safe_height,
                   layer_hover=s.layer_hover, travel_lift=s.travel_lift,
                   short_hop=2.0 * s.bead_width, dt=s.path_dt)

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def run_up(self) -> float:
        """Length needed to reach the print speed from rest (m), with a small margin."""
        return 1.02 * self.print_speed ** 2 / (2.0 * self.max_acceleration)


class _Flight:
    """Vertices of the tip's flight with speed limits; segment ``i`` leads into vertex ``i``."""

    def __init__(self, start: np.ndarray, layer: int, feature: int) -> None:
        self.pts = [np.asarray(start, dtype=float)]
        self.cap = [0.0]
        self.extrude = [False]
        self.layer = [layer]
        self.feature = [feature]
        self.vlim = [0.0]
        self.dwell = [0.0]

    @property
    def here(self) -> np.ndarray:
        return self.pts[-1]

    def add(self, p: np.ndarray, cap: float, extrude: bool, layer: int, feature: int,
            vlim: float = _INF, dwell: float = 0.0) -> None:
        p = np.asarray(p, dtype=float)
        if np.linalg.norm(p - self.pts[-1]) < _MIN_LEN:
            self.vlim[-1] = min(self.vlim[-1], vlim)
            self.dwell[-1] = max(self.dwell[-1], dwell)
            return
        self.pts.append(p)
        self.cap.append(cap)
        self.extrude.append(extrude)
        self.layer.append(layer)
        self.feature.append(feature)
        self.vlim.append(vlim)
        self.dwell.append(dwell)

    def stop(self, dwell: float = 0.0) -> None:
        self.vlim[-1] = 0.0
        self.dwell[-1] = max(self.dwell[-1], dwell)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def _print_runs(tip: TipPath) -> list[tuple[int, int]]:
    """(first, last) waypoint indices of each maximal run of extruding moves."""
    runs = []
    i, n = 1, len(tip)
    while i < n:
        if tip.extrude[i]:
            j = i
            while j + 1 < n and tip.extrude[j + 1]:
                j += 1
            runs.append((i - 1, j))
            i = j + 1
        else:
            i += 1
    return runs


def _travel(f: _Flight, target: np.ndarray, p: PathParams, layer: int, feature: int,
            gcode_top: float) -> None:
    a = f.here
    same_z = abs(float(target[2] - a[2])) < 1e-6
    if same_z and float(np.linalg.norm(target[:2] - a[:2])) <= p.short_hop:
        f.add(target, p.travel_speed, False, layer, feature, vlim=0.0)
        return
    z_clear = max(float(a[2]), float(target[2])) + p.travel_lift
    z_clear = max(z_clear, gcode_top)
    f.stop()
    f.add(np.array([a[0], a[1], z_clear]), p.travel_speed, False, layer, feature, vlim=0.0)
    f.add(np.array([target[0], target[1], z_clear]), p.travel_speed, False, layer, feature,
          vlim=0.0)
    f.add(target, p.travel_speed, False, layer, feature, vlim=0.0)


def _corner(f: _Flight, prev: np.ndarray, corner: np.ndarray, nxt: np.ndarray,
            avail_in: float, avail_out: float, p: PathParams, layer: int, feature: int) -> None:
    """Add the vertices that take ``corner`` (arc or stop)."""
    u_in = _unit(corner - prev)
    u_out = _unit(nxt - corner)
    cos_turn = float(np.clip(u_in @ u_out, -1.0, 1.0))
    turn = math.acos(cos_turn)
    v = p.print_speed
    if turn < 1e-4:
        f.add(corner, v, True, layer, feature)
        return
    half = turn / 2.0
    if turn > math.pi - 1e-3:
        f.add(corner, v, True, layer, feature, vlim=0.0)
        return
    tan_half = math.tan(half)
    sec_m1 = 1.0 / math.cos(half) - 1.0
    r_geo = min(avail_in, avail_out) / tan_half
    r_tol = p.corner_tolerance / sec_m1 if sec_m1 > 0 else _INF
    r_need = v * v / p.max_acceleration
    r_max = min(r_geo, r_tol)
    if r_max >= r_need:
        r, v_c = r_need, v
    elif r_max > 1e-6:
        r, v_c = r_max, math.sqrt(p.max_acceleration * r_max)
    else:
        f.add(corner, v, True, layer, feature, vlim=0.0)
        return
    d = r * tan_half
    t1 = corner - u_in * d
    bis = _unit(u_out - u_in)
    centre = corner + bis * (r / math.cos(half))
    e1 = (t1 - centre) / r
    n_arc = max(2, math.ceil(turn / (math.pi / 12)))
    f.add(t1, v, True, layer, feature, vlim=v_c)
    for k in range(1, n_arc + 1):
        th = turn * k / n_arc
        q = centre + r * (math.cos(th) * e1 + math.sin(th) * u_in)
        f.add(q, v, True, layer, feature, vlim=v_c)


def _add_run(f: _Flight, tip: TipPath, first: int, last: int, p: PathParams,
             hover: float, gcode_top: float, approach: bool) -> None:
    pts = tip.points[first:last + 1]
    layer = int(tip.layer[first + 1])
    feat = tip.feature[first + 1:last + 1]
    d0 = _unit(pts[1] - pts[0])
    d1 = _unit(pts[-1] - pts[-2])
    run_up_start = pts[0] - d0 * p.run_up
    if approach:
        f.add(run_up_start, p.travel_speed, False, layer, int(feat[0]), vlim=0.0)
    else:
        _travel(f, run_up_start, p, layer, int(feat[0]), gcode_top)
    f.stop(hover)
    f.add(pts[0], p.print_speed, False, layer, int(feat[0]))
    lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    m = len(pts) - 1
    for j in range(1, m):
        avail_in = lengths[j - 1] * (1.0 if j == 1 else 0.5)
        avail_out = lengths[j] * (1.0 if j == m - 1 else 0.5)
        _corner(f, pts[j - 1], pts[j], pts[j + 1], avail_in, avail_out, p, layer,
                int(feat[j - 1]))
    f.add(pts[-1], p.print_speed, True, layer, int(feat[-1]))
    f.add(pts[-1] + d1 * p.run_up, p.print_speed, False, layer, int(feat[-1]), vlim=0.0)


def _flight(tip: TipPath, p: PathParams) -> _Flight:
    runs = [(a, b) for a, b in _print_runs(tip)]
    runs = [(a, b) for a, b in runs
            if np.linalg.norm(np.diff(tip.points[a:b + 1], axis=0), axis=1).sum() > _MIN_LEN]
    if not runs:
        raise SlicingError("the tip path extrudes nothing; no UAV path")
    top = float(tip.points[:, 2].max()) + p.safe_height
    a0, _ = runs[0]
    d0 = _unit(tip.points[a0 + 1] - tip.points[a0])
    start = tip.points[a0] - d0 * p.run_up
    first_layer = int(tip.layer[a0 + 1])
    f = _Flight(np.array([start[0], start[1], top]), first_layer, int(tip.feature[a0 + 1]))
    previous_layer = first_layer
    previous_end = None
    for idx, (a, b) in enumerate(runs):
        layer = int(tip.layer[a + 1])
        hover = p.layer_hover if layer != previous_layer else 0.0
        between = tip.points[previous_end:a + 1, 2] if previous_end is not None else [0.0]
        _add_run(f, tip, a, b, p, hover, float(np.max(between)), approach=(idx == 0))
        previous_layer, previous_end = layer, b
    end = f.here
    f.add(np.array([end[0], end[1], top]), p.travel_speed, False, previous_layer,
          f.feature[-1], vlim=0.0)
    return f


def _junction_speeds(pts: np.ndarray, cap: np.ndarray, vlim: np.ndarray, a: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    seg_len = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    n = len(pts)
    v = vlim.copy()
    v[0] = v[-1] = 0.0
    caps = cap[1:]
    v[1:-1] = np.minimum(v[1:-1], np.minimum(caps[:-1], caps[1:]))
    for i in range(1, n):
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2.0 * a * seg_len[i - 1]))
    for i in range(n - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * a * seg_len[i]))
    return v, seg_len


@dataclass
class Phases:
    """Constant-acceleration pieces of the flight: p(t) = origin + u (v0 tau + a tau^2 / 2)."""

    t0: np.ndarray
    duration: np.ndarray
    origin: np.ndarray
    direction: np.ndarray
    v0: np.ndarray
    acc: np.ndarray
    extrude: np.ndarray
    layer: np.ndarray
    feature: np.ndarray


def flight_phases(tip: TipPath, p: PathParams) -> Phases:
    """The piecewise constant-acceleration motion of the tip along its flight."""
    f = _flight(tip, p)
    pts = np.asarray(f.pts)
    cap = np.asarray(f.cap)
    vlim = np.asarray(f.vlim)
    a = p.max_acceleration
    v, seg_len = _junction_speeds(pts, cap, vlim, a)
    rows: list[tuple] = []
    for i in range(1, len(pts)):
        if f.dwell[i - 1] > 0:
            rows.append((f.dwell[i - 1], pts[i - 1], np.zeros(3), 0.0, 0.0, False,
                         f.layer[i], f.feature[i]))
        length = seg_len[i - 1]
        u = (pts[i] - pts[i - 1]) / length
        v0, v1, c = v[i - 1], v[i], cap[i]
        peak = math.sqrt(max(0.0, (v0 * v0 + v1 * v1) / 2.0 + a * length))
        vc = max(min(c, peak), v0, v1)
        s_acc = max(0.0, (vc * vc - v0 * v0) / (2.0 * a))
        s_dec = max(0.0, (vc * vc - v1 * v1) / (2.0 * a))
        s_cruise = max(0.0, length - s_acc - s_dec)
        meta = (bool(f.extrude[i]), f.layer[i], f.feature[i])
        origin = pts[i - 1]
        if s_acc > 0:
            rows.append(((vc - v0) / a, origin, u, v0, a, *meta))
        if s_cruise > 0 and vc > 0:
            rows.append((s_cruise / vc, origin + u * s_acc, u, vc, 0.0, *meta))
        if s_dec > 0:
            rows.append(((vc - v1) / a, origin + u * (s_acc + s_cruise), u, vc, -a, *meta))
    if f.dwell[-1] > 0:
        rows.append((f.dwell[-1], pts[-1], np.zeros(3), 0.0, 0.0, False, f.layer[-1],
                     f.feature[-1]))
    cols = list(zip(*rows))
    duration = np.asarray(cols[0], dtype=float)
    t0 = np.concatenate([[0.0], np.cumsum(duration)[:-1]])
    return Phases(t0=t0, duration=duration, origin=np.asarray(cols[1]),
                  direction=np.asarray(cols[2]), v0=np.asarray(cols[3], dtype=float),
                  acc=np.asarray(cols[4], dtype=float), extrude=np.asarray(cols[5], dtype=bool),
                  layer=np.asarray(cols[6], dtype=int), feature=np.asarray(cols[7], dtype=int))


def evaluate_phases(ph: Phases, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tip position, velocity and phase index at times ``t`` (clamped to the flight)."""
    end = float(ph.t0[-1] + ph.duration[-1])
    t = np.clip(np.asarray(t, dtype=float), 0.0, end)
    k = np.clip(np.searchsorted(ph.t0, t, side="right") - 1, 0, len(ph.t0) - 1)
    tau = np.minimum(t - ph.t0[k], ph.duration[k])[:, None]
    speed = ph.v0[k][:, None] + ph.acc[k][:, None] * tau
    dist = ph.v0[k][:, None] * tau + 0.5 * ph.acc[k][:, None] * tau * tau
    pos = ph.origin[k] + ph.direction[k] * dist
    vel = ph.direction[k] * speed
    return pos, vel, k
