"""Are the markers where the chunk is? The check that keeps a bad print from reading "done".

Why: a UAV that oscillates 1 m off its path while extruding, or a glitch that drags the
believed state away, lays material where no part of the structure is. The run must say so
(an error in summary.json, the run not "completed"), not just report "every chunk done".

A marker is *off its chunk* when it lies farther than ``tolerance`` from where the chunk's tip
path puts material: the extruding segments of the tip path, moved down by the spray offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

SAMPLE_SPACING = 0.01  # m between points of the densified tip path


@dataclass
class OffChunk:
    """Markers laid off one chunk, for summary.json."""

    count: int = 0
    worst_m: float = 0.0


class DepositCheck:
    """Counts the markers laid farther than ``tolerance`` from their chunk's tip path."""

    def __init__(self, tolerance: float, spray_offset: float) -> None:
        self.tolerance = tolerance
        self.spray_offset = spray_offset
        self._trees: dict[int, cKDTree] = {}
        self.off: dict[int, OffChunk] = {}
        self.checked = 0

    def add_chunk(self, chunk_id: int, extrude_segments: np.ndarray) -> None:
        """``extrude_segments``: (2k, 3) start/end points of the tip path's extruding moves."""
        seg = np.asarray(extrude_segments, dtype=float).reshape(-1, 2, 3)
        if not len(seg):
            return
        pts = [seg[:, 0]]
        for a, b in seg:
            n = int(np.ceil(np.linalg.norm(b - a) / SAMPLE_SPACING))
            if n > 1:
                pts.append(a + np.outer(np.arange(1, n + 1) / n, b - a))
            else:
                pts.append(b[None, :])
        cloud = np.vstack(pts) - np.array([0.0, 0.0, self.spray_offset])
        self._trees[chunk_id] = cKDTree(cloud)

    def check(self, chunk_id: int | None, markers: np.ndarray) -> int:
        """Judge ``markers`` laid for ``chunk_id`` (None: laid outside any print leg, all of
        them off); returns how many were off."""
        pts = np.asarray(markers, dtype=float).reshape(-1, 3)
        if not len(pts):
            return 0
        self.checked += len(pts)
        tree = self._trees.get(chunk_id) if chunk_id is not None else None
        if tree is None:
            dist = np.full(len(pts), np.inf)
        else:
            dist, _ = tree.query(pts)
        bad = dist > self.tolerance
        n = int(bad.sum())
        if n:
            rec = self.off.setdefault(-1 if chunk_id is None else chunk_id, OffChunk())
            rec.count += n
            rec.worst_m = max(rec.worst_m, float(np.max(dist[bad])))
        return n

    @property
    def total_off(self) -> int:
        return sum(r.count for r in self.off.values())

    def summary(self) -> dict:
        """For summary.json: how many were checked, how many were off, per chunk."""
        return {"tolerance_m": self.tolerance, "checked": self.checked, "off": self.total_off,
                "by_chunk": {str(k): {"count": v.count,
                                      "worst_m": (None if not np.isfinite(v.worst_m)
                                                  else round(v.worst_m, 3))}
                             for k, v in sorted(self.off.items())}}

    def errors(self) -> list[str]:
        """One line per chunk with markers off it (empty when the deposit is where it belongs)."""
        out = []
        for cid, r in sorted(self.off.items()):
            where = "outside any print leg" if cid < 0 else f"off chunk {cid}"
            worst = "far" if not np.isfinite(r.worst_m) else f"up to {r.worst_m:.2f} m"
            out.append(f"{r.count} marker(s) laid {where} (more than {self.tolerance:.2f} m "
                       f"from its tip path, {worst})")
        return out
