"""The built-in slicer: shared layer grid, beads inside their chunk, material vs volume."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from test_slicing_support import box, paper_mesh, paper_mission, ring_segment, split, with_slicer

from groundstation.errors import SlicingError
from groundstation.slicing.builtin_slicer import slice_builtin
from groundstation.slicing.chunk_slicing import slice_chunk
from groundstation.slicing.gcode_interpreter import interpret_gcode
from groundstation.slicing.layer_grid import layer_of_tip_z, layers_in_range, section_z
from groundstation.slicing.sections import section_at, to_manifold


@pytest.fixture(scope="module")
def mission():
    return with_slicer(paper_mission(), bead_width=0.025)


def _read(gcode: str, mission):
    return interpret_gcode(gcode, filament_diameter_mm=mission.slicer.filament_diameter * 1e3)


def assert_beads_inside(mesh, toolpath, s) -> None:
    """Every extruding segment lies in its layer's section of the chunk, within half a bead."""
    solid = to_manifold(mesh)
    ext = toolpath.extrude
    assert ext.any()
    for k in np.unique(toolpath.layer[ext]):
        sel = ext & (toolpath.layer == k)
        np.testing.assert_allclose(toolpath.end[sel, 2], (k + 1) * s.layer_height, atol=1e-6)
        z0, z1 = float(mesh.bounds[0, 2]), float(mesh.bounds[1, 2])
        region = section_at(solid, section_z(int(k), s.layer_height, z0, z1))
        pts = np.vstack([toolpath.start[sel], toolpath.end[sel],
                         (toolpath.start[sel] + toolpath.end[sel]) / 2])
        dist = shapely.distance(region, shapely.points(pts[:, :2]))
        assert dist.max() <= s.bead_width / 2 + 1e-6, f"layer {k}: {dist.max()} m outside"


def test_layer_grid_is_shared_from_world_zero():
    assert list(layers_in_range(0.0, 0.1, 0.02)) == [0, 1, 2, 3, 4]
    assert list(layers_in_range(0.1, 0.2, 0.02)) == [5, 6, 7, 8, 9]
    assert list(layers_in_range(0.105, 0.13, 0.02)) == [5]   # mid-planes 0.11 and 0.13
    assert list(layers_in_range(0.0, 0.17, 0.02)) == list(range(8))   # 0.17 is layer 8's mid
    assert list(layers_in_range(0.17, 0.2, 0.02)) == [8, 9]
    assert layer_of_tip_z(0.12, 0.02) == 5


def test_our_gcode_round_trips_through_the_interpreter(mission):
    mesh = box((0.0, 0.0, 0.2), (1.0, 0.3, 0.3))
    s = with_slicer(mission, perimeters=2, infill_density=0.4).slicer
    gcode = slice_builtin(mesh, s)
    for needed in ("G21", "G90", "M83", ";LAYER:10", ";TYPE:WALL-OUTER", ";TYPE:FILL", "G0 ",
                   "G1 "):
        assert needed in gcode
    tp = _read(gcode, mission)
    assert tp.layer_indices() == list(range(10, 15))
    assert tp.warnings == []
    # One bead of w x h per metre of extruding path.
    assert tp.extruded_volume == pytest.approx(tp.extruded_length * s.bead_width * s.layer_height,
                                               rel=1e-6)
    # Two perimeters per layer: outer at w/2, inner at 3w/2 from the outline.
    w = s.bead_width
    outer = 2 * ((1.0 - w) + (0.3 - w))
    inner = 2 * ((1.0 - 3 * w) + (0.3 - 3 * w))
    walls = sum(tp.lengths[tp.extrude & (tp.feature == tp.features.index(name))].sum()
                for name in ("WALL-OUTER", "WALL-INNER"))
    assert walls == pytest.approx(5 * (outer + inner), rel=1e-6)
    assert_beads_inside(mesh, tp, s)


def test_travel_lifts_clear_of_the_printed_layer(mission):
    s = mission.slicer
    mesh = box((0.0, 0.0, 0.0), (0.5, 0.5, 0.1))
    tp = _read(slice_builtin(mesh, with_slicer(mission, infill_density=0.3).slicer), mission)
    travel = ~tp.extrude
    hops = np.linalg.norm(tp.end[:, :2] - tp.start[:, :2], axis=1)
    long_flat = travel & (hops > 2 * s.bead_width) & (tp.start[:, 2] == tp.end[:, 2])
    z_layer = np.array([(k + 1) * s.layer_height for k in tp.layer])
    assert long_flat.any()
    assert (tp.end[long_flat, 2] >= z_layer[long_flat] + s.travel_lift - 1e-9).all()


def test_infill_alternates_direction_per_layer(mission):
    mesh = box((0.0, 0.0, 0.0), (0.6, 0.6, 0.04))
    tp = _read(slice_builtin(mesh, with_slicer(mission, infill_density=0.5).slicer), mission)
    fill = tp.extrude & (tp.feature == tp.features.index("FILL"))
    angles = {}
    for k in (0, 1):
        d = tp.end[fill & (tp.layer == k)] - tp.start[fill & (tp.layer == k)]
        angles[k] = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 180
    assert np.allclose(angles[0], 45, atol=0.5)
    assert np.allclose(angles[1], 135, atol=0.5)


def test_chunk_on_an_inclined_face_starts_at_its_first_layer_and_stays_inside(mission):
    s = mission.slicer
    block = box((0.0, 0.0, 0.0), (0.8, 0.4, 0.4))
    upper, lower = split(block, (0.4, 0.0, 1.0), 0.25)
    for part in (lower, upper):
        tp = _read(slice_builtin(part, s), mission)
        expected = list(layers_in_range(part.bounds[0, 2], part.bounds[1, 2], s.layer_height))
        assert tp.layer_indices()[0] == expected[0]
        assert_beads_inside(part, tp, s)
    # Stacked chunks share the grid: the upper chunk's layers continue the lower chunk's.
    lo_layers = set(_read(slice_builtin(lower, s), mission).layer_indices())
    up_layers = set(_read(slice_builtin(upper, s), mission).layer_indices())
    assert up_layers & lo_layers          # the inclined cut: both print some layers
    assert min(up_layers) <= max(lo_layers) + 1


def test_stacked_chunks_share_layer_heights(mission):
    s = mission.slicer
    lower = box((0.0, 0.0, 0.0), (0.5, 0.3, 0.17))
    upper = box((0.0, 0.0, 0.17), (0.5, 0.3, 0.4))
    tl, tu = (_read(slice_builtin(m, s), mission) for m in (lower, upper))
    z_l = np.unique(tl.end[tl.extrude, 2].round(9))
    z_u = np.unique(tu.end[tu.extrude, 2].round(9))
    grid = np.arange(1, 21) * s.layer_height
    assert np.isin(np.concatenate([z_l, z_u]).round(9), grid.round(9)).all()
    assert z_u[0] == pytest.approx(z_l[-1] + s.layer_height)   # no gap, no doubled layer


def test_thin_paper_walls_get_one_centre_bead_and_the_material_matches():
    mission = paper_mission()        # 0.1 m bead = the 0.1 m wall
    s = mission.slicer
    mesh = paper_mesh()
    right, left = split(mesh, (0.6, 0.0, 0.8), 0.1)
    total_material, total_volume = 0.0, 0.0
    for part in (left, right):
        result = slice_chunk(part, mission)
        tp = result.toolpath
        assert_beads_inside(part, tp, s)
        # Material = beads of w x h; it can fall short only where the chunk is thinner than
        # half a bead (the wedges along the inclined cut).
        assert 0.85 <= result.material_ratio <= 1.02
        total_material += result.material_volume
        total_volume += part.volume
    assert total_material / total_volume == pytest.approx(1.0, abs=0.06)
    whole = slice_chunk(mesh, mission)
    assert whole.material_ratio == pytest.approx(1.0, abs=0.015)
    assert whole.toolpath.layer_indices() == list(range(25))
    per_layer = whole.toolpath.extruded_length / 25
    assert per_layer == pytest.approx(4 * 1.9, rel=0.015)       # the wall's centre line


def test_curved_ring_segment_and_multiple_perimeters(mission):
    s = with_slicer(mission, perimeters=3).slicer
    part = ring_segment(0.7, 0.9, 1.2, 0.0, 0.1)
    tp = _read(slice_builtin(part, s), mission)
    assert_beads_inside(part, tp, s)
    assert set(tp.features[i] for i in tp.feature[tp.extrude]) == {"WALL-OUTER", "WALL-INNER"}


def test_a_chunk_smaller_than_a_bead_is_a_clear_error(mission):
    with pytest.raises(SlicingError, match="no layer holds a bead"):
        slice_builtin(box((0, 0, 0), (0.005, 0.005, 0.1)), mission.slicer)


def test_not_closed_mesh_is_a_clear_error(mission):
    mesh = box((0, 0, 0), (0.5, 0.5, 0.1))
    mesh.update_faces(np.arange(len(mesh.faces) - 1))
    with pytest.raises(SlicingError, match="not a closed manifold"):
        slice_builtin(mesh, mission.slicer)
