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
        err = np.abs(np.vstack(self._rows))
        return {
            axis: {
                "mean": float(err[:, i].mean()),
                "p95": float(np.percentile(err[:, i], 95)),
                "max": float(err[:, i].max()),
            }
            for i, axis in enumerate("xyz")
        }
