"""Tracking-error statistics per axis, as the paper reports them (UAV body and extruder tip)."""

from __future__ import annotations

import numpy as np


class AxisErrors:
    """Collects reference-minus-measured errors while printing; summarises per axis."""

    def __init__(self) -> None:
        self._rows: list[np.ndarray] = []

    def add(self, reference: np.ndarray, measured: np.ndarray) -> None:
        self._rows.append(np.asarray(measured, float) - np.asarray(reference, float))

    def merge(self, other: AxisErrors) -> None:
        """Add another collector's samples (e.g. every UAV's, for the run's totals)."""
        self._rows.extend(other._rows)

    def __len__(self) -> int:
        return len(self._rows)

    def summary(self) -> dict[str, dict[str, float]]:
        """{"x": {"mean", "p95", "max"}, ...} of absolute errors in metres; empty if no data."""
        if not self._rows:
            return {}
        return axis_summary(np.vstack(self._rows))


def axis_summary(errors: np.ndarray) -> dict[str, dict[str, float]]:
    """Mean, 95th percentile and maximum of the absolute errors per axis, (n, 3) in metres:
    the one statistic behind summary.json and ``groundstation report`` (NaN without data)."""
    err = np.abs(np.asarray(errors, dtype=float).reshape(-1, 3))
    if len(err) == 0:
        err = np.full((1, 3), np.nan)
    return {axis: {"mean": float(np.mean(err[:, i])), "p95": float(np.percentile(err[:, i], 95)),
                   "max": float(np.max(err[:, i]))}
            for i, axis in enumerate("xyz")}
