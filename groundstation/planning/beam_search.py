"""Beam search over sets of planar cuts (paper Sec. "Chunks Generation", after Chopper).

Each iteration applies every candidate plane to every tree of the beam that still needs cuts
(a plane cuts every chunk of the tree it meets), keeps the best ``w_inner`` children of each
tree, then the best ``w_outer`` trees overall; trees whose chunks all fit a UAV are terminal and
compete unchanged. Children are scored from the chunks' cached statistics (see
``cut_kernel``), so scoring a (tree, plane) pair costs a few array operations; only the trees
that enter the beam are cut for real with manifold3d.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import manifold3d as m3d
import numpy as np

from ..errors import PlanningError
from .chunk import Chunk, ScoreWeights, cut_pieces, make_chunk
from .fleet_weight import FleetWeight, tree_share
from .heuristic import Weights, is_terminal, tree_score, volume_dispersion
from .mesh_io import solid_bodies
from .sampling import CandidatePlanes


@dataclass(eq=False)
class SearchTree:
    """One state of the search: the chunks after cutting the mesh by ``plane_ids`` (cut order)."""

    chunks: tuple[Chunk, ...]
    plane_ids: tuple[int, ...]
    h: float
    max_volume: float
    terminal: bool
    excess: float = 0.0
    dispersion: float = 0.0  # c_v of the chunk volumes (the fit-first ranking's second key)
    fleet_share: float = 0.0  # f(T) of the fleet-aware term (0 when it is off)

    @property
    def key(self) -> frozenset[int]:
        """Cuts that all meet the mesh give the same chunks in any order: the set is the tree."""
        return frozenset(self.plane_ids)


@dataclass(frozen=True)
class SearchProgress:
    """Reported to the progress callback after every iteration."""

    iteration: int
    max_iterations: int
    candidates_evaluated: int
    best_h: float
    best_chunks: int
    terminal_trees: int
    beam_size: int
    done: bool


@dataclass(frozen=True)
class SearchResult:
    """The chosen tree and what the search cost."""

    best: SearchTree
    beam: tuple[SearchTree, ...]
    iterations: int
    candidates_evaluated: int
    chunks_evaluated: int
    wall_time_s: float
    best_h_per_iteration: tuple[float, ...]


@dataclass(frozen=True)
class BeamSettings:
    """Beam widths and limits of one search."""

    w_inner: int
    w_outer: int
    max_cuts: int
    min_chunk_volume: float
    tolerance: float


ProgressCallback = Callable[[SearchProgress], None]
FIT_WEIGHT = 1000.0  # h units per UAV load of excess volume in fit-first mode (>> seed rewards)
FIT_TIE_WEIGHT = 1e-3  # fit-first: h only breaks ties between equally even trees


class BeamSearch:
    """Runs the search for one mesh against one fixed set of candidate planes."""

    def __init__(self, solid: m3d.Manifold, planes: CandidatePlanes, weights: Weights,
                 settings: BeamSettings, progress: ProgressCallback | None = None,
                 fleet: FleetWeight | None = None) -> None:
        self.planes = planes
        self.weights = weights
        self.fleet = fleet if fleet is not None else FleetWeight()  # off: the paper's h(T)
        self.settings = settings
        self.progress = progress
        self.score_weights = ScoreWeights(weights.g_part, weights.g_faces, settings.tolerance,
                                          weights.max_load)
        self.fit_first = False
        self._cuts: dict[tuple[int, int], tuple[Chunk, ...] | None] = {}
        self._alive: list[Chunk] = []
        self.chunks_evaluated = 0
        self.candidates_evaluated = 0
        self.slivers_rejected = 0
        bodies = solid_bodies(solid)
        if not bodies:
            raise PlanningError("the mesh has no volume to decompose")
        root_chunks = tuple(make_chunk(b, planes, (), (), settings.tolerance) for b in bodies)
        self.root = self._tree(root_chunks, ())

    # -- trees -----------------------------------------------------------------------------------
    def _tree(self, chunks: tuple[Chunk, ...], plane_ids: tuple[int, ...]) -> SearchTree:
        volumes = np.array([c.volume for c in chunks])
        scores = np.array([c.score(self.score_weights) for c in chunks])
        max_volume = float(volumes.max())
        excess = float(np.maximum(volumes - self.weights.max_load, 0.0).sum())
        dispersion = float(volume_dispersion(volumes.shape[0], volumes.sum(),
                                             float(np.sum(volumes**2))))
        h = tree_score(volumes, scores, self.weights)
        share = 0.0
        if self.fleet.active:
            share = tree_share(chunks, self.planes.normal, self.fleet)
            h += self.fleet.g_fleet * share
        return SearchTree(chunks=chunks, plane_ids=plane_ids, h=h, max_volume=max_volume,
                          terminal=bool(is_terminal(max_volume, self.weights.max_load)),
                          excess=excess, dispersion=dispersion, fleet_share=share)

    def rank(self, h: np.ndarray | float, excess: np.ndarray | float,
             dispersion: np.ndarray | float = 0.0) -> np.ndarray:
        """The beam's sort key: h, rounded so that float noise (a 1 mm shift of the mesh) does
        not reorder near-ties (they fall to the candidate index).

        In fit-first mode the key is excess volume (in loads, x 1000), then G_disp c_v, with h
        only a tie-break (x 1e-3). Why drop the seed rewards there: they are what drives the
        paper's ranking to cut seed slivers off a shell; even pieces instead leave the later
        planes room to cut without a sliver (on the tank, 1 dead end in 11 seeds against 3 with
        h as the second key).
        """
        key = np.asarray(h, dtype=np.float64)
        if self.fit_first:
            key = (FIT_WEIGHT * np.asarray(excess) / self.weights.max_load
                   + self.weights.g_disp * np.asarray(dispersion) + FIT_TIE_WEIGHT * key)
        return np.round(key, 6)

    def child_scores(self, tree: SearchTree) -> tuple[np.ndarray, np.ndarray]:
        """Estimated h of cutting ``tree`` by every candidate, and which candidates are valid."""
        stats = []
        for chunk in tree.chunks:
            if not chunk.has_stats:
                self.chunks_evaluated += 1
            stats.append(chunk.stats(self.planes, self.score_weights))
        touched = np.stack([s["touched"] for s in stats])
        vol = np.array([c.volume for c in tree.chunks])[:, None]
        g = np.array([c.score(self.score_weights) for c in tree.chunks])[:, None]

        def merged(name: str, untouched: np.ndarray) -> np.ndarray:
            return np.where(touched, np.stack([s[name] for s in stats]), untouched)

        n = merged("n_pieces", np.ones_like(vol)).sum(axis=0)
        sum_v = merged("sum_v", vol).sum(axis=0)
        sum_v2 = merged("sum_v2", vol * vol).sum(axis=0)
        sum_g = merged("sum_g", g).sum(axis=0)
        min_v = merged("min_v", np.full_like(vol, np.inf)).min(axis=0)
        sum_x = merged("sum_x", np.maximum(vol - self.weights.max_load, 0.0)).sum(axis=0)
        meets = touched.any(axis=0)
        valid = meets & (min_v >= self.settings.min_chunk_volume)
        dispersion = volume_dispersion(n, sum_v, sum_v2)
        h = self.weights.g_disp * dispersion - sum_g
        # the fleet term needs the children's dependency graphs: estimated by the parent's,
        # then computed exactly once a child is cut (only those entering the beam)
        h = h + self.fleet.g_fleet * tree.fleet_share
        self.candidates_evaluated += int(meets.sum())
        self.slivers_rejected += int((meets & ~valid).sum())
        return self.rank(h, sum_x, dispersion), valid

    def cut(self, tree: SearchTree, plane_id: int) -> SearchTree | None:
        """Cut every chunk of ``tree`` that ``plane_id`` meets, exactly, with manifold3d."""
        new_chunks: list[Chunk] = []
        for chunk in tree.chunks:
            if not chunk.stats(self.planes, self.score_weights)["touched"][plane_id]:
                new_chunks.append(chunk)
                continue
            pieces = self._cut_chunk(chunk, plane_id)
            if pieces is None:
                return None
            new_chunks.extend(pieces)
        return self._tree(tuple(new_chunks), tree.plane_ids + (plane_id,))

    def _cut_chunk(self, chunk: Chunk, plane_id: int) -> tuple[Chunk, ...] | None:
        key = (id(chunk), plane_id)
        if key not in self._cuts:
            pieces: list[Chunk] | None = [
                c for _, c in cut_pieces(chunk, self.planes, plane_id, self.settings.tolerance)]
            if any(c.volume < self.settings.min_chunk_volume for c in pieces):
                pieces = None
            self._cuts[key] = tuple(pieces) if pieces is not None else None
            # The cache is keyed by id(); holding the chunk keeps its id from being reused.
            self._alive.append(chunk)
        return self._cuts[key]

    # -- the search ------------------------------------------------------------------------------
    def _why_not(self, beam: list[SearchTree]) -> str:
        """Why no tree fits the fleet, in terms of settings the user can change."""
        s = self.settings
        load = self.weights.max_load
        closest = min(beam, key=lambda t: (t.excess, t.max_volume))
        total = sum(c.volume for c in self.root.chunks)
        need = int(np.floor(total / load)) + 1
        lines = [f"no decomposition found within {s.max_cuts} cuts where every chunk fits a UAV: "
                 f"the closest tree has {len(closest.chunks)} chunks, the largest "
                 f"{closest.max_volume:.4g} m^3, and the largest material load is {load:.4g} "
                 f"m^3 (the mesh's {total:.4g} m^3 needs at least {need} chunks)"]
        if self.slivers_rejected:
            lines.append(f"{self.slivers_rejected} candidate cuts were refused because they "
                         f"leave a piece under [search].min_chunk_volume = "
                         f"{s.min_chunk_volume:g} m^3: lowering it, or a smaller "
                         "[search].plane_spacing, opens more cuts")
        lines.append("larger UAV loads (material_m3) need fewer chunks; more [search].normals, "
                     "[search].restarts or [search].max_cuts widen the search")
        return "; ".join(lines)

    def replay(self, plane_ids: tuple[int, ...]) -> SearchTree:
        """The tree of cutting the mesh by ``plane_ids`` in that order (exact cuts only)."""
        tree = self.root
        for plane_id in plane_ids:
            n = self.planes.normal(plane_id)
            t = float(self.planes.offsets[plane_id])
            eps = self.settings.tolerance
            chunks: list[Chunk] = []
            for chunk in tree.chunks:
                d = chunk.vertices @ n
                if d.min() < t - eps and d.max() > t + eps:
                    chunks.extend(c for _, c in cut_pieces(chunk, self.planes, plane_id, eps))
                else:
                    chunks.append(chunk)
            tree = self._tree(tuple(chunks), tree.plane_ids + (plane_id,))
        return tree

    def run(self, fit_first: bool = False) -> SearchResult:
        """Search until every tree of the beam is terminal or ``max_cuts`` cuts were made.

        ``fit_first`` ranks trees by how much volume still exceeds the largest load before h:
        the fallback when the paper's heuristic, rewarding seeds, keeps making seed pieces
        and never brings the largest chunk under the load (shells like a tank).
        """
        self.fit_first = fit_first
        start = time.perf_counter()
        s = self.settings
        beam: list[SearchTree] = [self.root]
        history: list[float] = []
        iteration = 0
        while iteration < s.max_cuts and not all(t.terminal for t in beam):
            iteration += 1
            pool: list[tuple[float, int, int, SearchTree, int]] = []
            for rank, tree in enumerate(beam):
                if tree.terminal:
                    pool.append((float(self.rank(tree.h, tree.excess, tree.dispersion)), rank,
                                 -1, tree, -1))
                    continue
                h, valid = self.child_scores(tree)
                candidates = np.flatnonzero(valid)
                if candidates.size == 0:
                    continue
                best = candidates[np.lexsort((candidates, h[candidates]))][: s.w_inner]
                pool.extend((float(h[j]), rank, int(j), tree, int(j)) for j in best)
            new_beam = self._select(pool)
            if not new_beam:
                break
            beam = new_beam
            history.append(min(t.h for t in beam))
            self._report(iteration, beam, done=False)
        terminal = [t for t in beam if t.terminal]
        elapsed = time.perf_counter() - start
        if not terminal:
            raise PlanningError(self._why_not(beam))
        best = min(terminal, key=lambda t: (round(t.h, 6), len(t.plane_ids), sorted(t.plane_ids)))
        self._report(iteration, beam, done=True)
        return SearchResult(best=best, beam=tuple(beam), iterations=iteration,
                            candidates_evaluated=self.candidates_evaluated,
                            chunks_evaluated=self.chunks_evaluated, wall_time_s=elapsed,
                            best_h_per_iteration=tuple(history))

    def _select(self, pool: list[tuple[float, int, int, SearchTree, int]]) -> list[SearchTree]:
        """Top ``w_outer`` distinct trees; children are cut for real only when they get in."""
        pool.sort(key=lambda item: (item[0], item[1], item[2]))
        chosen: list[SearchTree] = []
        seen: set[frozenset[int]] = set()
        for _, _, _, tree, plane_id in pool:
            if len(chosen) >= self.settings.w_outer:
                break
            if plane_id >= 0:
                key = tree.key | {plane_id}
                if key in seen:
                    continue
                child = self.cut(tree, plane_id)
                if child is None:
                    continue
                tree = child
            if tree.key in seen:
                continue
            seen.add(tree.key)
            chosen.append(tree)
        chosen.sort(key=lambda t: (float(self.rank(t.h, t.excess, t.dispersion)),
                                   sorted(t.plane_ids)))
        return chosen

    def _report(self, iteration: int, beam: list[SearchTree], done: bool) -> None:
        if self.progress is None:
            return
        best = min(beam, key=lambda t: t.h)
        self.progress(SearchProgress(
            iteration=iteration, max_iterations=self.settings.max_cuts,
            candidates_evaluated=self.candidates_evaluated, best_h=best.h,
            best_chunks=len(best.chunks), terminal_trees=sum(t.terminal for t in beam),
            beam_size=len(beam), done=done))
