"""The one world-z layer grid shared by every chunk.

Layer ``k`` occupies ``k*h .. (k+1)*h`` above world z = 0: it is cut at its mid-plane
``(k + 0.5) * h`` and printed with the tip at its top ``(k + 1) * h`` (the nozzle rides on the bead
it lays). Because every chunk uses the same grid, a chunk stacked on another continues exactly on
the next layer, and a chunk that starts on an inclined face starts at the first mid-plane inside
it. CuraEngine with ``layer_height_0 = layer_height`` and ``remove_empty_first_layers = false``
uses the same grid, which is what lets its output be compared layer by layer.
"""

from __future__ import annotations

import math

_EPS = 1e-9


def layers_in_range(z_min: float, z_max: float, layer_height: float) -> range:
    """Indices of the layers whose mid-plane lies in ``[z_min, z_max)``.

    Half-open, so that two chunks stacked on a horizontal cut exactly at a mid-plane neither
    both skip nor both print that layer: the upper one prints it.
    """
    first = math.ceil((z_min - _EPS) / layer_height - 0.5)
    last = math.ceil((z_max - _EPS) / layer_height - 0.5) - 1
    return range(max(first, 0), last + 1)


def section_z(k: int, layer_height: float, z_min: float, z_max: float) -> float:
    """Where to cut layer ``k`` of a chunk: its mid-plane, nudged inside when it lies on the
    chunk's bottom face (a cut through a face is degenerate)."""
    nudge = 1e-6 * max(layer_height, 1e-3)
    return min(max(layer_mid_z(k, layer_height), z_min + nudge), z_max - nudge)


def layer_mid_z(k: int, layer_height: float) -> float:
    """Height at which layer ``k`` is cut from the mesh (m)."""
    return (k + 0.5) * layer_height


def layer_top_z(k: int, layer_height: float) -> float:
    """Tip height while printing layer ``k`` (m)."""
    return (k + 1) * layer_height


def layer_of_tip_z(z: float, layer_height: float) -> int:
    """The layer a tip at height ``z`` prints (the nearest grid top)."""
    return int(round(z / layer_height)) - 1
