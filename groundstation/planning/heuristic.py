"""The paper's tree score h(T) = G_disp c_v - sum_k g(C_k), lower is better, and the fleet-aware
terminal condition.

c_v is the coefficient of variation of the chunk volumes, std / mean. The paper writes sigma
without the square root (the variance); variance / mean carries units of volume, so its weight
against the seed rewards would depend on the size of the structure and on its unit. std / mean
is dimensionless and keeps G_disp = 200 meaningful for any mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Weights:
    """The gains of h(T) and the fleet's largest material load (m^3)."""

    g_disp: float
    g_part: float
    g_faces: float
    max_load: float


def volume_dispersion(n: np.ndarray | float, sum_v: np.ndarray | float,
                      sum_v2: np.ndarray | float) -> np.ndarray:
    """c_v = std / mean of N volumes given N, sum V and sum V^2 (0 for a single chunk)."""
    n = np.asarray(n, dtype=np.float64)
    mean = np.asarray(sum_v, dtype=np.float64) / np.maximum(n, 1.0)
    var = np.maximum(np.asarray(sum_v2) / np.maximum(n, 1.0) - mean * mean, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cv = np.where(mean > 0, np.sqrt(var) / mean, 0.0)
    return cv


def tree_score(volumes: np.ndarray, scores: np.ndarray, weights: Weights) -> float:
    """h(T) for chunk volumes and per-chunk g(C_k)."""
    volumes = np.asarray(volumes, dtype=np.float64)
    cv = volume_dispersion(volumes.shape[0], volumes.sum(), float(np.sum(volumes**2)))
    return float(weights.g_disp * cv - np.sum(scores))


def is_terminal(max_chunk_volume: float | np.ndarray, max_load: float) -> bool | np.ndarray:
    """Paper's S != empty for every chunk: some UAV carries more material than the chunk."""
    return np.asarray(max_chunk_volume) < max_load
