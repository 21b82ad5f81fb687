"""Emulated deposition, as the paper does it: markers at the measured extruder tip.

The extruder is rigid, ``l_ex`` long, straight down the body's z axis, so the tip follows from
the odometry pose. While the extruder is on, spherical markers are dropped ``spray_offset``
further along the extruder axis (the spray), no more than one marker diameter apart: the segment
between two odometry samples is filled in, so fast motion never leaves gaps.
"""

from __future__ import annotations

import numpy as np

from ..link.frames import quat_to_matrix


def rotation_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Body-to-world rotation of a unit quaternion (w, x, y, z)."""
    return quat_to_matrix(q_wxyz)


def extruder_tip(position: np.ndarray, q_wxyz: np.ndarray, length: float) -> np.ndarray:
    """World position of the extruder tip: body origin plus ``length`` down the body z axis."""
    return np.asarray(position, dtype=float) - length * rotation_matrix(q_wxyz)[:, 2]


class MarkerEmitter:
    """Turns a stream of (tip, axis, extruding) samples into deposition marker centres."""

    def __init__(self, radius: float, spray_offset: float) -> None:
        self.radius = radius
        self.spray_offset = spray_offset
        self._last: np.ndarray | None = None
        self._carry = 0.0  # distance travelled since the last marker

    def reset(self) -> None:
        """Extruder switched off or link lost: the next marker starts a new bead."""
        self._last = None
        self._carry = 0.0

    def update(self, tip: np.ndarray, down_axis: np.ndarray, extruding: bool) -> np.ndarray:
        """New marker centres (k, 3) for this sample; ``down_axis`` is the extruder direction."""
        if not extruding:
            self.reset()
            return np.empty((0, 3))
        spot = np.asarray(tip, dtype=float) + self.spray_offset * np.asarray(down_axis, float)
        if self._last is None:
            self._last, self._carry = spot, 0.0
            return spot[None, :]
        step = spot - self._last
        dist = float(np.linalg.norm(step))
        spacing = 2.0 * self.radius
        if dist == 0.0:
            return np.empty((0, 3))
        # positions along the segment at multiples of the spacing, continuing the previous bead
        start = self._last
        self._last = spot
        first = spacing - self._carry
        if first > dist:
            self._carry += dist
            return np.empty((0, 3))
        s = np.arange(first, dist + 1e-12, spacing)
        self._carry = dist - s[-1]
        return start + np.outer(s / dist, step)


class MarkerStore:
    """Every marker so far in one growing array (amortised O(1) append, O(1) view).

    The cumulative point cloud is written every few seconds; stacking thousands of per-sample
    arrays each time grew to tens of milliseconds per snapshot on long prints."""

    def __init__(self, capacity: int = 4096) -> None:
        self._data = np.empty((capacity, 3))
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def add(self, points: np.ndarray) -> None:
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        need = self._n + len(pts)
        if need > len(self._data):
            grown = np.empty((max(need, 2 * len(self._data)), 3))
            grown[: self._n] = self._data[: self._n]
            self._data = grown
        self._data[self._n:need] = pts
        self._n = need

    @property
    def points(self) -> np.ndarray:
        """A read-only view of the markers so far (n, 3)."""
        view = self._data[: self._n]
        view.flags.writeable = False
        return view
