"""Meshes that are closed but mean something else than they say: overlapping bodies are planned
by their union (and the plan says so), a void inside a body stays a void."""

from __future__ import annotations

from pathlib import Path

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from groundstation.mission import load_mission
from groundstation.planning import plan_mission
from groundstation.planning.mesh_io import resolve_overlaps, solid_bodies, to_manifold

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "missions/quick_demo.toml"


def _box(size: float, at: tuple[float, float, float]) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=[size] * 3)
    mesh.apply_translation(np.asarray(at) + size / 2)
    return mesh


@pytest.fixture(scope="module")
def two_boxes(tmp_path_factory) -> tuple[Path, float, float]:
    """Two closed 0.3 m boxes interpenetrating by 0.1 x 0.3 x 0.2 m, in one file."""
    a, b = _box(0.3, (0.0, 0.0, 0.0)), _box(0.3, (0.2, 0.0, 0.1))
    both = trimesh.util.concatenate([a, b])
    path = tmp_path_factory.mktemp("overlap") / "two_boxes.stl"
    both.export(path)
    union = 2 * 0.3**3 - 0.1 * 0.3 * 0.2
    return path, union, 2 * 0.3**3


def test_overlapping_boxes_are_planned_by_their_union_volume(two_boxes) -> None:
    path, union, doubled = two_boxes
    result = plan_mission(load_mission(DEMO), mesh_path=path)
    total = sum(c.volume_m3 for c in result.plan.chunks)
    assert total == pytest.approx(union, rel=1e-6)  # the STL stores float32
    assert abs(total - doubled) > 1e-3
    assert any("overlap" in n and "union" in n for n in result.notes), result.notes
    assert "overlap" in result.summary()
    for mesh in result.chunk_meshes.values():
        assert mesh.is_watertight


def test_separate_bodies_are_left_alone() -> None:
    apart = trimesh.util.concatenate([_box(0.3, (0, 0, 0)), _box(0.3, (0.5, 0, 0))])
    solid, note = resolve_overlaps(to_manifold(apart))
    assert note is None
    assert solid.volume() == pytest.approx(2 * 0.3**3)


def test_a_void_inside_a_body_is_kept() -> None:
    hollow = m3d.Manifold.cube([1.0, 1.0, 1.0]) - m3d.Manifold.cube([0.5, 0.5, 0.5]).translate(
        [0.25, 0.25, 0.25])
    bodies = solid_bodies(hollow)
    assert len(bodies) == 1
    assert bodies[0].volume() == pytest.approx(1.0 - 0.125)


def test_a_void_wholly_on_one_side_of_a_cut_is_scored_by_an_exact_cut() -> None:
    from groundstation.planning.chunk import ScoreWeights, cut_pieces, make_chunk
    from groundstation.planning.sampling import CandidatePlanes

    hollow = m3d.Manifold.cube([1.0, 1.0, 1.0]) - m3d.Manifold.cube([0.5, 0.5, 0.5]).translate(
        [0.25, 0.25, 0.25])
    planes = CandidatePlanes(normals=np.array([[0.0, 0.0, 1.0]]), offsets=np.array([0.1, 0.5]),
                             normal_index=np.array([0, 0]), starts=np.array([0, 2]),
                             origins=np.array([[0, 0, 0.1], [0, 0, 0.5]]))
    weights = ScoreWeights(10.0, 20.0, 1e-9)
    chunk = make_chunk(solid_bodies(hollow)[0], planes, (), (), 1e-9)
    stats = chunk.stats(planes, weights)
    for j in (0, 1):
        volumes = sorted(c.volume for _, c in cut_pieces(chunk, planes, j, 1e-9))
        assert stats["n_pieces"][j] == 2
        assert stats["min_v"][j] == pytest.approx(volumes[0])
        assert stats["sum_v2"][j] == pytest.approx(sum(v * v for v in volumes))
    assert sorted(c.volume for _, c in cut_pieces(chunk, planes, 0, 1e-9)) == pytest.approx(
        [0.1, 0.775])


def test_chunk_colours_stay_distinct_for_many_chunks() -> None:
    from groundstation.planning.render import chunk_colours

    for n in (5, 20, 21, 64, 150):
        colours = chunk_colours(n)
        assert len({tuple(round(x, 3) for x in c) for c in colours}) == n


def test_chunks_picture_names_the_mesh_planned(two_boxes, tmp_path) -> None:
    from groundstation.planning import write_plan_outputs
    from groundstation.planning.render import chunks_title

    path, _, _ = two_boxes
    result = plan_mission(load_mission(DEMO), mesh_path=path)
    assert chunks_title(result.plan, result.mesh_name).startswith("two_boxes.stl (")
    write_plan_outputs(result, tmp_path)
    assert (tmp_path / "chunks.png").stat().st_size > 10_000
