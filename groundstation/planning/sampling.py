"""Candidate cutting planes, sampled as the paper does.

Normals are drawn uniformly over the spherical cap of polar angle [0, phi_max] around +z (uniform
in area: cos(phi) uniform), theta uniform in [0, 2 pi). Along each normal a family of parallel
planes is spaced delta apart across the mesh. Every candidate is fixed once for the whole search,
so the evaluation of a chunk against all candidates can be cached by candidate index.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CandidatePlanes:
    """All candidate planes: ``dot(normal, x) = offset``; families are contiguous per normal.

    ``normals`` (n x 3, unit) are the sampled directions; candidate ``k`` uses
    ``normals[normal_index[k]]`` and ``offsets[k]``; the candidates of normal ``i`` are
    ``starts[i]:starts[i + 1]`` with increasing offsets. ``origins[k]`` is the point of the plane
    closest to the mesh centre (used to order the cuts by height, as the paper does).
    """

    normals: np.ndarray
    offsets: np.ndarray
    normal_index: np.ndarray
    starts: np.ndarray
    origins: np.ndarray

    def __len__(self) -> int:
        return int(self.offsets.shape[0])

    def normal(self, k: int) -> np.ndarray:
        return self.normals[self.normal_index[k]]


def sample_normals(count: int, phi_max: float, seed: int) -> np.ndarray:
    """``count`` unit normals uniform over the cap of polar angle <= ``phi_max`` (radians)."""
    if count < 1:
        raise ValueError("count must be >= 1")
    if not 0.0 < phi_max <= math.pi / 2:
        raise ValueError("phi_max must be in (0, pi/2]")
    rng = np.random.default_rng(seed)
    cos_phi = rng.uniform(math.cos(phi_max), 1.0, size=count)
    theta = rng.uniform(0.0, 2.0 * math.pi, size=count)
    sin_phi = np.sqrt(np.clip(1.0 - cos_phi**2, 0.0, 1.0))
    normals = np.column_stack([sin_phi * np.cos(theta), sin_phi * np.sin(theta), cos_phi])
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def plane_families(vertices: np.ndarray, normals: np.ndarray, spacing: float) -> CandidatePlanes:
    """Planes every ``spacing`` metres along each normal, strictly inside the mesh's extent."""
    if spacing <= 0:
        raise ValueError("spacing must be > 0")
    vertices = np.asarray(vertices, dtype=np.float64)
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    offsets: list[np.ndarray] = []
    index: list[np.ndarray] = []
    starts = [0]
    for i, n in enumerate(normals):
        d = vertices @ n
        lo, hi = float(d.min()), float(d.max())
        # A family centred on the mesh, so neither end gets a sliver by construction.
        mid = 0.5 * (lo + hi)
        half = int(math.floor((hi - mid) / spacing - 1e-9))
        family = mid + spacing * np.arange(-half, half + 1)
        family = family[(family > lo + 1e-9) & (family < hi - 1e-9)]
        offsets.append(family)
        index.append(np.full(family.shape[0], i, dtype=np.int64))
        starts.append(starts[-1] + family.shape[0])
    all_offsets = np.concatenate(offsets) if offsets else np.zeros(0)
    all_index = np.concatenate(index) if index else np.zeros(0, dtype=np.int64)
    plane_normals = normals[all_index]
    shift = all_offsets - plane_normals @ centre
    origins = centre[None, :] + shift[:, None] * plane_normals
    return CandidatePlanes(normals=np.ascontiguousarray(normals, dtype=np.float64),
                           offsets=all_offsets, normal_index=all_index,
                           starts=np.asarray(starts, dtype=np.int64), origins=origins)
