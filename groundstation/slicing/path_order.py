"""Order the beads of a layer to keep travel short.

Greedy nearest neighbour: walls first, then infill, each time taking the bead whose nearest
entry point (any vertex of a loop, which becomes its seam, or either end of an open bead) is
closest to where the tip is. Cheap, deterministic, and good enough for a handful of beads.
"""

from __future__ import annotations

import numpy as np

from .layer_paths import BeadPath


def _entry(path: BeadPath, here: np.ndarray) -> tuple[float, BeadPath]:
    pts = path.points
    if path.closed:
        d = np.linalg.norm(pts - here, axis=1)
        i = int(np.argmin(d))
        return float(d[i]), BeadPath(np.roll(pts, -i, axis=0), True, path.feature)
    d0 = float(np.linalg.norm(pts[0] - here))
    d1 = float(np.linalg.norm(pts[-1] - here))
    if d1 < d0:
        return d1, BeadPath(pts[::-1].copy(), False, path.feature)
    return d0, path


def _exit(path: BeadPath) -> np.ndarray:
    return path.points[0] if path.closed else path.points[-1]


def order_paths(paths: list[BeadPath], start: np.ndarray | None) -> list[BeadPath]:
    """Beads in print order, oriented and with loop seams chosen; walls before infill."""
    walls = [p for p in paths if p.feature != "FILL"]
    fill = [p for p in paths if p.feature == "FILL"]
    here = start
    ordered: list[BeadPath] = []
    for group in (walls, fill):
        remaining = list(group)
        if group is fill and remaining:
            # Infill is already in boustrophedon order: only pick the nearer end of the run.
            if here is not None:
                d_first = _entry(remaining[0], here)[0]
                d_last = _entry(remaining[-1], here)[0]
                if d_last < d_first:
                    remaining = remaining[::-1]
            for p in remaining:
                oriented = _entry(p, here)[1] if here is not None else p
                ordered.append(oriented)
                here = _exit(oriented)
            continue
        while remaining:
            if here is None:
                choice, oriented = 0, remaining[0]
            else:
                scored = [_entry(p, here) for p in remaining]
                choice = int(np.argmin([s[0] for s in scored]))
                oriented = scored[choice][1]
            ordered.append(oriented)
            here = _exit(oriented)
            remaining.pop(choice)
    return ordered
