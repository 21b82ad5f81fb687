"""Seeds, positive faces, volumes and pieces of single cuts: hand-worked boxes, and the fast
kernel checked against exact manifold3d cuts."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import manifold3d as m3d
import numpy as np
import pytest

from groundstation.planning.beam_search import BeamSearch, BeamSettings
from groundstation.planning.chunk import ScoreWeights, cut_pieces, make_chunk
from groundstation.planning.heuristic import Weights, tree_score, volume_dispersion
from groundstation.planning.mesh_io import load_mesh, to_manifold
from groundstation.planning.sampling import CandidatePlanes, plane_families, sample_normals

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
sys.path.insert(0, str(MISSIONS / "meshes"))
from generate import dome_shell, ring, tank  # noqa: E402

TOL = 1e-9
W = Weights(g_disp=200.0, g_part=10.0, g_faces=20.0, max_load=10.0)


def explicit_planes(planes: list[tuple[tuple[float, float, float], float]]) -> CandidatePlanes:
    """One family per plane (a normal of its own), in the given order."""
    normals = np.array([np.asarray(n, float) / np.linalg.norm(n) for n, _ in planes])
    offsets = np.array([t for _, t in planes], dtype=float)
    index = np.arange(len(planes))
    origins = normals * offsets[:, None]
    return CandidatePlanes(normals=normals, offsets=offsets, normal_index=index,
                           starts=np.arange(len(planes) + 1), origins=origins)


def unit_box() -> m3d.Manifold:
    return m3d.Manifold.cube([1.0, 1.0, 1.0])  # [0, 1]^3, on the floor


def search_for(solid: m3d.Manifold, planes: CandidatePlanes) -> BeamSearch:
    return BeamSearch(solid, planes, W, BeamSettings(4, 4, 8, 1e-9, 1e-9))


def by_height(tree) -> list:
    return sorted(tree.chunks, key=lambda c: c.centroid[2])


def test_box_cut_by_one_plane_has_one_seed_with_one_positive_face() -> None:
    planes = explicit_planes([((0, 0, 1), 0.4)])
    search = search_for(unit_box(), planes)
    tree = search.cut(search.root, 0)
    low, high = by_height(tree)
    assert low.volume == pytest.approx(0.4) and high.volume == pytest.approx(0.6)
    assert (low.seed, low.positive_faces) == (True, 1)
    assert (high.seed, high.positive_faces) == (False, 0)
    # h = G_disp * std/mean - (G_part + G_faces * 1): volumes 0.4, 0.6 -> c_v = 0.1 / 0.5
    assert tree.h == pytest.approx(200 * 0.2 - 30.0)


def test_box_cut_by_two_parallel_planes() -> None:
    planes = explicit_planes([((0, 0, 1), 0.3), ((0, 0, 1), 0.6)])
    search = search_for(unit_box(), planes)
    tree = search.cut(search.cut(search.root, 0), 1)
    low, mid, top = by_height(tree)
    assert [c.volume for c in (low, mid, top)] == pytest.approx([0.3, 0.3, 0.4])
    assert (low.seed, low.positive_faces) == (True, 1)
    # the middle slab lies above plane 0 (not a seed) and below plane 1 (one positive face)
    assert (mid.seed, mid.positive_faces) == (False, 1)
    assert (top.seed, top.positive_faces) == (False, 0)


def test_box_cut_by_two_crossing_planes() -> None:
    s = math.sqrt(0.5)
    # z = 0.5, and a 45 degree plane through the box centre rising towards -x
    planes = explicit_planes([((0, 0, 1), 0.5), ((s, 0, s), s * 1.0)])
    search = search_for(unit_box(), planes)
    tree = search.cut(search.cut(search.root, 0), 1)
    assert len(tree.chunks) == 4
    seeds = [c for c in tree.chunks if c.seed]
    assert len(seeds) == 1
    seed = seeds[0]
    assert seed.positive_faces == 2  # below both planes: both cut faces are positive
    assert seed.centroid[0] < 0.5 and seed.centroid[2] < 0.5
    top = max(tree.chunks, key=lambda c: c.centroid[0] + c.centroid[2])
    assert top.positive_faces == 0 and not top.seed
    assert sum(c.volume for c in tree.chunks) == pytest.approx(1.0)
    expected_g = 10.0 + 20.0 * 2
    volumes = np.array([c.volume for c in tree.chunks])
    assert tree.h == pytest.approx(200 * volume_dispersion(4, volumes.sum(),
                                                           (volumes**2).sum()) - expected_g)


def test_plane_that_leaves_a_face_behind_drops_it() -> None:
    # cut at z = 0.5, then x = ... the upper half cut again by z = 0.8: the top piece no longer
    # touches z = 0.5, so it has no face there.
    planes = explicit_planes([((0, 0, 1), 0.5), ((0, 0, 1), 0.8)])
    search = search_for(unit_box(), planes)
    tree = search.cut(search.cut(search.root, 0), 1)
    top = by_height(tree)[-1]
    assert top.plane_ids == (1,)


def test_hollow_shape_falls_apart_into_separate_chunks() -> None:
    ring = (m3d.Manifold.cube([2, 2, 0.5], center=True)
            - m3d.Manifold.cube([1.8, 1.8, 1], center=True)).translate([0, 0, 0.25])
    s = math.sqrt(0.5)
    # two 45 degree planes take off the right (x > 0.8 - z) and left (x < z - 0.8) walls; what
    # is below both is the middle of the front wall and of the back wall: two bodies.
    planes = explicit_planes([((s, 0, s), s * 0.8), ((-s, 0, s), s * 0.8)])
    search = search_for(ring, planes)
    once = search.cut(search.root, 0)
    u_shape = min(once.chunks, key=lambda c: c.centroid[0])
    assert u_shape.stats(planes, search.score_weights)["n_pieces"][1] == 3
    tree = search.cut(once, 1)
    assert len(tree.chunks) == 4
    assert sum(c.volume for c in tree.chunks) == pytest.approx(ring.volume(), rel=1e-9)
    assert all(len(c.solid.decompose()) == 1 for c in tree.chunks)
    seeds = sorted((c for c in tree.chunks if c.seed), key=lambda c: c.centroid[1])
    assert len(seeds) == 2
    assert seeds[0].centroid[1] < -0.9 and seeds[1].centroid[1] > 0.9
    assert [c.positive_faces for c in seeds] == [2, 2]
    sides = [c for c in tree.chunks if not c.seed]
    assert sorted(c.plane_ids for c in sides) == [(0,), (1,)]


def test_volume_dispersion_is_std_over_mean() -> None:
    assert volume_dispersion(1, 2.0, 4.0) == pytest.approx(0.0)
    v = np.array([1.0, 2.0, 3.0])
    assert volume_dispersion(3, v.sum(), (v**2).sum()) == pytest.approx(np.std(v) / np.mean(v))
    assert tree_score(v, np.array([30.0, 0.0, 0.0]), W) == pytest.approx(
        200 * np.std(v) / np.mean(v) - 30.0)


@pytest.fixture(scope="module")
def paper_solid():
    mesh = load_mesh(MISSIONS / "meshes/paper_rectangle.stl")
    return mesh, to_manifold(mesh)


def exact_pieces(chunk, planes, j, weights):
    n = planes.normal(j)
    positive, negative = chunk.solid.split_by_plane(n.tolist(), float(planes.offsets[j]))
    sides = tuple(chunk.side_of(p) for p in chunk.plane_ids)
    out = []
    for side, part in ((-1, negative), (1, positive)):
        for body in part.decompose():
            if body.volume() > 0:
                out.append(make_chunk(body, planes, chunk.plane_ids + (j,), sides + (side,),
                                      weights.eps))
    return out


def test_kernel_statistics_match_exact_cuts(paper_solid) -> None:
    mesh, solid = paper_solid
    planes = plane_families(mesh.vertices, sample_normals(16, math.radians(45), 3), 0.1)
    weights = ScoreWeights(10.0, 20.0, 1e-9)
    root = make_chunk(solid, planes, (), (), 1e-9)
    rng = np.random.default_rng(0)
    chunks = [root]
    first = int(np.flatnonzero(root.stats(planes, weights)["touched"])[5])
    chunks += exact_pieces(root, planes, first, weights)
    checked = 0
    for chunk in chunks:
        stats = chunk.stats(planes, weights)
        touched = np.flatnonzero(stats["touched"])
        for j in rng.choice(touched, size=min(40, touched.size), replace=False):
            pieces = exact_pieces(chunk, planes, int(j), weights)
            volumes = [p.volume for p in pieces]
            assert stats["n_pieces"][j] == len(pieces)
            assert stats["sum_v"][j] == pytest.approx(sum(volumes), abs=1e-9)
            assert stats["max_v"][j] == pytest.approx(max(volumes), abs=1e-9)
            assert stats["min_v"][j] == pytest.approx(min(volumes), abs=1e-9)
            assert stats["sum_g"][j] == pytest.approx(sum(p.score(weights) for p in pieces))
            checked += 1
    assert checked > 60


def test_planes_that_miss_a_chunk_are_skipped(paper_solid) -> None:
    mesh, solid = paper_solid
    planes = explicit_planes([((0, 0, 1), 0.25), ((0, 0, 1), 0.75), ((0, 0, 1), -0.1)])
    stats = make_chunk(solid, planes, (), (), 1e-9).stats(planes, ScoreWeights(10, 20, 1e-9))
    assert stats["touched"].tolist() == [True, False, False]


SHELLS = {
    "dome": lambda: dome_shell(1.0, 0.1, 24),
    "tank": lambda: tank(1.5, 1.0, 0.1, 24),
    "ring": lambda: ring(1.0, 0.1, 0.5, 6),
}


@pytest.mark.parametrize("name", sorted(SHELLS))
def test_kernel_matches_exact_cuts_on_shells(name) -> None:
    """Pieces whose inner and outer surfaces join only through the new cap (the top of a dome,
    a tank's wall cut above its floor) are one piece with its true volume: every candidate of
    the root and of a first cut's pieces scores, and is accepted, as the real cut says."""
    mesh = SHELLS[name]()
    solid = to_manifold(mesh)
    planes = plane_families(mesh.vertices, sample_normals(12, math.radians(45), 2), 0.1)
    weights = ScoreWeights(10.0, 20.0, 1e-9)
    min_volume = 0.002
    root = make_chunk(solid, planes, (), (), 1e-9)
    touched = np.flatnonzero(root.stats(planes, weights)["touched"])
    chunks = [root] + [c for _, c in cut_pieces(root, planes, int(touched[len(touched) // 2]),
                                                1e-9)]
    checked = holes = 0
    rng = np.random.default_rng(1)
    for chunk in chunks:
        stats = chunk.stats(planes, weights)
        touched = np.flatnonzero(stats["touched"])
        for j in rng.choice(touched, size=min(60, touched.size), replace=False):
            pieces = [c for _, c in cut_pieces(chunk, planes, int(j), 1e-9)]
            volumes = np.array([p.volume for p in pieces])
            holes += any(joined_only_by_cap(p, int(j)) for p in pieces)
            assert stats["n_pieces"][j] == len(pieces), (name, j)
            assert stats["sum_v"][j] == pytest.approx(volumes.sum(), abs=1e-9)
            assert stats["sum_v2"][j] == pytest.approx(np.sum(volumes**2), abs=1e-9)
            assert stats["min_v"][j] == pytest.approx(volumes.min(), abs=1e-9)
            assert (stats["min_v"][j] >= min_volume) == (volumes.min() >= min_volume)
            assert stats["sum_g"][j] == pytest.approx(sum(p.score(weights) for p in pieces))
            checked += 1
    assert checked > 50
    if name != "ring":
        assert holes > 0, "no candidate where surfaces join only through the cap was checked"


def joined_only_by_cap(piece, j) -> bool:
    """Whether the piece's surface, without its face on plane ``j``, falls apart."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    bit = piece.plane_ids.index(j)
    off = ((piece.tri_masks >> np.uint64(bit)) & np.uint64(1)) == 0
    _, faces = piece.edges()
    keep = off[faces[:, 0]] & off[faces[:, 1]]
    n = len(piece.triangles)
    graph = coo_matrix((np.ones(int(keep.sum())), (faces[keep, 0], faces[keep, 1])), (n, n))
    labels = connected_components(graph, directed=False)[1]
    return len(np.unique(labels[off])) > 1
