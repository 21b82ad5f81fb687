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

import numpy as np

from ...slicing.timed_path import TimedPath
from ..flight.legs import PolylinePath
from .policy import FleetPolicy, TransitModel


class ChunkPaths:
    """Timed print paths per chunk and start layer (a resumed chunk re-plans its approach)."""

    def __init__(self, paths: dict[int, TimedPath]) -> None:
        self._paths = paths
        self._cache: dict[tuple[int, int], TimedPath] = {}
        # first printed layer of each path: asked on every lookup, so worked out once
        self._first = {i: p.layers()[0] for i, p in paths.items()}

    def get(self, chunk_id: int, start_layer: int) -> TimedPath:
        path = self._paths[chunk_id]
        if start_layer <= self._first[chunk_id]:
            return path
        key = (chunk_id, start_layer)
        if key not in self._cache:
            self._cache[key] = path.from_layer(start_layer)
        return self._cache[key]

    def top(self) -> float:
        """Highest body position of any print path (m)."""
        return max(float(np.max(np.asarray(p.p)[:, 2])) for p in self._paths.values())


class SortieSpace:
    """Altitudes, corridors and volumes of the sorties of one fleet over one plan."""

    def __init__(self, paths: ChunkPaths, uav_names: Sequence[str], policy: FleetPolicy
                 ) -> None:
        self.paths = paths
        self.policy = policy
        self.shape = policy.shape
        self.transit: TransitModel = policy.transit
        self.index = {n: i for i, n in enumerate(uav_names)}
        self.top = paths.top()

    def altitude(self, uav: str) -> float:
        """The UAV's own transit altitude (m): the policy's, as in flight."""
        return self.policy.transit_altitude(self.index[uav], self.top)

    def at_altitude(self, uav: str, point: np.ndarray) -> bool:
        return float(point[2]) >= self.altitude(uav) - 1e-3

    def corridor(self, uav: str, a: np.ndarray, b: np.ndarray, hold_end: float = 0.0
                 ) -> PolylinePath:
        """Climb from ``a`` to the UAV's altitude, cross, descend to ``b`` (and stay there
        ``hold_end`` s)."""
        pts = self.policy.corridor_points(a, b, self.altitude(uav))
        return PolylinePath(pts, self.transit.speed, self.transit.accel, hold_end=hold_end)

    def from_pad(self, uav: str, base: np.ndarray, stage: np.ndarray) -> PolylinePath:
        """Pad to the staging point, the take-off's extra time (the policy's
        ``takeoff_overhead``) spent at the staging point."""
        return self.corridor(uav, base, stage, self.policy.takeoff_overhead)

    def to_pad(self, uav: str, a: np.ndarray, base: np.ndarray) -> PolylinePath:
        """Home to the pad, then the landing's extra time (the policy's ``landing_overhead``:
        land detector, service hand-back) on it."""
        return self.corridor(uav, a, base, self.policy.landing_overhead)

    def staging_point(self, uav: str, chunk_id: int, start_layer: int) -> np.ndarray:
        """Straight above the approach point of the chunk, at the UAV's altitude."""
        start = np.asarray(self.paths.get(chunk_id, start_layer).p)[0]
        return np.array([start[0], start[1], max(self.altitude(uav), start[2])])

    def column(self, uav: str, point: np.ndarray) -> np.ndarray:
        """Vertical segment from ``point`` up to the UAV's altitude."""
        p = np.asarray(point, dtype=float)
        return np.array([p, [p[0], p[1], max(self.altitude(uav), p[2])]])

    def eta(self, uav: str, position: np.ndarray, chunk_id: int, start_layer: int) -> float:
        """Estimated flight time from ``position`` to the chunk's approach point (s): the
        policy's ETA, as the runner asks it."""
        stage = self.staging_point(uav, chunk_id, start_layer)
        start = np.asarray(self.paths.get(chunk_id, start_layer).p)[0]
        return self.policy.eta(position, stage, start)
