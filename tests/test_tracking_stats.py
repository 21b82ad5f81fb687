"""Tracking-error and solve-time statistics in bounded memory (fleet.flight.tracking)."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.fleet.flight.tracking import ERROR_BIN, AxisErrors, SolveTimes


def test_error_statistics_match_the_exact_ones_to_a_bin() -> None:
    rng = np.random.default_rng(3)
    ref = rng.normal(0.0, 1.0, (5000, 3))
    meas = ref + rng.normal(0.0, 0.02, (5000, 3)) * np.array([1.0, 2.0, 0.5])
    a, b = AxisErrors(), AxisErrors()
    for i in range(2500):
        a.add(ref[i], meas[i])
    for i in range(2500, 5000):
        b.add(ref[i], meas[i])
    a.merge(b)
    err = np.abs(meas - ref)
    s = a.summary()
    assert len(a) == 5000
    for i, axis in enumerate("xyz"):
        assert s[axis]["mean"] == pytest.approx(err[:, i].mean(), rel=1e-9)
        assert s[axis]["max"] == pytest.approx(err[:, i].max(), rel=1e-12)
        assert abs(s[axis]["p95"] - np.percentile(err[:, i], 95)) <= ERROR_BIN
    assert AxisErrors().summary() == {}


def test_memory_does_not_grow_with_samples() -> None:
    e = AxisErrors()
    before = e._counts.nbytes
    for _ in range(20000):
        e.add(np.zeros(3), np.full(3, 5.0))  # beyond the histogram's range: the last bin
    assert e._counts.nbytes == before
    assert e.summary()["x"]["max"] == 5.0 and e.summary()["x"]["p95"] <= 5.0


def test_solve_time_statistics() -> None:
    rng = np.random.default_rng(1)
    times = rng.lognormal(np.log(5e-4), 0.5, 4000)
    s = SolveTimes(recent=40)
    for t in times:
        s.append(t)
    assert len(s) == 4000 and len(s.recent(40)) == 40 and s.recent(40)[-1] == times[-1]
    assert s.median() == pytest.approx(np.median(times), rel=0.03)
    assert s.percentile(95) == pytest.approx(np.percentile(times, 95), rel=0.03)
    assert s.maximum() == times.max()
    assert np.isnan(SolveTimes().median())
