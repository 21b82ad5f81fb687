"""Turning a timed UAV path into the NMPC's horizon reference.

Any object with ``sample(t) -> (p (k, 3), v (k, 3))`` (vectorised, clamped at the ends) is a
reference: the slicer's ``TimedPath`` is one, :class:`SquareWaypoints` (used by tests and the
benchmark) is another.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .errors import ControlError


@runtime_checkable
class ReferenceTrajectory(Protocol):
    """A timed path: positions and velocities (ENU, m and m/s) at the given times (s)."""

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


def horizon_reference(reference: ReferenceTrajectory, t: float, dt: float,
                      horizon: int) -> np.ndarray:
    """x_ref for the states after each step: rows [p, v, 0, 0] at t + dt, ..., t + N dt."""
    times = t + dt * np.arange(1, horizon + 1)
    try:
        p, v = reference.sample(times)
    except Exception as exc:  # a reference that cannot be sampled is a caller's problem
        raise ControlError(f"the reference trajectory could not be sampled: {exc}") from exc
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    if p.shape != (horizon, 3) or v.shape != (horizon, 3):
        raise ControlError(f"reference.sample returned shapes {p.shape} and {v.shape}, "
                           f"expected ({horizon}, 3) each")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
        raise ControlError("the reference trajectory contains NaN or infinite values")
    x_ref = np.zeros((horizon, 8))
    x_ref[:, 0:3] = p
    x_ref[:, 3:6] = v
    return x_ref


class SquareWaypoints:
    """Hover at the first corner, then jump to each next corner of a square (steps of ``side``).

    Velocity references are zero: the controller sees pure position steps, the hardest case for
    the rate limits.
    """

    def __init__(self, side: float = 2.0, height: float = 0.5, hover_time: float = 2.0,
                 leg_time: float = 4.5, origin: tuple[float, float] = (0.0, 0.0)) -> None:
        x0, y0 = origin
        self.corners = np.array([[x0, y0, height], [x0 + side, y0, height],
                                 [x0 + side, y0 + side, height], [x0, y0 + side, height],
                                 [x0, y0, height]])
        self.hover_time = hover_time
        self.leg_time = leg_time

    @property
    def duration(self) -> float:
        return self.hover_time + self.leg_time * (len(self.corners) - 1)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        index = np.floor((t - self.hover_time) / self.leg_time).astype(int) + 1
        index = np.clip(np.where(t < self.hover_time, 0, index), 0, len(self.corners) - 1)
        return self.corners[index].copy(), np.zeros((t.size, 3))


class SquarePath:
    """A square flown at constant speed after an initial hover (a smooth timed path)."""

    def __init__(self, side: float = 2.0, height: float = 0.5, speed: float = 0.5,
                 hover_time: float = 2.0) -> None:
        self.side = side
        self.height = height
        self.speed = speed
        self.hover_time = hover_time

    @property
    def duration(self) -> float:
        return self.hover_time + 4.0 * self.side / self.speed

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = np.clip((t - self.hover_time) * self.speed, 0.0, 4.0 * self.side)
        moving = (t > self.hover_time) & (s < 4.0 * self.side)
        leg = np.minimum((s // self.side).astype(int), 3)
        a = s - leg * self.side
        dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
        starts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * self.side
        xy = starts[leg] + dirs[leg] * a[:, None]
        p = np.column_stack([xy, np.full(t.size, self.height)])
        v = np.zeros((t.size, 3))
        v[:, :2] = dirs[leg] * self.speed * moving[:, None]
        return p, v
