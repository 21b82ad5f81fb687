"""Pictures for the console, as Rich text: chunk views, the deposition, per-axis plots.

Pure functions of the run's state (no Textual here), so they are tested directly and reused
by every view. World frame ENU, metres; top views look down z, side views look along +y.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from rich.text import Text

from ..run_state import ChunkView
from .canvas import BrailleCanvas, View, triangles_mask

STATUS_COLOURS = {"pending": "grey50", "printing": "yellow", "interrupted": "dark_orange",
                  "done": "green", "failed": "red"}
UAV_COLOURS = ["bright_cyan", "bright_magenta", "bright_blue", "bright_red", "bright_white",
               "orange1", "chartreuse1", "deep_pink2"]
REFERENCE_COLOUR = "dodger_blue1"
MEASURED_COLOUR = "green3"
ON_TRACK_COLOUR = "bright_white"  # reference and measured in the same cell
TIP_COLOUR = "dark_orange"
PROJECTIONS = {"top": (0, 1), "side": (0, 2)}  # (u, v) world axes


class ChunkPicture:
    """Chunk meshes projected once per view size; a redraw only recolours them by status."""

    def __init__(self, meshes: Mapping[int, tuple[np.ndarray, np.ndarray]]) -> None:
        self.meshes = {cid: (np.asarray(v, float), np.asarray(f, int))
                       for cid, (v, f) in meshes.items()}
        self._cache: dict[tuple, tuple[View, dict[int, np.ndarray]]] = {}
        if self.meshes:
            allv = np.vstack([v for v, _ in self.meshes.values()])
            self.lo, self.hi = allv.min(axis=0), allv.max(axis=0)
        else:
            self.lo, self.hi = np.full(3, -1.0), np.full(3, 1.0)

    def _masks(self, canvas: BrailleCanvas, projection: str, extent: tuple
               ) -> tuple[View, dict[int, np.ndarray]]:
        key = (canvas.width, canvas.height, projection, extent)
        if key not in self._cache:
            iu, iv = PROJECTIONS[projection]
            (u0, u1), (v0, v1) = extent
            view = View.fit(canvas, (u0, u1), (v0, v1))
            masks = {cid: triangles_mask(view, v[f][:, :, [iu, iv]])
                     for cid, (v, f) in self.meshes.items()}
            self._cache = {k: c for k, c in self._cache.items() if k[2] != projection}
            self._cache[key] = (view, masks)
        return self._cache[key]

    def extent(self, projection: str, extra: Sequence[Sequence[float]] = ()) -> tuple:
        iu, iv = PROJECTIONS[projection]
        lo, hi = self.lo.copy(), self.hi.copy()
        for p in extra:
            lo, hi = np.minimum(lo, p), np.maximum(hi, p)
        return ((round(float(lo[iu]), 1), round(float(hi[iu]), 1)),
                (round(float(lo[iv]), 1), round(float(hi[iv]), 1)))

    def draw(self, width: int, height: int, projection: str, chunks: Mapping[int, ChunkView],
             uavs: Mapping[str, tuple[float, float, float] | None] | None = None,
             selected: int | None = None) -> Text:
        """Chunks coloured by status (upper chunks over lower ones), UAVs as small crosses.

        The view frames the structure; a UAV outside it is drawn on the nearest border.
        """
        canvas = BrailleCanvas(width, height)
        view, masks = self._masks(canvas, projection, self.extent(projection))
        depth = 2 if projection == "top" else 1  # draw far things first
        order = sorted(masks, key=lambda c: float(self.meshes[c][0][:, depth].mean())
                       * (1 if projection == "top" else -1))
        for cid in order:
            status = chunks[cid].status if cid in chunks else "pending"
            colour = STATUS_COLOURS.get(status, "white")
            if cid == selected:
                colour = f"bold {colour} on grey23"
            canvas.mask(masks[cid], colour)
        iu, iv = PROJECTIONS[projection]
        for k, (_name, p) in enumerate((uavs or {}).items()):
            if p is None:
                continue
            du, dv = view.to_dots(np.array([p[iu]]), np.array([p[iv]]))
            # a UAV outside the structure's box sits on the border, on its side
            cx = np.clip(np.round(du[0]), 1, view.columns - 2)
            cy = np.clip(np.round(dv[0]), 1, view.rows - 2)
            canvas.points(np.array([cx - 1, cx, cx + 1, cx, cx]),
                          np.array([cy, cy, cy, cy - 1, cy + 1]), UAV_COLOURS[k % 8])
        return canvas.to_text()


def deposition_view(width: int, height: int, deposits: Sequence[tuple[str, np.ndarray]],
                    uav_names: Sequence[str], bounds: tuple[np.ndarray, np.ndarray] | None,
                    projection: str = "top") -> Text:
    """Deposited markers seen from above, coloured by the UAV that laid them."""
    canvas = BrailleCanvas(width, height)
    iu, iv = PROJECTIONS[projection]
    pts_all = [p for _, p in deposits if len(p)]
    if bounds is None and pts_all:
        allp = np.vstack(pts_all)
        bounds = (allp.min(axis=0), allp.max(axis=0))
    if bounds is None:
        bounds = (np.full(3, -1.0), np.full(3, 1.0))
    lo, hi = bounds
    view = View.fit(canvas, (float(lo[iu]), float(hi[iu])), (float(lo[iv]), float(hi[iv])))
    for name, pts in deposits:
        if not len(pts):
            continue
        k = list(uav_names).index(name) if name in uav_names else 0
        du, dv = view.to_dots(pts[:, iu], pts[:, iv])
        canvas.points(np.round(du), np.round(dv), UAV_COLOURS[k % 8])
    return canvas.to_text()


def axis_plot(width: int, height: int, label: str, t: np.ndarray, reference: np.ndarray,
              measured: np.ndarray, t_window: tuple[float, float]) -> Text:
    """Reference (blue) and measured (green) of one axis against time, value range on the left;
    white where both pass through the same cell.

    The left 7 columns carry the label and the range; the plot takes the rest.
    """
    margin = 7
    plot_w = max(4, width - margin)
    canvas = BrailleCanvas(plot_w, height)
    values = np.concatenate([np.asarray(reference, float), np.asarray(measured, float)])
    values = values[np.isfinite(values)]
    if len(values):
        lo, hi = float(values.min()), float(values.max())
        pad = max(0.02, 0.1 * (hi - lo))
        lo, hi = lo - pad, hi + pad
    else:
        lo, hi = -1.0, 1.0
    view = View.fit(canvas, t_window, (lo, hi), equal=False, margin=0.0)
    reference_cells = np.zeros_like(canvas.bits, dtype=bool)
    for series, colour in ((reference, REFERENCE_COLOUR), (measured, MEASURED_COLOUR)):
        if len(t):
            du, dv = view.to_dots(t, series)
            canvas.lines(du, dv, colour)
        if colour == REFERENCE_COLOUR:
            reference_cells = canvas.bits != 0
    # a cell holding both lines would show only the last one drawn: give it a colour of its own
    measured_index = canvas.palette.index(MEASURED_COLOUR) if MEASURED_COLOUR in canvas.palette \
        else -1
    both = reference_cells & (canvas.colour == measured_index)
    if both.any():
        canvas.colour[both] = canvas._colour_index(ON_TRACK_COLOUR)
    plot = canvas.to_text().split("\n")
    side = [f"{label:<{margin}}", f"{hi:+{margin - 1}.2f} ", "", f"{lo:+{margin - 1}.2f} "]
    out = Text(no_wrap=True, overflow="crop")
    for r, line in enumerate(plot):
        if r == 0:
            left = side[0]
        elif r == 1 or (height <= 2 and r == 0):
            left = side[1]
        elif r == len(plot) - 1:
            left = side[3]
        else:
            left = ""
        out.append(f"{left:<{margin}}"[:margin], "bold" if r == 0 else "dim")
        out.append_text(line)
        if r < len(plot) - 1:
            out.append("\n")
    return out


def progress_bar(fraction: float, width: int = 8) -> Text:
    """A block progress bar of ``width`` cells with eighth-cell resolution."""
    fraction = 0.0 if not np.isfinite(fraction) else min(1.0, max(0.0, fraction))
    eighths = int(round(fraction * width * 8))
    full, part = divmod(eighths, 8)
    bar = "█" * full + ("" if part == 0 else " ▏▎▍▌▋▊▉"[part])
    return Text(bar.ljust(width, "·")[:width], style="green" if fraction >= 1 else "yellow",
                end="")
