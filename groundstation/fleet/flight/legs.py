"""A leg: one reference the pilot tracks from start to end (take-off, transit, a chunk, hover).

The pilot only knows legs; what they mean (which chunk, which layers) is the runner's business.
A leg's path is any object with the ``ReferencePath`` shape below (the slicer's ``TimedPath``
implements it; so do the simple paths built here for take-off and transit).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


class ReferencePath(Protocol):
    """Timed UAV reference: times from 0 to ``duration`` in seconds, positions ENU metres."""

    @property
    def duration(self) -> float: ...

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def extruding_at(self, t: float) -> bool: ...

    def layer_at(self, t: float) -> int: ...


@runtime_checkable
class ChunkPath(ReferencePath, Protocol):
    """A chunk's print reference (the slicer's TimedPath): a timed path over world-grid layers
    that a hand-over resumes from any of them."""

    def layers(self) -> list[int]: ...

    def layer_span(self, layer: int, /) -> tuple[float, float]: ...

    def from_layer(self, layer: int, /) -> ChunkPath: ...


@dataclass
class Leg:
    """A path to fly, with what it is for; ``t0`` is set on the vehicle clock when it starts."""

    kind: str  # "takeoff", "transit", "print", "hover"
    path: ReferencePath
    chunk_id: int | None = None
    settle_tolerance: float = 0.08  # m from the final point before the leg counts as done
    settle_timeout: float = 8.0  # s after the path ends: done anyway, with a warning
    t0: float | None = None
    finished_late: bool = False
    stop_at_layer_end: bool = False  # set to end a print leg when its current layer is done
    interrupted_at_layer: int | None = None  # first layer not printed, if it ended early
    # a print resumed after stepping aside: it starts ``start_s`` into its path and extrudes
    # only from ``extrude_from`` on (the run-up before it retraces what is already printed)
    start_s: float = 0.0
    extrude_from: float = 0.0
    suspended_at: float | None = None  # progress (s) at which it was suspended, if it was
    furthest: float = 0.0  # furthest progress flown (s): holding or backing gains no ground
    gained_t: float | None = None  # vehicle time (s) at which it last gained ground
    meta: dict = field(default_factory=dict)

    def progress(self, t_rel: float, t: float) -> float:
        """Note progress ``t_rel`` (s along the path) at vehicle time ``t``; return how long
        (s) the leg has gone without new ground: what the live rule's step-aside looks at."""
        if self.gained_t is None or t_rel > self.furthest + 1e-9:
            self.furthest = max(self.furthest, t_rel)
            self.gained_t = t
        return t - self.gained_t


class PolylinePath:
    """Straight segments flown with trapezoidal speed profiles, stopping at each corner.

    Used for take-off, transit and return legs, where stopping at corners is what we want
    (climb, cross at a safe height, descend). Never extrudes.
    """

    def __init__(self, points: np.ndarray, speed: float, acceleration: float,
                 hold_end: float = 0.0) -> None:
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        keep = [0] + [i for i in range(1, len(pts))
                      if np.linalg.norm(pts[i] - pts[i - 1]) > 1e-9]
        self.points = pts[keep]
        self.speed = float(speed)
        self.acceleration = float(acceleration)
        seg = np.diff(self.points, axis=0)
        self._lengths = np.linalg.norm(seg, axis=1)
        self._dirs = seg / np.maximum(self._lengths, 1e-12)[:, None]
        self._durations = np.array([self._segment_time(L) for L in self._lengths])
        self._starts = np.concatenate([[0.0], np.cumsum(self._durations)])
        self._starts_list = self._starts.tolist()
        self._duration = float(self._starts[-1] + hold_end)

    @property
    def duration(self) -> float:
        return self._duration

    @property
    def end_position(self) -> np.ndarray:
        return self.points[-1]

    def _segment_time(self, length: float) -> float:
        a, v = self.acceleration, self.speed
        if length <= v * v / a:  # triangular profile
            return 2.0 * np.sqrt(length / a)
        return length / v + v / a

    def _profile(self, length: float, duration: float, tau: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        a = self.acceleration
        v_peak = min(self.speed, np.sqrt(length * a))
        t_acc = v_peak / a
        s = np.where(tau < t_acc, 0.5 * a * tau ** 2,
                     np.where(tau > duration - t_acc,
                              length - 0.5 * a * (duration - tau) ** 2,
                              0.5 * a * t_acc ** 2 + v_peak * (tau - t_acc)))
        v = np.where(tau < t_acc, a * tau, np.where(tau > duration - t_acc,
                                                    a * (duration - tau), v_peak))
        return np.clip(s, 0.0, length), np.clip(v, 0.0, None)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if len(t) == 1:
            return self._sample_one(float(t[0]))
        p = np.repeat(self.points[-1][None, :], len(t), axis=0)
        v = np.zeros((len(t), 3))
        if len(self._lengths) == 0:
            return p, v
        idx = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0,
                      len(self._lengths) - 1)
        moving = t < self._starts[-1]
        for i in np.unique(idx[moving]):
            sel = moving & (idx == i)
            tau = np.clip(t[sel] - self._starts[i], 0.0, self._durations[i])
            s, speed = self._profile(self._lengths[i], self._durations[i], tau)
            p[sel] = self.points[i] + s[:, None] * self._dirs[i]
            v[sel] = speed[:, None] * self._dirs[i]
        p[t <= 0] = self.points[0]
        v[t <= 0] = 0.0
        return p, v

    def _sample_one(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`sample` at one time, in scalar arithmetic (the forecast asks it every step
        for every UAV; numpy's per-call cost dominates a single point)."""
        if len(self._lengths) == 0 or t >= self._starts[-1]:
            return self.points[-1][None, :].copy(), np.zeros((1, 3))
        if t <= 0:
            return self.points[0][None, :].copy(), np.zeros((1, 3))
        i = min(max(bisect.bisect_right(self._starts_list, t) - 1, 0), len(self._lengths) - 1)
        length, duration = float(self._lengths[i]), float(self._durations[i])
        tau = min(max(t - self._starts_list[i], 0.0), duration)
        a = self.acceleration
        v_peak = min(self.speed, math.sqrt(length * a))
        t_acc = v_peak / a
        if tau < t_acc:
            s, speed = 0.5 * a * tau * tau, a * tau
        elif tau > duration - t_acc:
            s, speed = length - 0.5 * a * (duration - tau) ** 2, a * (duration - tau)
        else:
            s, speed = 0.5 * a * t_acc * t_acc + v_peak * (tau - t_acc), v_peak
        s, speed = min(max(s, 0.0), length), max(speed, 0.0)
        d = self._dirs[i]
        return (self.points[i] + s * d)[None, :], (speed * d)[None, :]

    def extruding_at(self, t: float) -> bool:
        return False

    def layer_at(self, t: float) -> int:
        return -1
