"""A braille dot canvas rendered as Rich text: plots and top/side views inside a terminal.

Each terminal cell holds 2 x 4 dots, so a 30 x 8 cell widget draws 60 x 32 dots. Dots are set
through numpy so a redraw at the console's 8 Hz stays cheap; each cell takes the colour of the
last thing drawn into it. Coordinates given to :class:`View` are world units (metres, seconds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rich.style import Style
from rich.text import Text

# dot (column 0..1, row 0..3) -> bit of the braille code point U+2800
_BITS = np.array([[0x01, 0x08], [0x02, 0x10], [0x04, 0x20], [0x40, 0x80]], dtype=np.uint8)


class BrailleCanvas:
    """``width`` x ``height`` terminal cells of braille dots, origin at the bottom left."""

    def __init__(self, width: int, height: int) -> None:
        self.width, self.height = max(1, width), max(1, height)
        self.bits = np.zeros((self.height, self.width), np.uint8)
        self.colour = np.zeros((self.height, self.width), np.int16)
        self.palette: list[str] = [""]

    @property
    def dots(self) -> tuple[int, int]:
        """(columns, rows) of dots."""
        return 2 * self.width, 4 * self.height

    def _colour_index(self, colour: str) -> int:
        if colour not in self.palette:
            self.palette.append(colour)
        return self.palette.index(colour)

    def points(self, dx: np.ndarray, dy: np.ndarray, colour: str) -> None:
        """Set dots at integer dot coordinates (x right, y up); out-of-range dots are dropped."""
        dx = np.asarray(dx, dtype=np.int64).ravel()
        dy = np.asarray(dy, dtype=np.int64).ravel()
        w, h = self.dots
        keep = (dx >= 0) & (dx < w) & (dy >= 0) & (dy < h)
        dx, dy = dx[keep], dy[keep]
        if not len(dx):
            return
        row_dot = (h - 1) - dy  # rows counted from the top
        cy, cx = row_dot // 4, dx // 2
        np.bitwise_or.at(self.bits, (cy, cx), _BITS[row_dot % 4, dx % 2])
        self.colour[cy, cx] = self._colour_index(colour)

    def mask(self, mask: np.ndarray, colour: str) -> None:
        """Set every dot where ``mask`` (rows of dots, top row first) is true."""
        ys, xs = np.nonzero(mask)
        self.points(xs, self.dots[1] - 1 - ys, colour)

    def lines(self, dx: np.ndarray, dy: np.ndarray, colour: str) -> None:
        """A polyline through dot coordinates (NaN breaks the line)."""
        dx, dy = np.asarray(dx, float), np.asarray(dy, float)
        if len(dx) == 0:
            return
        if len(dx) == 1:
            self.points(np.round(dx), np.round(dy), colour)
            return
        x0, x1, y0, y1 = dx[:-1], dx[1:], dy[:-1], dy[1:]
        ok = np.isfinite(x0) & np.isfinite(x1) & np.isfinite(y0) & np.isfinite(y1)
        x0, x1, y0, y1 = x0[ok], x1[ok], y0[ok], y1[ok]
        w, h = self.dots
        # clip wildly out of range segments so the step count stays bounded
        x0, x1 = np.clip(x0, -w, 2 * w), np.clip(x1, -w, 2 * w)
        y0, y1 = np.clip(y0, -h, 2 * h), np.clip(y1, -h, 2 * h)
        steps = np.maximum(np.abs(x1 - x0), np.abs(y1 - y0)).astype(int) + 1
        idx = np.repeat(np.arange(len(steps)), steps)
        frac = (np.arange(steps.sum()) - np.repeat(np.cumsum(steps) - steps, steps)) / np.maximum(
            np.repeat(steps - 1, steps), 1)
        xs = x0[idx] + (x1 - x0)[idx] * frac
        ys = y0[idx] + (y1 - y0)[idx] * frac
        self.points(np.round(xs), np.round(ys), colour)

    def to_text(self) -> Text:
        """The canvas as Rich text, one line per cell row."""
        text = Text(no_wrap=True, overflow="crop")
        styles = [Style.parse(c) if c else Style() for c in self.palette]
        for r in range(self.height):
            row_bits, row_col = self.bits[r], self.colour[r]
            start = 0
            for c in range(1, self.width + 1):
                if c == self.width or row_col[c] != row_col[start]:
                    chars = "".join(chr(0x2800 + int(b)) for b in row_bits[start:c])
                    text.append(chars, styles[int(row_col[start])])
                    start = c
            if r < self.height - 1:
                text.append("\n")
        return text


@dataclass(frozen=True)
class View:
    """Maps world coordinates (u right, v up) onto a canvas' dots."""

    u0: float
    u1: float
    v0: float
    v1: float
    columns: int
    rows: int

    @classmethod
    def fit(cls, canvas: BrailleCanvas, u: tuple[float, float], v: tuple[float, float],
            equal: bool = True, margin: float = 0.05) -> View:
        """A view showing ``u`` x ``v``; ``equal`` keeps metres square (for top/side views)."""
        (u0, u1), (v0, v1) = u, v
        if not (np.isfinite(u0) and np.isfinite(u1) and u1 > u0):
            u0, u1 = (u0 - 0.5, u0 + 0.5) if np.isfinite(u0) else (-1.0, 1.0)
        if not (np.isfinite(v0) and np.isfinite(v1) and v1 > v0):
            v0, v1 = (v0 - 0.5, v0 + 0.5) if np.isfinite(v0) else (-1.0, 1.0)
        du, dv = (u1 - u0) * margin, (v1 - v0) * margin
        u0, u1, v0, v1 = u0 - du, u1 + du, v0 - dv, v1 + dv
        cols, rows = canvas.dots
        if equal:
            scale = max((u1 - u0) / cols, (v1 - v0) / rows)
            uc, vc = (u0 + u1) / 2, (v0 + v1) / 2
            u0, u1 = uc - scale * cols / 2, uc + scale * cols / 2
            v0, v1 = vc - scale * rows / 2, vc + scale * rows / 2
        return cls(u0, u1, v0, v1, cols, rows)

    def to_dots(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        du = (np.asarray(u, float) - self.u0) / (self.u1 - self.u0) * (self.columns - 1)
        dv = (np.asarray(v, float) - self.v0) / (self.v1 - self.v0) * (self.rows - 1)
        return du, dv

    def dot_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World coordinates of every dot: (u, v) arrays shaped (rows, columns), top row first."""
        us = self.u0 + (np.arange(self.columns) / max(self.columns - 1, 1)) * (self.u1 - self.u0)
        vs = self.v1 - (np.arange(self.rows) / max(self.rows - 1, 1)) * (self.v1 - self.v0)
        return np.meshgrid(us, vs)


def triangles_mask(view: View, tri_uv: np.ndarray) -> np.ndarray:
    """Dots covered by any of the projected triangles ``tri_uv`` (n, 3, 2): (rows, columns)."""
    uu, vv = view.dot_centres()
    mask = np.zeros(uu.shape, bool)
    su = (view.u1 - view.u0) / max(view.columns - 1, 1)
    sv = (view.v1 - view.v0) / max(view.rows - 1, 1)
    for tri in np.asarray(tri_uv, float):
        a, b, c = tri
        area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if abs(area) < 1e-12:
            continue
        c0 = int(max(0, np.floor((tri[:, 0].min() - view.u0) / su)))
        c1 = int(min(view.columns, np.ceil((tri[:, 0].max() - view.u0) / su) + 1))
        r0 = int(max(0, np.floor((view.v1 - tri[:, 1].max()) / sv)))
        r1 = int(min(view.rows, np.ceil((view.v1 - tri[:, 1].min()) / sv) + 1))
        if c0 >= c1 or r0 >= r1:
            continue
        pu, pv = uu[r0:r1, c0:c1], vv[r0:r1, c0:c1]
        sign = np.sign(area)
        inside = np.ones(pu.shape, bool)
        for p, q in ((a, b), (b, c), (c, a)):
            edge = (q[0] - p[0]) * (pv - p[1]) - (q[1] - p[1]) * (pu - p[0])
            inside &= edge * sign >= -1e-12
        mask[r0:r1, c0:c1] |= inside
    return mask
