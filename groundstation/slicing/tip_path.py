"""The extruder-tip path P_ex of a chunk: G-code segments as waypoints (paper Sec. 'G-Code to UAV
Path'), with the extras G-code leaves out: an extrude flag, layer index and feature type per
waypoint, and the layer index on the world grid so that chunks and resumes agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import SlicingError
from .gcode_interpreter import Toolpath
from .layer_grid import layer_of_tip_z


@dataclass
class TipPath:
    """Waypoints of the tip (world metres). Entry ``i > 0`` describes the move from ``i-1``."""

    points: np.ndarray       # (n, 3)
    extrude: np.ndarray      # (n,) bool, move into waypoint i extrudes (entry 0 is False)
    layer: np.ndarray        # (n,) int, the layer the move belongs to (travel: the next layer)
    feature: np.ndarray      # (n,) int into ``features``
    features: list[str] = field(default_factory=lambda: ["UNKNOWN"])

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def extruded_length(self) -> float:
        """Length of the extruding moves (m)."""
        steps = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        return float(steps[self.extrude[1:]].sum())

    def layers(self) -> list[int]:
        """Layers holding extrusion, increasing."""
        return sorted({int(k) for k in self.layer[self.extrude]})

    def from_layer(self, k: int) -> TipPath:
        """The part of the path that prints layers ``>= k`` (starting at its first print)."""
        mask = self.extrude & (self.layer >= k)
        if not mask.any():
            raise SlicingError(f"the path has no layer {k} or above (layers: "
                               f"{self.layers()[:1]}..{self.layers()[-1:]})")
        first = int(np.argmax(mask)) - 1
        extrude = np.concatenate([[False], self.extrude[first + 1:]])
        return TipPath(self.points[first:].copy(), extrude, self.layer[first:].copy(),
                       self.feature[first:].copy(), list(self.features))


def tip_path_from_toolpath(tp: Toolpath, layer_height: float | None = None) -> TipPath:
    """Chain a tool path's segments into waypoints.

    With ``layer_height`` the layer of each extruding move is its index on the world grid
    (whatever numbering the slicer used); travel takes the layer of the next extrusion.
    """
    n = len(tp)
    if n == 0 or not tp.extrude.any():
        raise SlicingError(f"{tp.source}: the G-code extrudes nothing; no tip path")
    points = [tp.start[0]]
    extrude = [False]
    seg_index = [0]
    for i in range(n):
        if not np.allclose(tp.start[i], points[-1], atol=1e-9):
            points.append(tp.start[i])
            extrude.append(False)
            seg_index.append(i)
        points.append(tp.end[i])
        extrude.append(bool(tp.extrude[i]))
        seg_index.append(i)
    pts = np.asarray(points, dtype=float)
    ext = np.asarray(extrude, dtype=bool)
    idx = np.asarray(seg_index)
    if layer_height is not None:
        layer = np.array([layer_of_tip_z(float(z), layer_height) for z in pts[:, 2]])
    else:
        layer = tp.layer[idx].copy()
    layer = _travel_takes_next_layer(layer, ext)
    return TipPath(pts, ext, layer, tp.feature[idx].copy(), list(tp.features))


def _travel_takes_next_layer(layer: np.ndarray, extrude: np.ndarray) -> np.ndarray:
    out = layer.copy()
    nxt = int(layer[extrude][-1])
    for i in range(len(out) - 1, -1, -1):
        if extrude[i]:
            nxt = int(layer[i])
        else:
            out[i] = nxt
    return out
