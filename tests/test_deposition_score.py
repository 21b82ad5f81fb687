"""The deposition score on hand-made beads and marker clouds whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.reporting.deposition_score import (
    NO_CHUNK,
    marker_deviation,
    sample_segments,
    score_deposition,
)

BEAD = 0.1  # m
SPACING = 0.006  # m, markers of 3 mm radius laid one diameter apart
LINE = np.array([[[0.0, 0.0, 0.5], [1.0, 0.0, 0.5]]])  # a straight 1 m bead along x
BOX = (np.array([0.0, -0.05, 0.45]), np.array([1.0, 0.05, 0.55]))


def markers_along(x0: float, x1: float, y: float = 0.0, z: float = 0.5) -> np.ndarray:
    x = np.arange(x0, x1 + 1e-9, SPACING)
    return np.column_stack([x, np.full_like(x, y), np.full_like(x, z)])


def score(markers: np.ndarray, chunk: np.ndarray | None = None):
    chunk = np.zeros(len(markers), int) if chunk is None else chunk
    return score_deposition({0: LINE}, {0: BOX}, markers, chunk, BEAD)


def test_a_fully_covered_bead_scores_one_and_no_overspray() -> None:
    s = score(markers_along(0.0, 1.0))
    assert s.total.coverage == pytest.approx(1.0)
    assert s.total.target_length_m == pytest.approx(1.0)
    assert s.total.overspray == 0 and s.total.markers_outside_chunk == 0
    assert s.chunks[0].coverage == pytest.approx(1.0)
    assert np.max(s.marker_deviation) < 1e-9


def test_half_a_bead_covers_half_plus_the_half_width_reach() -> None:
    # markers on x in [0, 0.5]: the bead is seen up to x = 0.55 (half a bead width further)
    s = score(markers_along(0.0, 0.5))
    assert s.total.coverage == pytest.approx(0.55, abs=0.011)
    assert s.total.overspray == 0


def test_a_bead_offset_by_a_bead_width_is_not_covered_and_all_overspray() -> None:
    m = markers_along(0.0, 1.0, y=BEAD)
    s = score(m)
    assert s.total.coverage == 0.0
    assert s.total.overspray == len(m)
    np.testing.assert_allclose(s.marker_deviation, BEAD, atol=1e-9)
    # a bead laid 4.5 cm off (within half a bead width) still covers it all
    s2 = score(markers_along(0.0, 1.0, y=0.45 * BEAD))
    assert s2.total.coverage == pytest.approx(1.0) and s2.total.overspray == 0


def test_markers_outside_their_chunk_by_more_than_the_margin() -> None:
    m = np.array([[0.5, 0.0, 0.5],  # on the bead
                  [0.5, 0.05 + 0.04, 0.5],  # 4 cm beyond the bounds: within the 5 cm margin
                  [0.5, 0.05 + 0.06, 0.5],  # 6 cm beyond: outside
                  [1.08, 0.0, 0.5],  # 8 cm past the end: outside
                  [0.2, 0.0, 0.5]])  # laid while no chunk was printing: outside
    chunk = np.array([0, 0, 0, 0, NO_CHUNK])
    s = score(m, chunk)
    assert s.total.markers_outside_chunk == 3
    assert s.chunks[0].markers_outside_chunk == 2
    assert s.total.overspray == 3  # the 4, 6 and 8 cm ones are farther than 5 cm from the bead


def test_a_chunk_scored_on_its_own_beads() -> None:
    other = np.array([[[0.0, 1.0, 0.5], [1.0, 1.0, 0.5]]])
    m = markers_along(0.0, 1.0)
    s = score_deposition({0: LINE, 1: other}, {0: BOX, 1: (BOX[0] + [0, 1, 0], BOX[1] + [0, 1, 0])},
                         m, np.zeros(len(m), int), BEAD)
    assert s.chunks[0].coverage == pytest.approx(1.0)
    assert s.chunks[1].coverage == 0.0
    assert s.total.coverage == pytest.approx(0.5)
    d = s.as_dict()
    assert d["coverage"] == pytest.approx(0.5) and d["chunks"]["1"]["coverage"] == 0.0


def test_deviation_is_exact_not_quantised_by_the_sampling() -> None:
    seg = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]]])
    pts = np.array([[0.503, 0.02, 0.0], [1.03, 0.5, 0.0], [1.5, 1.5, 0.0]])
    d = marker_deviation(pts, seg, spacing=0.1)
    np.testing.assert_allclose(d, [0.02, 0.03, np.hypot(0.5, 0.5)], atol=1e-12)
    p, w, i = sample_segments(seg, 0.3)
    assert w.sum() == pytest.approx(2.0) and len(p) == 8 and set(i) == {0, 1}


def test_no_markers_means_no_coverage() -> None:
    s = score(np.zeros((0, 3)))
    assert s.total.coverage == 0.0 and s.total.markers == 0
