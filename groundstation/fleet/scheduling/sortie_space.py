"""Where a UAV flies on a sortie, as the fleet schedule plans it: altitudes, corridors, volumes.

Every UAV has its own transit altitude, stacked one UAV height plus the separation apart above
every print path, so two UAVs crossing at their altitudes never meet and nothing printing comes
near them. A sortie climbs at the pad to that altitude, crosses to the *staging point* straight
above the chunk's approach point (where it may wait for the chunk's supports), descends that
column, prints, climbs the column above where it stopped, crosses home and descends to the pad.

The schedule forecasts these paths in time to check a sortie before giving it out; the places
where two sorties can still meet are near the structure (one UAV's column crossing a lower UAV's
altitude, two prints on neighbouring walls), which the live rule resolves.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..flight.legs import PolylinePath
from .deconfliction import UavShape

ALTITUDE_MARGIN = 0.1  # m added to each altitude step over the bare separation (sampling slack)


class ChunkPaths:
    """Timed print paths per chunk and start layer (a resumed chunk re-plans its approach)."""

    def __init__(self, paths: dict[int, object]) -> None:
        self._paths = paths
        self._cache: dict[tuple[int, int], object] = {}

    def get(self, chunk_id: int, start_layer: int) -> object:
        path = self._paths[chunk_id]
        if start_layer <= path.layers()[0]:
            return path
        key = (chunk_id, start_layer)
        if key not in self._cache:
            self._cache[key] = path.from_layer(start_layer)
        return self._cache[key]

    def top(self) -> float:
        """Highest body position of any print path (m)."""
        return max(float(np.max(np.asarray(p.p)[:, 2])) for p in self._paths.values())


@dataclass(frozen=True)
class TransitModel:
    """How transits are flown: speed and acceleration of the trapezoidal profile (m/s, m/s^2)."""

    speed: float = 0.6
    accel: float = 0.4

    def time(self, length: float) -> float:
        """Duration of one straight segment from rest to rest."""
        a, v = self.accel, self.speed
        if length <= v * v / a:
            return 2.0 * float(np.sqrt(max(length, 0.0) / a))
        return length / v + v / a


class SortieSpace:
    """Altitudes, corridors and volumes of the sorties of one fleet over one plan."""

    def __init__(self, paths: ChunkPaths, uav_names: Sequence[str], shape: UavShape,
                 separation: float, transit: TransitModel = TransitModel()) -> None:
        self.paths = paths
        self.shape = shape
        self.transit = transit
        self.index = {n: i for i, n in enumerate(uav_names)}
        self.altitude_step = (shape.extruder_length + shape.body_radius + shape.rod_radius
                              + separation + ALTITUDE_MARGIN)
        self.transit_floor = paths.top() + self.altitude_step

    def altitude(self, uav: str) -> float:
        """The UAV's own transit altitude (m)."""
        return self.transit_floor + self.index[uav] * self.altitude_step

    def at_altitude(self, uav: str, point: np.ndarray) -> bool:
        return float(point[2]) >= self.altitude(uav) - 1e-3

    def corridor(self, uav: str, a: np.ndarray, b: np.ndarray) -> PolylinePath:
        """Climb from ``a`` to the UAV's altitude, cross, descend to ``b``."""
        z = max(self.altitude(uav), a[2], b[2])
        pts = np.array([a, [a[0], a[1], z], [b[0], b[1], z], b])
        return PolylinePath(pts, self.transit.speed, self.transit.accel)

    def staging_point(self, uav: str, chunk_id: int, start_layer: int) -> np.ndarray:
        """Straight above the approach point of the chunk, at the UAV's altitude."""
        start = np.asarray(self.paths.get(chunk_id, start_layer).p)[0]
        return np.array([start[0], start[1], max(self.altitude(uav), start[2])])

    def column(self, uav: str, point: np.ndarray) -> np.ndarray:
        """Vertical segment from ``point`` up to the UAV's altitude."""
        p = np.asarray(point, dtype=float)
        return np.array([p, [p[0], p[1], max(self.altitude(uav), p[2])]])

    def eta(self, uav: str, position: np.ndarray, chunk_id: int, start_layer: int) -> float:
        """Estimated flight time from ``position`` to the chunk's approach point (s)."""
        stage = self.staging_point(uav, chunk_id, start_layer)
        start = np.asarray(self.paths.get(chunk_id, start_layer).p)[0]
        p = np.asarray(position, dtype=float)
        t = self.transit
        return (t.time(abs(stage[2] - p[2])) + t.time(float(np.hypot(*(stage[:2] - p[:2]))))
                + t.time(stage[2] - start[2]))
