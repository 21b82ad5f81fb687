"""Meshes that are closed but mean something else than they say: overlapping bodies are planned
by their union (and the plan says so), a void inside a body stays a void, a surface that
crosses itself is refused with exit code 3."""

from __future__ import annotations

from pathlib import Path

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from groundstation.cli import main
from groundstation.errors import MeshError
from groundstation.mission import load_mission
from groundstation.planning import load_mesh, plan_mission
from groundstation.planning.mesh_io import resolve_overlaps, solid_bodies, to_manifold
from groundstation.planning.self_intersection import crossing_triangles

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


def _figure_eight_tube(width: float = 0.1, segments: int = 96) -> trimesh.Trimesh:
    """A square tube swept along a figure-eight in the plane z = 0.3: one closed, consistently
    wound surface (a torus) that passes through itself where the path crosses."""
    t = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    path = np.column_stack([np.cos(t), np.sin(t) * np.cos(t), np.full(segments, 0.3)])
    tangent = np.roll(path, -1, axis=0) - np.roll(path, 1, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    side = np.column_stack([-tangent[:, 1], tangent[:, 0], np.zeros(segments)])
    up = np.array([0.0, 0.0, 1.0])
    corners = [path + 0.5 * width * (s * side + u * up) for s, u in
               ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    vertices = np.stack(corners, axis=1).reshape(-1, 3)
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        for c in range(4):
            d = (c + 1) % 4
            faces += [[4 * i + c, 4 * j + c, 4 * j + d], [4 * i + c, 4 * j + d, 4 * i + d]]
    mesh = trimesh.Trimesh(vertices, np.array(faces))
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def test_a_surface_that_crosses_itself_is_refused_with_exit_code_3(tmp_path, capsys) -> None:
    tube = _figure_eight_tube()
    assert tube.is_watertight and tube.is_winding_consistent and tube.volume > 0
    path = tmp_path / "figure_eight.stl"
    tube.export(path)
    with pytest.raises(MeshError, match="crosses itself") as err:
        load_mesh(path)
    assert "near (" in err.value.message and "repair" in err.value.message
    code = main(["plan", str(DEMO), "--mesh", str(path), "--out", str(tmp_path / "o"),
                 "--quiet"])
    text = capsys.readouterr().err
    assert code == MeshError.exit_code == 3
    assert "crosses itself" in text and "Traceback" not in text
    assert not (tmp_path / "o" / "plan.json").exists()


def test_crossing_triangles_finds_the_crossing_and_nothing_else() -> None:
    """The crossing is at the figure-eight's middle (x = y = 0); clean shells, bodies that only
    touch their neighbours and overlapping separate bodies (a union's job) report nothing."""
    tube = _figure_eight_tube()
    one = np.zeros(len(tube.faces), dtype=np.int64)
    pairs = crossing_triangles(tube.vertices, tube.faces, one, 1e-9)
    assert len(pairs) > 0
    centres = tube.triangles_center[pairs.reshape(-1)]
    assert np.all(np.abs(centres[:, :2]) < 0.2)
    ring = trimesh.creation.annulus(0.4, 0.5, 0.2, sections=64)
    assert len(crossing_triangles(ring.vertices, ring.faces, np.zeros(len(ring.faces)),
                                  1e-9)) == 0
    boxes = trimesh.util.concatenate([_box(0.3, (0, 0, 0)), _box(0.3, (0.2, 0, 0.1))])
    labels = np.repeat([0, 1], 12)
    assert len(crossing_triangles(boxes.vertices, boxes.faces, labels, 1e-9)) == 0
    assert len(crossing_triangles(boxes.vertices, boxes.faces, np.zeros(24), 1e-9)) > 0


def test_a_finely_meshed_flat_face_stored_as_float32_is_not_a_crossing(tmp_path) -> None:
    """A tank wall refined into thousands of coplanar triangles, rounded to float32 by STL:
    neighbours a few millimetres apart are a thousandth of a degree from parallel, which an
    earlier version of the test took for crossings."""
    import sys

    sys.path.insert(0, str(ROOT / "missions" / "meshes"))
    from generate import tank

    solid = to_manifold(tank(1.5, 1.0, 0.1, 64)).refine(6)
    mesh = trimesh.Trimesh(*[np.asarray(a) for a in (solid.to_mesh().vert_properties,
                                                      solid.to_mesh().tri_verts)])
    path = tmp_path / "fine_tank.stl"
    mesh.export(path)
    loaded = load_mesh(path)
    assert len(loaded.faces) > 15000
