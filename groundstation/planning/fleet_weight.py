"""The fleet-aware term of the search: how fast could a fleet print this tree at best?

The paper's score h(T) knows one UAV printing at a time. A fleet prints a tree faster when its
dependency chains are short and its chunks lie far enough apart for several UAVs to print at
once. This term estimates, for a tree of chunks, a lower bound on the parallel makespan as a
share of the sequential print time (1: no fleet helps, 1/n: n UAVs all busy all the time):

    f(T) = max(chain, total / n, clique) / total

with print time taken proportional to volume (constant bead section and speed), ``chain`` the
heaviest path through the dependency graph (chunk A rests on chunk B across a cut face, as the
plan's graph), ``total`` the whole volume, ``n`` the fleet size, and ``clique`` the volume of
a set of chunks that are pairwise too close to print at the same time (their horizontal
bounding boxes within ``clearance``: separation plus two UAV bodies), found greedily. The search
adds ``g_fleet * f(T)`` to h(T); with ``g_fleet = 0`` (the default) nothing changes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .dependencies import CutFace, dependency_graph


class SlicerLike(Protocol):
    """What the print time estimate reads of the slicer settings."""

    @property
    def bead_width(self) -> float: ...
    @property
    def layer_height(self) -> float: ...
    @property
    def print_speed(self) -> float: ...
    @property
    def layer_hover(self) -> float: ...


class TreeChunk(Protocol):
    """What the fleet term reads of a search tree's chunk (a ``chunk.Chunk``)."""

    @property
    def vertices(self) -> np.ndarray: ...
    @property
    def volume(self) -> float: ...
    @property
    def plane_ids(self) -> tuple[int, ...]: ...
    def side_of(self, plane_id: int) -> int: ...
    def face_triangles(self, plane_id: int) -> np.ndarray: ...


NormalOf = Callable[[int], np.ndarray]


@dataclass(frozen=True)
class FleetWeight:
    """Gain of the term, fleet size and the horizontal distance two printing chunks need (m)."""

    g_fleet: float = 0.0
    uavs: int = 1
    clearance: float = 1.6

    @property
    def active(self) -> bool:
        return self.g_fleet > 0


def heaviest_chain(volumes: Sequence[float], depends: dict[int, tuple[int, ...]]) -> float:
    """Largest sum of volumes along a path of the dependency graph."""
    best: dict[int, float] = {}

    def chain(c: int) -> float:
        if c not in best:
            best[c] = volumes[c] + max((chain(d) for d in depends.get(c, ())), default=0.0)
        return best[c]

    return max((chain(c) for c in range(len(volumes))), default=0.0)


def footprint_conflicts(lo: np.ndarray, hi: np.ndarray, clearance: float) -> np.ndarray:
    """n x n booleans: the horizontal bounding boxes of two chunks come within ``clearance``."""
    gap_x = np.maximum(0.0, np.maximum(lo[:, None, 0] - hi[None, :, 0],
                                       lo[None, :, 0] - hi[:, None, 0]))
    gap_y = np.maximum(0.0, np.maximum(lo[:, None, 1] - hi[None, :, 1],
                                       lo[None, :, 1] - hi[:, None, 1]))
    near = np.hypot(gap_x, gap_y) < clearance
    np.fill_diagonal(near, False)
    return near


def greedy_clique(volumes: np.ndarray, near: np.ndarray) -> float:
    """Volume of a heavy set of pairwise conflicting chunks (greedy from every chunk): they
    must be printed one after the other, whatever the fleet."""
    order = np.argsort(-volumes)
    best = 0.0
    for seed in range(len(volumes)):
        members = [seed]
        for c in order:
            if c != seed and all(near[c, m] for m in members):
                members.append(int(c))
        best = max(best, float(volumes[members].sum()))
    return best


def makespan_bound(times: Sequence[float], depends: dict[int, tuple[int, ...]],
                   lo: np.ndarray, hi: np.ndarray, weight: FleetWeight) -> dict[str, float]:
    """The fleet's makespan from per-chunk print times (s): ``parallel_bound_s``, a lower
    bound (the heaviest chain, or the total shared by the whole fleet), and ``clique_s``, an
    estimate of what the separation costs (chunks whose bounding boxes come within the
    clearance printed one after the other; boxes overstate closeness, so it is no bound)."""
    v = np.asarray(times, dtype=float)
    total = float(v.sum())
    near = footprint_conflicts(np.asarray(lo), np.asarray(hi), weight.clearance)
    chain = float(heaviest_chain(list(v), depends))
    shared = total / max(1, weight.uavs)
    return {"critical_chain_s": chain, "shared_s": shared,
            "clique_s": greedy_clique(v, near), "sequential_s": total,
            "parallel_bound_s": max(chain, shared)}


def parallel_share(volumes: Sequence[float], depends: dict[int, tuple[int, ...]],
                   lo: np.ndarray, hi: np.ndarray, weight: FleetWeight) -> float:
    """f(T): the fleet's makespan bound over the sequential print time (see the docstring)."""
    bound = makespan_bound(volumes, depends, lo, hi, weight)
    total = bound["sequential_s"]
    worst = max(bound["parallel_bound_s"], bound["clique_s"])
    return worst / total if total > 0 else 1.0


def print_time_estimate(volume: float, height: float, slicer: SlicerLike) -> float:
    """Estimated print time of a chunk (s) before it is sliced: its volume laid as beads of the
    slicer's width and layer height at the print speed, plus the hover at each layer change.
    Travel and approach are left out, so it errs short (a bound stays a bound)."""
    bead = slicer.bead_width * slicer.layer_height * slicer.print_speed
    layers = max(1, int(np.ceil(height / slicer.layer_height - 1e-9)))
    return float(volume / bead + layers * slicer.layer_hover)


def tree_dependencies(chunks: Sequence[TreeChunk], normal_of: NormalOf
                      ) -> dict[int, tuple[int, ...]]:
    """The dependency graph of a search tree's chunks (indices into ``chunks``), from their
    faces on the candidate planes, the same rule as the plan's graph."""
    faces = [CutFace(i, j, c.side_of(j), c.face_triangles(j))
             for i, c in enumerate(chunks) for j in c.plane_ids]
    normals = {j: np.asarray(normal_of(j)) for c in chunks for j in c.plane_ids}
    return dependency_graph(faces, normals, len(chunks))


def tree_share(chunks: Sequence[TreeChunk], normal_of: NormalOf, weight: FleetWeight) -> float:
    """f(T) of a search tree (chunks with ``volume``, ``vertices`` and their cut faces)."""
    depends = tree_dependencies(chunks, normal_of)
    lo = np.array([c.vertices.min(axis=0) for c in chunks])
    hi = np.array([c.vertices.max(axis=0) for c in chunks])
    return parallel_share([c.volume for c in chunks], depends, lo, hi, weight)
