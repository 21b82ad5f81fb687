"""The report's figures, drawn with matplotlib's Agg backend straight into PNG files.

Figures follow the paper (ICRA 2024): Fig. 4, 3D reference vs measured UAV and extruder paths
per group of chunks; Fig. 5, per-axis reference vs measured over a time window; Fig. 6, the
deposition sequence chunk by chunk. Plus tracking-error histograms, battery, and NMPC solve
time. Every function takes the replay model and a folder and returns the file it wrote.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import mpl_toolkits.mplot3d  # noqa: F401 - registers the 3d projection
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..recording.replay import ReplayModel
from .metrics import completion_order, solve_times, tracking

if TYPE_CHECKING:
    from mpl_toolkits.mplot3d import Axes3D

# the paper's colours for Fig. 4: reference UAV blue, measured UAV green, extruder reference
# red, measured extruder orange
REF_UAV, MEAS_UAV, REF_TIP, MEAS_TIP = "tab:blue", "tab:green", "tab:red", "tab:orange"
DPI = 110


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    return path


def _equal_3d(ax: Axes3D, pts: np.ndarray) -> None:
    if not len(pts):
        return
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    centre, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 0.05)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(max(0.0, centre[2] - half), centre[2] + half)


def chunk_groups(order: list[int], size: int) -> list[list[int]]:
    """Consecutive chunks of the print, ``size`` per group (the paper groups C0-C2, C3-C4...)."""
    size = max(1, size)
    return [order[i:i + size] for i in range(0, len(order), size)]


def fig4_paths(model: ReplayModel, out: Path, group_size: int = 3) -> Path:
    """3D reference vs measured UAV and extruder paths while printing, one panel per group."""
    groups = chunk_groups([c for c in completion_order(model)
                           if any((t.ref_chunk == c).any() for t in model.uavs.values())],
                          group_size) or [[]]
    cols = min(3, len(groups))
    rows = int(np.ceil(len(groups) / cols))
    fig = Figure(figsize=(5.2 * cols, 4.6 * rows))
    for g, chunks in enumerate(groups):
        ax = fig.add_subplot(rows, cols, g + 1, projection="3d")
        every = []
        labelled = False
        for track in model.uavs.values():
            for cid in chunks:
                sel = (track.ref_chunk == cid) & np.array([leg == "print" for leg in
                                                          track.ref_leg], bool)
                if not sel.any():
                    continue
                t = track.ref_t[sel]
                series = ((track.ref_position[sel], REF_UAV, "reference UAV"),
                          (track.measured_at(t), MEAS_UAV, "measured UAV"),
                          (track.ref_tip[sel], REF_TIP, "reference extruder"),
                          (track.measured_tip_at(t), MEAS_TIP, "measured extruder"))
                for pts, colour, label in series:
                    ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=colour, lw=0.8,
                            label=None if labelled else label)
                    every.append(pts)
                labelled = True
        _equal_3d(ax, np.vstack(every) if every else np.zeros((0, 3)))
        names = ", ".join(f"C{c}" for c in chunks) or "no chunk printed"
        ax.set_title(f"({chr(97 + g)}) {names}", fontsize=10)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        if g == 0 and labelled:
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Reference and measured UAV and extruder positions while printing")
    fig.tight_layout()
    return _save(fig, out / "fig4_paths_3d.png")


def fig5_axes(model: ReplayModel, out: Path, uav: str, window: tuple[float, float]) -> Path:
    """Per-axis reference, measured UAV and measured extruder over ``window`` for one UAV."""
    t0, t1 = window
    w = model.window(uav, t0, t1)
    fig = Figure(figsize=(9, 6.5))
    axes = fig.subplots(3, 1, sharex=True)
    for k, (ax, name) in enumerate(zip(axes, "XYZ")):
        ax.plot(w.t, w.reference[:, k], color=REF_UAV, lw=1.0, label="reference UAV")
        ax.plot(w.t, w.measured[:, k], color=MEAS_UAV, lw=0.9, label="measured UAV")
        ax.plot(w.t, w.tip_reference[:, k], color=REF_TIP, lw=0.8, ls="--",
                label="reference extruder")
        ax.plot(w.t, w.tip_measured[:, k], color=MEAS_TIP, lw=0.8, label="measured extruder")
        ax.set_ylabel(f"{name} (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=4, loc="upper right")
    axes[-1].set_xlabel("vehicle time (s)")
    fig.suptitle(f"{uav}: reference vs measured per axis, t = {t0:.0f} to {t1:.0f} s")
    fig.tight_layout()
    return _save(fig, out / "fig5_axes.png")


def fig6_sequence(model: ReplayModel, out: Path, max_panels: int = 18) -> Path:
    """Deposition after each chunk: earlier chunks grey, the chunk just printed in colour."""
    order = [c for c in completion_order(model) if (model.marker_chunk == c).any()][:max_panels]
    panels: list[int | None] = list(order) or [None]
    cols = min(6, len(panels))
    rows = int(np.ceil(len(panels) / cols))
    fig = Figure(figsize=(2.8 * cols, 2.8 * rows + 0.4))
    pts_all = model.marker_xyz
    for i, cid in enumerate(panels):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        if cid is not None:
            before = np.isin(model.marker_chunk, order[:i])
            now = model.marker_chunk == cid
            ax.scatter(*pts_all[before].T, s=0.6, color="0.6", depthshade=False)
            ax.scatter(*pts_all[now].T, s=0.9, color=f"C{i % 10}", depthshade=False)
            ax.set_title(f"C{cid}", fontsize=9)
        else:
            ax.set_title("no deposition logged", fontsize=9)
        _equal_3d(ax, pts_all)
        ax.set_xticklabels([])
        ax.set_yticklabels([])
        ax.set_zticklabels([])
    fig.suptitle("Deposition sequence, chunk by chunk (markers from the measured tip)")
    fig.tight_layout()
    return _save(fig, out / "fig6_deposition_sequence.png")


def tracking_histograms(model: ReplayModel, out: Path) -> Path:
    """Histograms of the per-axis error while extruding, UAV body and extruder tip."""
    tr = tracking(model)
    fig = Figure(figsize=(10, 5.5))
    axes = fig.subplots(2, 3, sharey="row")
    for row, (what, err) in enumerate((("UAV body", tr.body), ("extruder tip", tr.tip))):
        for k, axis in enumerate("xyz"):
            ax = axes[row][k]
            if len(err):
                ax.hist(100 * err[:, k], bins=40, color=MEAS_UAV if row == 0 else MEAS_TIP)
            ax.set_title(f"{what}, {axis}", fontsize=9)
            ax.set_xlabel("error (cm)")
            ax.grid(alpha=0.3)
    fig.suptitle("Tracking error while extruding (measured - reference)")
    fig.tight_layout()
    return _save(fig, out / "tracking_error_histograms.png")


def battery_plot(model: ReplayModel, out: Path) -> Path:
    """Battery state of charge and voltage of every UAV over the run."""
    fig = Figure(figsize=(9, 5))
    ax_pct, ax_v = fig.subplots(2, 1, sharex=True)
    for name, track in model.uavs.items():
        t, pct = track.status_series("battery")
        _, volts = track.status_series("voltage")
        ax_pct.plot(t, 100 * pct, label=name)
        ax_v.plot(t, volts, label=name)
    ax_pct.set_ylabel("battery (%)")
    ax_v.set_ylabel("voltage (V)")
    ax_v.set_xlabel("vehicle time (s)")
    for ax in (ax_pct, ax_v):
        ax.grid(alpha=0.3)
    ax_pct.legend(fontsize=8)
    fig.suptitle("Battery")
    fig.tight_layout()
    return _save(fig, out / "battery.png")


def solve_time_plot(model: ReplayModel, out: Path) -> Path:
    """NMPC solve time against time and its distribution, per UAV."""
    fig = Figure(figsize=(10, 4.5))
    ax_t, ax_h = fig.subplots(1, 2, gridspec_kw={"width_ratios": [2, 1]})
    times = solve_times(model)
    for name, track in model.uavs.items():
        ax_t.plot(track.nmpc_t, 1e3 * track.solve_time, lw=0.5, label=name)
        if len(times[name]):
            ax_h.hist(1e3 * times[name], bins=50, alpha=0.6, label=name)
    ax_t.set_xlabel("vehicle time (s)")
    ax_t.set_ylabel("solve time (ms)")
    ax_h.set_xlabel("solve time (ms)")
    for ax in (ax_t, ax_h):
        ax.grid(alpha=0.3)
    ax_t.legend(fontsize=8)
    fig.suptitle("NMPC solve time")
    fig.tight_layout()
    return _save(fig, out / "nmpc_solve_time.png")
