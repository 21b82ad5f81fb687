"""A picture of a chunk's tool paths: beads coloured by layer, travel in grey, the UAV path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection  # noqa: E402

from .gcode_interpreter import Toolpath  # noqa: E402
from .timed_path import TimedPath  # noqa: E402


def plot_toolpath(toolpath: Toolpath, path: TimedPath | None, out: Path | str,
                  title: str = "") -> Path:
    """Write a PNG with the extruding segments, travel and (optionally) the UAV path."""
    out = Path(out)
    fig = plt.figure(figsize=(7, 6), dpi=110)
    ax = fig.add_subplot(projection="3d")
    first = int(np.argmax(toolpath.extrude)) if toolpath.extrude.any() else 0
    # Skip the travel from the machine origin that precedes the first bead.
    segs = np.stack([toolpath.start, toolpath.end], axis=1)[first:]
    ext = toolpath.extrude[first:]
    if (~ext).any():
        ax.add_collection3d(Line3DCollection(segs[~ext], colors="0.7", linewidths=0.4))
    if ext.any():
        layers = toolpath.layer[first:][ext].astype(float)
        span = max(float(np.ptp(layers)), 1.0)
        colours = plt.cm.viridis((layers - layers.min()) / span)
        ax.add_collection3d(Line3DCollection(segs[ext], colors=colours, linewidths=1.4))
    pts = segs[ext].reshape(-1, 3) if ext.any() else segs.reshape(-1, 3)
    if path is not None:
        ax.plot(*path.p.T, color="tab:blue", linewidth=0.5, alpha=0.6, label="UAV path")
        pts = np.vstack([pts, path.p])
        ax.legend(loc="upper left")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(max(0.0, centre[2] - half), centre[2] + half)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title or "tool paths")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
