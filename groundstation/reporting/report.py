"""``groundstation report``: every figure of a logged run and a ``report.md`` tying them up."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..recording.replay import ReplayModel
from . import figures
from .deposition_figure import FIGURE as DEPOSITION_FIGURE
from .deposition_figure import deviation_figure, score_replay
from .deposition_score import DepositionScore
from .markdown import render_report
from .metrics import Tracking, busiest_uav, chunk_records, default_window, solve_times, tracking


class ReportError(UserError):
    """The report cannot be written (output folder unusable, window outside the log...)."""

    exit_code = 12


@dataclass
class ReportResult:
    out_dir: Path
    markdown: Path
    figures: dict[str, Path] = field(default_factory=dict)


def write_run_report(model: ReplayModel, out_dir: Path, window: tuple[float, float] | None = None,
                     uav: str | None = None, group_size: int = 3) -> ReportResult:
    """Draw every figure of ``model`` into ``out_dir`` and write ``report.md`` beside them."""
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot create {out_dir}: {exc}") from None
    if window is None:
        window = default_window(model)
    t0, t1 = window
    if not t1 > t0:
        raise ReportError(f"the time window {t0:g} to {t1:g} s is empty")
    if t1 < model.t_start or t0 > model.t_end:
        raise ReportError(f"the time window {t0:g} to {t1:g} s is outside the log "
                          f"({model.t_start:.1f} to {model.t_end:.1f} s)")
    if uav is not None and uav not in model.uavs:
        raise ReportError(f"no UAV named {uav!r} in the log (has {', '.join(model.uavs)})")
    uav = uav or busiest_uav(model, t0, t1)
    result = ReportResult(out_dir, out_dir / "report.md")
    f = result.figures
    f["fig4"] = figures.fig4_paths(model, out_dir, group_size)
    if uav is not None:
        f["fig5"] = figures.fig5_axes(model, out_dir, uav, (t0, t1))
    f["fig6"] = figures.fig6_sequence(model, out_dir)
    f["tracking"] = figures.tracking_histograms(model, out_dir)
    f["battery"] = figures.battery_plot(model, out_dir)
    f["solve_time"] = figures.solve_time_plot(model, out_dir)
    # the score needs the G-code and bead width of the run folder the log sits in
    score = score_replay(model, Path(model.path).parent)
    if score is not None:
        f["deposition"] = deviation_figure(score, out_dir)
    result.markdown.write_text(render_markdown(model, result, uav, (t0, t1), score))
    return result


def _summary_beside(model: ReplayModel) -> dict | None:
    """The summary.json of the run folder the log sits in, if any (what only the run knew:
    its outcome, errors, links)."""
    path = Path(model.path).parent / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) and "chunks_done" in summary else None


def _cm(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{100 * x:.1f} cm"


def _s(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.1f}"


def render_markdown(model: ReplayModel, result: ReportResult, uav: str | None,
                    window: tuple[float, float], score: DepositionScore | None = None) -> str:
    """The report text: what the log holds, how well the fleet tracked, and the figures."""
    name = model.metadata.get("run", {}).get("mission", model.path.stem)
    records = chunk_records(model)
    done = sum(1 for r in records if r.status == "done")
    lines = ["## The log", "", f"Log `{model.path.name}`: {model.loss_note}.", "",
             f"- {done} of {len(records)} chunks printed, {len(model.marker_t)} deposition "
             f"markers, {len(model.uavs)} UAV(s)",
             f"- vehicle time {model.t_start:.1f} to {model.t_end:.1f} s"]
    st = solve_times(model)
    allst = np.concatenate(list(st.values())) if st else np.zeros(0)
    if len(allst):
        lines.append(f"- NMPC solve time median {1e3 * np.median(allst):.2f} ms, p95 "
                     f"{1e3 * np.percentile(allst, 95):.2f} ms, max {1e3 * allst.max():.2f} ms "
                     f"over {len(allst)} solves")
    warnings = [e for e in model.events if e[1] in ("warning", "error", "fatal")]
    tr = tracking(model)
    lines += ["", "## Tracking while extruding", "",
              "Absolute error between reference and measurement per axis (the paper reports "
              "5 to 6 cm for the extruder).", "",
              "| what | axis | mean | p95 | max |", "| --- | --- | --- | --- | --- |"]
    for what, err in (("UAV body", tr.body), ("extruder tip", tr.tip)):
        for axis, s in Tracking.summary_of(err).items():
            lines.append(f"| {what} | {axis} | {_cm(s['mean'])} | {_cm(s['p95'])} | "
                         f"{_cm(s['max'])} |")
    lines += ["", "![tracking error histograms](tracking_error_histograms.png)", "",
              "## Paths per chunk group (Fig. 4)", "",
              "Reference UAV (blue), measured UAV (green), extruder reference (red) and measured "
              "extruder (orange) while printing, chunks grouped in print order.", "",
              "![3D paths](fig4_paths_3d.png)", ""]
    if "fig5" in result.figures:
        lines += ["## Per-axis tracking over a window (Fig. 5)", "",
                  f"{uav}, vehicle time {window[0]:.0f} to {window[1]:.0f} s.", "",
                  "![per axis](fig5_axes.png)", ""]
    lines += ["## Deposition sequence (Fig. 6)", "",
              "Markers laid from the measured extruder tip, after each chunk (newest in colour).",
              "", "![deposition sequence](fig6_deposition_sequence.png)", "",
              "## Chunks", "",
              "| order | chunk | status | UAV(s) | start (s) | end (s) | markers |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in records:
        lines.append(f"| {r.order} | C{r.chunk} | {r.status} | {', '.join(r.uavs) or '-'} | "
                     f"{_s(r.start)} | {_s(r.end)} | {r.markers} |")
    lines += [""] + _deposition_lines(score)
    lines += ["## Battery and NMPC", "", "![battery](battery.png)", "",
              "![NMPC solve time](nmpc_solve_time.png)", ""]
    lines += ["## Warnings and errors", ""]
    lines += [f"- {t:.1f} s, {level}: {text}" for t, level, text in warnings] or ["- none"]
    return render_report(name, summary=_summary_beside(model), log_sections=lines)


def _deposition_lines(score: DepositionScore | None) -> list[str]:
    """The deposition score section: figures per chunk and the deviation figure."""
    if score is None:
        return ["## Deposition against the G-code", "",
                "Not scored: the log's folder holds no `slices/*.gcode` or no bead width in "
                "`summary.json`.", ""]
    t = score.total
    lines = ["## Deposition against the G-code", "",
             f"Coverage {100 * t.coverage:.1f} % of {t.target_length_m:.2f} m of bead (a marker "
             f"within {100 * score.bead_width / 2:.1f} cm), overspray {t.overspray} of "
             f"{t.markers} markers, {t.markers_outside_chunk} outside their chunk (bounds + "
             f"{100 * score.chunk_margin:.0f} cm); marker deviation p95 "
             f"{_cm(score.deviation_p95)}.", "",
             "| chunk | coverage | bead (m) | markers | overspray | outside |",
             "| --- | --- | --- | --- | --- | --- |"]
    for cid, c in sorted(score.chunks.items()):
        cov = "n/a" if not np.isfinite(c.coverage) else f"{100 * c.coverage:.1f} %"
        lines.append(f"| C{cid} | {cov} | {c.target_length_m:.2f} | "
                     f"{c.markers} | {c.overspray} | {c.markers_outside_chunk} |")
    return lines + ["", f"![deposition deviation]({DEPOSITION_FIGURE})", ""]
