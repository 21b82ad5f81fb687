"""Tracking-error and solve-time statistics, as the paper reports them, in bounded memory.

Why histograms and not lists: every control step of every UAV added a row (two small arrays for
the UAV body and the extruder tip, one float for the solve time), about 2.3 MB per minute of
flight at 5x that was never released, 140 MB per printed hour. The summary needs the mean, the
95th percentile and the maximum; a fixed histogram gives the percentile to its bin width (0.2 mm
for errors, 2 % for solve times) with exact means and maxima, in constant memory.
"""

from __future__ import annotations

import collections
import math

import numpy as np

ERROR_BIN = 2e-4  # m: resolution of the error percentiles
ERROR_RANGE = 2.0  # m: errors beyond it fall in the last bin (their maximum stays exact)
SOLVE_BINS_PER_DECADE = 120  # about 2 % relative resolution
SOLVE_MIN, SOLVE_MAX = 1e-6, 10.0  # s


def _percentile(counts: np.ndarray, edges_hi: np.ndarray, q: float) -> float:
    """The ``q`` (0..100) percentile of a histogram: the upper edge of the bin reaching it."""
    total = int(counts.sum())
    if total == 0:
        return float("nan")
    rank = math.ceil(q / 100.0 * total)
    i = int(np.searchsorted(np.cumsum(counts), max(rank, 1)))
    return float(edges_hi[min(i, len(edges_hi) - 1)])


class AxisErrors:
    """Collects reference-minus-measured errors while printing; summarises per axis."""

    _edges_hi = (np.arange(int(round(ERROR_RANGE / ERROR_BIN))) + 1) * ERROR_BIN

    def __init__(self) -> None:
        self._counts = np.zeros((3, len(self._edges_hi)), dtype=np.int64)
        self._sum = np.zeros(3)
        self._max = np.zeros(3)
        self._n = 0

    def add(self, reference: np.ndarray, measured: np.ndarray) -> None:
        err = np.abs(np.asarray(measured, float) - np.asarray(reference, float))
        bins = np.minimum((err / ERROR_BIN).astype(np.int64), len(self._edges_hi) - 1)
        self._counts[(0, 1, 2), bins] += 1
        self._sum += err
        np.maximum(self._max, err, out=self._max)
        self._n += 1

    def merge(self, other: AxisErrors) -> None:
        """Add another collector's samples (e.g. every UAV's, for the run's totals)."""
        self._counts += other._counts
        self._sum += other._sum
        np.maximum(self._max, other._max, out=self._max)
        self._n += other._n

    def __len__(self) -> int:
        return self._n

    def summary(self) -> dict[str, dict[str, float]]:
        """{"x": {"mean", "p95", "max"}, ...} of absolute errors in metres; empty if no data."""
        if not self._n:
            return {}
        out = {}
        for i, axis in enumerate("xyz"):
            # a percentile never exceeds the largest error seen
            p95 = min(_percentile(self._counts[i], self._edges_hi, 95.0), float(self._max[i]))
            out[axis] = {"mean": float(self._sum[i] / self._n), "p95": p95,
                         "max": float(self._max[i])}
        return out


class SolveTimes:
    """NMPC solve times (s): a log-spaced histogram for the run, the last few kept exactly
    for the console's live median."""

    _edges_hi = np.logspace(math.log10(SOLVE_MIN), math.log10(SOLVE_MAX),
                            int(SOLVE_BINS_PER_DECADE * math.log10(SOLVE_MAX / SOLVE_MIN)) + 1)

    def __init__(self, recent: int = 200) -> None:
        self._counts = np.zeros(len(self._edges_hi), dtype=np.int64)
        self._recent: collections.deque[float] = collections.deque(maxlen=recent)
        self._max = 0.0
        self._n = 0

    def append(self, seconds: float) -> None:
        s = float(seconds)
        self._counts[min(int(np.searchsorted(self._edges_hi, s)), len(self._counts) - 1)] += 1
        self._recent.append(s)
        self._max = max(self._max, s)
        self._n += 1

    def merge(self, other: SolveTimes) -> None:
        self._counts += other._counts
        self._max = max(self._max, other._max)
        self._n += other._n
        self._recent.extend(other._recent)

    def __len__(self) -> int:
        return self._n

    def recent(self, n: int) -> list[float]:
        """The last ``n`` solve times (at most as many as are kept)."""
        return list(self._recent)[-n:]

    def percentile(self, q: float) -> float:
        """The ``q`` (0..100) percentile, to the histogram's 2 %; nan without data."""
        return min(_percentile(self._counts, self._edges_hi, q), self._max) if self._n else \
            float("nan")

    def median(self) -> float:
        return self.percentile(50.0)

    def maximum(self) -> float:
        return self._max if self._n else float("nan")


def axis_summary(errors: np.ndarray) -> dict[str, dict[str, float]]:
    """Mean, 95th percentile and maximum of the absolute errors per axis, (n, 3) in metres:
    the one statistic behind summary.json and ``groundstation report`` (NaN without data)."""
    err = np.abs(np.asarray(errors, dtype=float).reshape(-1, 3))
    if len(err) == 0:
        err = np.full((1, 3), np.nan)
    return {axis: {"mean": float(np.mean(err[:, i])), "p95": float(np.percentile(err[:, i], 95)),
                   "max": float(np.max(err[:, i]))}
            for i, axis in enumerate("xyz")}
