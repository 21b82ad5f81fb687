"""The print scored against its target, as a scanning drone would measure it.

Why a separate, pure module: the run summary (in memory, at the end of a flight), the report
(from the recorded log and the G-code in the run folder) and the benchmarks all need the same
three figures, computed the same way, and the tests need them on hand-made cases.

The target is the set of extruding G-code segments (world metres), the beads the slicer asked
for. The measurement is the cloud of deposition markers. A bead counts as printed where a
marker lies within half a bead width of it, as a scan would see material there:

* ``coverage``: the fraction of the target bead length with a marker within ``bead_width / 2``
  (the beads are sampled every ``bead_width / 10`` at most, each sample standing for its share
  of the length). Per chunk, the chunk's beads against every marker: a scanner cannot tell who
  laid the material.
* ``overspray``: markers farther than ``bead_width / 2`` from every target bead (any chunk),
  as a count and a fraction of the markers.
* ``markers_outside_chunk``: markers that lie outside the axis-aligned bounds of the chunk being
  printed when they were laid, grown by ``chunk_margin`` (5 cm, the benchmarks' convention),
  plus markers laid while no chunk was being printed.

Distances use KD-trees (``scipy.spatial.cKDTree``): bead samples are found near each marker and
the exact point-to-segment distance is taken over the candidates, so a marker's deviation is
exact, not quantised by the sampling.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

CHUNK_MARGIN = 0.05  # m: a marker further than this outside its chunk's bounds is misplaced
NO_CHUNK = -1  # marker laid while no chunk was being printed


@dataclass(frozen=True)
class ChunkScore:
    """The three figures of one chunk (or of the whole structure)."""

    target_length_m: float
    covered_length_m: float
    markers: int
    overspray: int
    markers_outside_chunk: int

    @property
    def coverage(self) -> float:
        return (self.covered_length_m / self.target_length_m
                if self.target_length_m > 0 else float("nan"))

    def as_dict(self) -> dict:
        return {
            "coverage": _round(self.coverage),
            "target_length_m": round(self.target_length_m, 4),
            "covered_length_m": round(self.covered_length_m, 4),
            "markers": self.markers,
            "overspray": self.overspray,
            "overspray_fraction": _round(self.overspray / self.markers if self.markers else 0.0),
            "markers_outside_chunk": self.markers_outside_chunk,
        }


@dataclass(frozen=True)
class DepositionScore:
    """Scores per chunk and overall, plus what the deviation figure draws."""

    bead_width: float
    chunk_margin: float
    total: ChunkScore
    chunks: dict[int, ChunkScore]
    marker_xyz: np.ndarray  # (m, 3)
    marker_deviation: np.ndarray  # (m,) distance to the nearest target bead (m)
    bead_samples: np.ndarray  # (s, 3) points along the target beads
    bead_gap: np.ndarray  # (s,) distance from each bead sample to the nearest marker (m)
    deviation_p95: float = field(default=float("nan"))

    def as_dict(self) -> dict:
        """For summary.json (``deposition``)."""
        d = self.total.as_dict()
        d.update({
            "bead_width_m": self.bead_width,
            "rule": (f"coverage: target bead length with a marker within {self.bead_width / 2:g}"
                     f" m; overspray: markers farther than that from every bead; outside: "
                     f"markers beyond their chunk's bounds + {self.chunk_margin:g} m or laid "
                     "while no chunk was printing"),
            "marker_deviation_m": {
                "mean": _round(float(np.mean(self.marker_deviation))
                               if len(self.marker_deviation) else float("nan")),
                "p95": _round(self.deviation_p95),
                "max": _round(float(np.max(self.marker_deviation))
                              if len(self.marker_deviation) else float("nan")),
            },
            "chunks": {str(cid): s.as_dict() for cid, s in sorted(self.chunks.items())},
        })
        return d


def _round(x: float) -> float | None:
    return None if not np.isfinite(x) else round(float(x), 4)


def extruding_segments(start: np.ndarray, end: np.ndarray, extrude: np.ndarray) -> np.ndarray:
    """The extruding moves of a tool path as (k, 2, 3) segments."""
    mask = np.asarray(extrude, bool)
    return np.stack([np.asarray(start, float)[mask], np.asarray(end, float)[mask]], axis=1)


def sample_segments(segments: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray,
                                                                    np.ndarray]:
    """Points every ``spacing`` at most along each segment (sample centres, so the ends of a
    segment are not counted twice), the length each stands for and its segment index."""
    seg = np.asarray(segments, float).reshape(-1, 2, 3)
    if not len(seg):
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, int)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    counts = np.maximum(1, np.ceil(lengths / spacing).astype(int))
    index = np.repeat(np.arange(len(seg)), counts)
    first = np.cumsum(counts) - counts
    k = np.arange(len(index)) - np.repeat(first, counts)
    s = (k + 0.5) / counts[index]
    pts = seg[index, 0] + s[:, None] * (seg[index, 1] - seg[index, 0])
    return pts, (lengths / counts)[index], index


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point to the segment a-b given per point (rows broadcast)."""
    ab = b - a
    denom = np.einsum("...i,...i->...", ab, ab)
    t = np.einsum("...i,...i->...", points - a, ab) / np.where(denom > 0, denom, 1.0)
    t = np.clip(np.where(denom > 0, t, 0.0), 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(points - closest, axis=-1)


def marker_deviation(markers: np.ndarray, segments: np.ndarray, spacing: float,
                     candidates: int = 8) -> np.ndarray:
    """Distance from each marker to the nearest target segment (m), exact over the segments of
    the ``candidates`` nearest bead samples."""
    markers = np.asarray(markers, float).reshape(-1, 3)
    seg = np.asarray(segments, float).reshape(-1, 2, 3)
    if not len(markers):
        return np.zeros(0)
    if not len(seg):
        return np.full(len(markers), np.inf)
    pts, _, index = sample_segments(seg, spacing)
    k = min(candidates, len(pts))
    _, near = cKDTree(pts).query(markers, k=k)
    near = np.asarray(near).reshape(len(markers), k)
    cand = index[near]  # (m, k) segment indices
    d = point_segment_distance(markers[:, None, :], seg[cand, 0], seg[cand, 1])
    return d.min(axis=1)


def score_deposition(targets: Mapping[int, np.ndarray],
                     bounds: Mapping[int, tuple[np.ndarray, np.ndarray]],
                     markers: np.ndarray, marker_chunk: np.ndarray, bead_width: float,
                     chunk_margin: float = CHUNK_MARGIN) -> DepositionScore:
    """Score ``markers`` (m, 3) against the chunks' target beads.

    ``targets``: chunk id -> extruding segments (k, 2, 3); ``bounds``: chunk id -> (low, high)
    corners of the chunk; ``marker_chunk``: the chunk each marker was laid for (``NO_CHUNK``
    when none). Every figure is explained in the module docstring.
    """
    if not bead_width > 0:
        raise ValueError("bead_width must be positive")
    markers = np.asarray(markers, float).reshape(-1, 3)
    marker_chunk = np.asarray(marker_chunk, int).reshape(-1)
    if len(marker_chunk) != len(markers):
        raise ValueError("marker_chunk must give one chunk per marker")
    half = 0.5 * bead_width
    spacing = bead_width / 10.0
    ids = sorted(set(targets) | set(bounds) | {int(c) for c in np.unique(marker_chunk)
                                              if c != NO_CHUNK})
    all_seg = np.concatenate([np.asarray(targets[c], float).reshape(-1, 2, 3)
                              for c in ids if c in targets] or [np.zeros((0, 2, 3))])
    deviation = marker_deviation(markers, all_seg, spacing)
    stray = deviation > half
    # outside: beyond the bounds of the marker's own chunk (grown by the margin), or no chunk
    outside = marker_chunk == NO_CHUNK
    for cid in ids:
        mine = marker_chunk == cid
        if not mine.any():
            continue
        if cid not in bounds:
            outside |= mine
            continue
        lo, hi = (np.asarray(b, float) for b in bounds[cid])
        inside = np.all((markers >= lo - chunk_margin) & (markers <= hi + chunk_margin), axis=1)
        outside |= mine & ~inside
    tree = cKDTree(markers) if len(markers) else None
    chunk_scores: dict[int, ChunkScore] = {}
    all_pts, all_gap = [], []
    target_total = covered_total = 0.0
    for cid in ids:
        pts, weight, _ = sample_segments(targets.get(cid, np.zeros((0, 2, 3))), spacing)
        gap = (tree.query(pts)[0] if tree is not None and len(pts)
               else np.full(len(pts), np.inf))
        covered = float(weight[gap <= half].sum())
        mine = marker_chunk == cid
        chunk_scores[cid] = ChunkScore(float(weight.sum()), covered, int(mine.sum()),
                                       int((stray & mine).sum()), int((outside & mine).sum()))
        target_total += float(weight.sum())
        covered_total += covered
        all_pts.append(pts)
        all_gap.append(gap)
    total = ChunkScore(target_total, covered_total, len(markers), int(stray.sum()),
                       int(outside.sum()))
    finite = deviation[np.isfinite(deviation)]
    return DepositionScore(
        bead_width=float(bead_width), chunk_margin=float(chunk_margin), total=total,
        chunks=chunk_scores, marker_xyz=markers, marker_deviation=deviation,
        bead_samples=np.concatenate(all_pts) if all_pts else np.zeros((0, 3)),
        bead_gap=np.concatenate(all_gap) if all_gap else np.zeros(0),
        deviation_p95=float(np.percentile(finite, 95)) if len(finite) else float("nan"))
