"""The deposition deviation figure of ``groundstation report``: top and side views of every
marker coloured by its distance to the nearest target bead, with the bead stretches no marker
reached drawn in red.

The target comes from the G-code the run flew (``slices/chunk_NNN.gcode`` next to the log) and
the bead width from the run's ``summary.json``; the markers, the chunk each was laid for and the
chunk bounds from the recorded log. Without the G-code or the bead width there is no figure.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..recording.replay import ReplayModel
from ..slicing.gcode_interpreter import interpret_gcode
from .deposition_score import DepositionScore, extruding_segments, score_deposition

FIGURE = "deposition_deviation.png"
_GCODE = re.compile(r"chunk_(\d+)\.gcode$")


def run_targets(run_dir: Path) -> dict[int, np.ndarray]:
    """Extruding segments of every chunk's G-code in ``run_dir/slices`` (empty if none)."""
    targets: dict[int, np.ndarray] = {}
    for path in sorted((Path(run_dir) / "slices").glob("chunk_*.gcode")):
        m = _GCODE.search(path.name)
        if m is None:
            continue
        tp = interpret_gcode(path.read_text(encoding="utf-8"), source=path.name)
        targets[int(m.group(1))] = extruding_segments(tp.start, tp.end, tp.extrude)
    return targets


def run_bead_width(run_dir: Path) -> float | None:
    """The bead width the run was scored with (summary.json), None when unknown."""
    try:
        summary = json.loads((Path(run_dir) / "summary.json").read_text())
        return float(summary["deposition"]["bead_width_m"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def score_replay(model: ReplayModel, run_dir: Path) -> DepositionScore | None:
    """Score the logged markers against the run folder's G-code; None without a target."""
    targets = run_targets(run_dir)
    bead = run_bead_width(run_dir)
    if not targets or bead is None:
        return None
    bounds = {cid: (v.min(axis=0), v.max(axis=0))
              for cid, (v, _f) in model.chunk_meshes.items() if len(v)}
    return score_deposition(targets, bounds, model.marker_xyz, model.marker_chunk, bead)


def deviation_figure(score: DepositionScore, out_dir: Path) -> Path:
    """Top (x-y) and side (x-z) views coloured by each marker's deviation (cm)."""
    fig = Figure(figsize=(12, 5.5))
    dev_cm = 100.0 * np.where(np.isfinite(score.marker_deviation), score.marker_deviation,
                              np.nan)
    vmax = 100.0 * score.bead_width  # a full bead width off is the top of the scale
    missed = score.bead_samples[~(score.bead_gap <= score.bead_width / 2)]
    xyz = score.marker_xyz
    mappable = None
    for k, (title, (i, j)) in enumerate((("top view", (0, 1)), ("side view", (0, 2)))):
        ax = fig.add_subplot(1, 2, k + 1)
        if len(score.bead_samples):
            ax.plot(score.bead_samples[:, i], score.bead_samples[:, j], ",", color="0.75",
                    label="target beads (G-code)")
        if len(xyz):
            order = np.argsort(np.nan_to_num(dev_cm))  # worst drawn last, on top
            mappable = ax.scatter(xyz[order, i], xyz[order, j], c=dev_cm[order], s=2,
                                  cmap="viridis", vmin=0.0, vmax=vmax, linewidths=0)
        if len(missed):
            ax.plot(missed[:, i], missed[:, j], ".", color="tab:red", markersize=2,
                    label="bead without a marker within half a bead width")
        ax.set_title(title)
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)" if j == 1 else "z up (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="upper right", fontsize=7, markerscale=6)
    if mappable is not None:
        fig.colorbar(mappable, ax=fig.axes, label="marker distance to the nearest bead (cm)",
                     shrink=0.8)
    t = score.total
    fig.suptitle(f"Deposition against the G-code: coverage {100 * t.coverage:.1f} %, "
                 f"overspray {t.overspray} of {t.markers} markers, "
                 f"{t.markers_outside_chunk} outside their chunk")
    path = Path(out_dir) / FIGURE
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path
