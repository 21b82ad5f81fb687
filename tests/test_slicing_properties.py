"""Property tests of the slicer: any planar section and any chunk of a real mesh slices or is
refused with a SlicingError, never a traceback; the hexagonal ring plans and slices end to end.
"""

from __future__ import annotations

import math
import sys

import manifold3d
import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import GeometryCollection, LineString, MultiPolygon, Point, Polygon, box
from test_slicing_support import ROOT, paper_mesh, paper_mission, with_slicer

from groundstation.errors import SlicingError
from groundstation.slicing.builtin_slicer import path_settings, slice_layers
from groundstation.slicing.centreline import centrelines
from groundstation.slicing.layer_paths import LayerPathSettings, layer_bead_paths
from groundstation.slicing.polygons import polygons_of

sys.path.insert(0, str(ROOT / "missions" / "meshes"))
from generate import ring  # noqa: E402

FAST = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])
BEAD = 0.1

coord = st.floats(-1.0, 1.0, allow_nan=False)
width = st.floats(0.02, 0.4, allow_nan=False)


@st.composite
def strips(draw) -> Polygon:
    """A straight wall of random width and direction, a bead wide give or take."""
    x0, y0, x1, y1 = draw(coord), draw(coord), draw(coord), draw(coord)
    line = LineString([(x0, y0), (x1, y1)]) if (x0, y0) != (x1, y1) else Point(x0, y0)
    return line.buffer(0.5 * draw(width), cap_style="flat" if draw(st.booleans()) else "round")


@st.composite
def rings(draw) -> Polygon:
    """A polygonal ring (3 to 12 sides, the hexagon among them), rotated at random."""
    sides = draw(st.integers(3, 12))
    r = draw(st.floats(0.2, 1.0))
    wall = draw(width)
    outer = Point(0, 0).buffer(r, quad_segs=1) if sides == 4 else Polygon(
        [(r * math.cos(2 * math.pi * i / sides), r * math.sin(2 * math.pi * i / sides))
         for i in range(sides)])
    return affinity.rotate(outer.difference(outer.buffer(-wall, join_style="mitre")),
                           draw(st.floats(0, 360)), origin=(0, 0))


@st.composite
def random_polygons(draw) -> Polygon:
    """Any simple or self-crossing polygon of 3 to 10 random vertices."""
    n = draw(st.integers(3, 10))
    return Polygon([(draw(coord), draw(coord)) for _ in range(n)])


@st.composite
def sections(draw):
    """Combinations of the above as every shapely type the slicer may be handed."""
    parts = draw(st.lists(st.one_of(strips(), rings(), random_polygons(),
                                    st.builds(lambda a, b, c, d: box(min(a, c), min(b, d),
                                                                     max(a, c), max(b, d)),
                                              coord, coord, coord, coord)),
                          min_size=1, max_size=4))
    kind = draw(st.sampled_from(["union", "difference", "collection", "multi", "first"]))
    if kind == "union":
        return shapely.union_all([shapely.make_valid(p) for p in parts])
    if kind == "difference":
        geom = shapely.make_valid(parts[0])
        for p in parts[1:]:
            geom = geom.difference(shapely.make_valid(p))
        return geom
    if kind == "collection":
        return GeometryCollection([*parts, LineString([(0, 0), (0.5, 0.5)]), Point(0.1, 0.1)])
    if kind == "multi":
        return MultiPolygon(polygons_of(shapely.union_all([shapely.make_valid(p)
                                                           for p in parts])))
    return parts[0]


@FAST
@given(region=sections(), perimeters=st.integers(1, 3), infill=st.sampled_from([0.0, 0.5]),
       layer=st.integers(0, 3))
def test_any_section_gives_finite_beads_inside_it(region, perimeters, infill, layer) -> None:
    s = LayerPathSettings(bead_width=BEAD, perimeters=perimeters, infill_density=infill)
    beads = layer_bead_paths(region, s, layer)
    area = shapely.union_all(polygons_of(region)) if polygons_of(region) else Polygon()
    for bead in beads:
        assert bead.points.ndim == 2 and bead.points.shape[1] == 2
        assert np.isfinite(bead.points).all()
        assert len(bead.points) >= 2
        dist = shapely.distance(area, shapely.points(bead.points))
        assert float(np.max(dist)) <= 1e-6 + 0.01 * BEAD, f"{bead.feature} outside the region"


@FAST
@given(region=sections())
def test_centrelines_take_any_geometry(region) -> None:
    for xy, closed in centrelines(region, BEAD):
        assert np.isfinite(xy).all() and len(xy) >= 2
        assert isinstance(closed, bool)


def test_empty_and_degenerate_regions_give_no_beads() -> None:
    s = LayerPathSettings(bead_width=BEAD)
    for region in (Polygon(), MultiPolygon(), GeometryCollection(), LineString([(0, 0), (1, 0)]),
                   Polygon([(0, 0), (1, 0), (2, 0)]), box(0, 0, 1e-4, 1e-4)):
        assert layer_bead_paths(region, s, 0) == []
        assert centrelines(region, BEAD) == []


def _manifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold:
    return manifold3d.Manifold(manifold3d.Mesh(
        vert_properties=np.asarray(mesh.vertices, np.float32),
        tri_verts=np.asarray(mesh.faces, np.uint32)))


def _trimesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    out = m.to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))


MESHES = {
    "paper": paper_mesh(),
    "hexring": ring(1.0, 0.1, 0.5, 6),
    "small_ring": trimesh.load(ROOT / "missions/meshes/small_ring.stl", force="mesh"),
}
phi = st.floats(0.0, math.radians(45.0))
theta = st.floats(0.0, 2 * math.pi)


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(MESHES)), cuts=st.lists(st.tuples(phi, theta,
                                                                     st.floats(-0.4, 0.4)),
                                                           min_size=1, max_size=3),
       pick=st.integers(0, 50))
def test_random_chunks_of_real_meshes_slice_or_are_refused_clearly(name, cuts, pick) -> None:
    mesh = MESHES[name]
    pieces = [_manifold(mesh)]
    centre = mesh.bounds.mean(axis=0)
    for p, t, shift in cuts:
        n = np.array([math.sin(p) * math.cos(t), math.sin(p) * math.sin(t), math.cos(p)])
        offset = float(n @ centre) + shift * float(np.max(mesh.extents)) / 2
        pieces = [b for m in pieces for half in m.split_by_plane(n.tolist(), offset)
                  for b in half.decompose() if b.volume() > 0]
    if not pieces:
        return
    chunk = _trimesh(pieces[pick % len(pieces)])
    s = with_slicer(paper_mission(), layer_height=0.05).slicer
    try:
        layers = slice_layers(chunk, s, f"{name} piece")
    except SlicingError:
        return
    for layer in layers:
        for bead in layer.beads:
            assert np.isfinite(bead.points).all()


@pytest.mark.parametrize("mission_file", ["paper_rectangle.toml", "fleet_parallel.toml"])
def test_hexagonal_ring_plans_and_slices(tmp_path, mission_file) -> None:
    """The ring that crashed the centre-line code, planned with the paper's settings."""
    from groundstation.mission import load_mission
    from groundstation.planning import plan_mission
    from groundstation.slicing.chunk_slicing import slice_chunk

    mesh_path = tmp_path / "hexring.stl"
    MESHES["hexring"].export(mesh_path)
    mission = load_mission(ROOT / "missions" / mission_file)
    result = plan_mission(mission, mesh_path=mesh_path)
    assert len(result.plan.chunks) >= 2
    total = 0.0
    for cid, chunk_mesh in result.chunk_meshes.items():
        sliced = slice_chunk(chunk_mesh, mission, cid)
        assert 0.9 < sliced.material_ratio < 1.3
        total += sliced.material_volume
    assert total == pytest.approx(MESHES["hexring"].volume, rel=0.2)
    assert path_settings(mission.slicer).bead_width == mission.slicer.bead_width
