"""Tip path -> timed UAV path: offset by l_ex, constant print speed, limits, API, files."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString
from test_slicing_support import box, paper_mission, with_slicer

from groundstation.errors import SlicingError
from groundstation.slicing.chunk_slicing import slice_chunk
from groundstation.slicing.timed_path import TimedPath


@pytest.fixture(scope="module")
def mission():
    return with_slicer(paper_mission(), bead_width=0.025, infill_density=0.3)


@pytest.fixture(scope="module")
def result(mission):
    return slice_chunk(box((0.2, 0.1, 0.1), (1.2, 0.5, 0.2)), mission, chunk_id=7)


def test_uav_path_is_the_tip_path_raised_by_the_extruder_length(result, mission):
    path = result.path
    l_ex = mission.extruder.length
    np.testing.assert_allclose(path.p - path.tip, np.tile([0, 0, l_ex], (len(path.t), 1)))
    # Every extruding tip waypoint is flown (corners within the rounding tolerance).
    tip = result.tip_path
    flown = LineString(path.tip)
    pts = tip.points[tip.extrude]
    dist = shapely.distance(flown, shapely.points(pts))
    assert dist.max() <= mission.slicer.corner_tolerance + 1e-6
    # The flight starts and ends at rest, safe_height above the top of the chunk.
    top = tip.points[:, 2].max() + mission.slicer.safe_height + l_ex
    assert path.start_position[2] == pytest.approx(top)
    assert path.end_position[2] == pytest.approx(top)
    assert np.linalg.norm(path.v[0]) == 0 and np.linalg.norm(path.v[-1]) == 0


def test_speed_is_constant_while_printing_and_acceleration_is_limited(result, mission):
    s = mission.slicer
    path = result.path
    speed = np.linalg.norm(path.v, axis=1)
    printing = path.extrude[:-1]
    assert printing.any()
    # Box corners are 90 degrees: the rounding keeps the speed through them as well.
    np.testing.assert_allclose(speed[:-1][printing], s.print_speed, rtol=0.02)
    # Tangential acceleration (change of speed) never exceeds the limit.
    dt = np.diff(path.t)
    ok = dt > 1e-9
    tangential = np.abs(np.diff(speed))[ok] / dt[ok]
    assert tangential.max() <= s.max_acceleration * 1.001
    assert speed.max() <= s.travel_speed + 1e-9


def test_hover_at_each_layer_change(result, mission):
    path = result.path
    layer = path.layer
    changes = np.flatnonzero(np.diff(layer) != 0)
    assert len(changes) == len(path.layers()) - 1
    speed = np.linalg.norm(path.v, axis=1)
    for i in changes:
        window = (path.t >= path.t[i]) & (path.t <= path.t[i] + mission.slicer.layer_hover + 5)
        still = window & (speed < 1e-9)
        assert np.ptp(path.t[still]) >= mission.slicer.layer_hover - 1e-6


def test_sample_extruding_at_and_layer_at(result):
    path = result.path
    t = np.array([-5.0, 0.0, path.duration / 3, path.duration, path.duration + 10])
    p, v = path.sample(t)
    assert p.shape == (5, 3) and v.shape == (5, 3)
    np.testing.assert_allclose(p[0], path.start_position)
    np.testing.assert_allclose(p[-1], path.end_position)
    i = len(path.t) // 2
    np.testing.assert_allclose(path.sample(path.t[i])[0][0], path.p[i])
    mid = (path.t[i] + path.t[i + 1]) / 2
    np.testing.assert_allclose(path.sample(mid)[0][0], (path.p[i] + path.p[i + 1]) / 2)
    start, end = path.extrude_intervals[0]
    assert path.extruding_at((start + end) / 2) is True
    assert path.extruding_at(start - 1e-6) is False
    assert path.extruding_at(np.array([start + 1e-6, end + 1e-6])).tolist() == [True, False]
    assert path.layer_at(0.0) == path.layers()[0]
    assert path.layer_at(path.duration) == path.layers()[-1]
    # Printing time = bead length / print speed, less the bit saved by rounding the corners.
    assert path.print_time == pytest.approx(result.toolpath.extruded_length / 0.1, rel=0.01)
    assert path.print_time < result.toolpath.extruded_length / 0.1


def test_npz_and_csv_round_trip(result, tmp_path):
    path = result.path
    npz = TimedPath.load(path.save(tmp_path / "p.npz"))
    csv = TimedPath.load(path.save(tmp_path / "p.csv"))
    for other, tol in ((npz, 0), (csv, 1e-4)):
        np.testing.assert_allclose(other.t, path.t, atol=tol)
        np.testing.assert_allclose(other.p, path.p, atol=tol)
        assert (other.extrude == path.extrude).all()
        assert (other.layer == path.layer).all()
        assert other.print_time == pytest.approx(path.print_time, abs=1e-3)
    assert npz.meta["chunk"] == 7
    header = (tmp_path / "p.csv").read_text().splitlines()[1]
    assert header == "t,x,y,z,vx,vy,vz,extrude,layer,feature,tip_x,tip_y,tip_z"
    assert npz.from_layer(7).layers() == [7, 8, 9]
    with pytest.raises(SlicingError, match="NPZ"):
        csv.from_layer(7)
    with pytest.raises(SlicingError, match="npz or .csv"):
        path.save(tmp_path / "p.txt")


def test_from_layer_resumes_with_an_approach(result, mission):
    path = result.path
    resumed = path.from_layer(8)
    assert resumed.layers() == [8, 9]
    assert resumed.duration < path.duration
    first_print = resumed.extrude_intervals[0, 0]
    _, v = resumed.sample(np.array([0.0]))
    assert np.linalg.norm(v) == 0
    assert resumed.start_position[2] > resumed.sample(first_print)[0][0, 2] + 0.5
    with pytest.raises(SlicingError, match="no layer 99"):
        path.from_layer(99)
