"""Choose the slicer named in the mission: the built-in one, CuraEngine or PrusaSlicer."""

from __future__ import annotations

from collections.abc import Callable

import trimesh

from ..errors import SlicingError
from ..mission.schema import SlicerSettings
from .builtin_slicer import slice_builtin
from .cura_backend import slice_cura
from .prusa_backend import slice_prusa

SliceFunction = Callable[[trimesh.Trimesh, SlicerSettings, str], str]

BACKENDS: dict[str, SliceFunction] = {
    "builtin": slice_builtin,
    "cura": slice_cura,
    "prusa": slice_prusa,
}


def slice_mesh(mesh: trimesh.Trimesh, settings: SlicerSettings, name: str = "chunk",
               backend: str | None = None) -> str:
    """G-code text for ``mesh`` from ``backend`` (default: the mission's ``slicer.backend``)."""
    chosen = backend or settings.backend
    try:
        fn = BACKENDS[chosen]
    except KeyError:
        raise SlicingError(f"unknown slicer backend {chosen!r} "
                           f"(known: {', '.join(BACKENDS)})") from None
    return fn(mesh, settings, name)
