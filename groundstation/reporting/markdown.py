"""The one ``report.md`` writer: the run's own summary (summary.json) and, for
``groundstation report``, what its log shows (figures, tracking, deposition), in one document.

A run writes report.md at its end from its summary alone; ``groundstation report`` renders the
log's sections and adds the summary of the run folder the log sits in. Both go through
:func:`render_report`, so a section reads the same wherever it is written. No matplotlib here:
the run's end must not import the figures.
"""

from __future__ import annotations

from pathlib import Path


def _fmt(x: object, unit: str = "", scale: float = 1.0, digits: int = 3) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float | int):
        return f"{x * scale:.{digits}g}{unit}"
    return str(x)


def render_report(title: str, summary: dict | None = None,
                  log_sections: list[str] | None = None) -> str:
    """Markdown for one run: the summary's sections, then the log's (each optional). With the
    log's sections the summary keeps only what the log does not show (outcome, times, errors,
    links); the tables come from the log."""
    out = [f"# Run report: {title}", ""]
    if summary is not None:
        out += summary_sections(summary, tables=log_sections is None)
    if log_sections:
        out += log_sections
    return "\n".join(out).rstrip("\n") + "\n"


def write_report(out_dir: Path, title: str, summary: dict | None = None,
                 log_sections: list[str] | None = None) -> Path:
    """Write ``out_dir/report.md`` (see :func:`render_report`); its path."""
    path = Path(out_dir) / "report.md"
    path.write_text(render_report(title, summary, log_sections))
    return path


def summary_sections(summary: dict, tables: bool = True) -> list[str]:
    """The run's summary: outcome, times, NMPC, errors, links; with ``tables`` also the tracking
    and chunk tables (a report without the log's)."""
    s = summary
    out: list[str] = []
    status = "completed" if s.get("completed") else "NOT completed"
    off = s.get("markers_off_chunk", {}).get("off")
    out.append(f"**{status}**: {s['chunks_done']} of {s['chunks_total']} chunks printed, "
               f"{s.get('markers', 0)} deposition markers"
               + (f", {off} of them off their chunk." if off else "."))
    out.append("")
    out.append(f"- vehicle time {_fmt(s.get('vehicle_time_s'), ' s')}, wall time "
               f"{_fmt(s.get('wall_time_s'), ' s')}, real-time factor "
               f"{_fmt(s.get('realtime_factor'), 'x')}")
    out.append(f"- makespan {_fmt(s.get('makespan_s'), ' s')}")
    nm = s.get("nmpc_solve_time_s", {})
    out.append(f"- NMPC solve time median {_fmt(nm.get('median'), ' ms', 1e3)}, p95 "
               f"{_fmt(nm.get('p95'), ' ms', 1e3)}, max {_fmt(nm.get('max'), ' ms', 1e3)} "
               f"over {nm.get('count', 0)} solves")
    if s.get("errors"):
        out += ["", "## Errors", ""] + [f"- {e}" for e in s["errors"]]
    if tables:
        out += ["", "## Tracking while printing (absolute error per axis)", "",
                "| what | axis | mean | p95 | max |", "| --- | --- | --- | --- | --- |"]
        for what, key in (("UAV body", "uav"), ("extruder tip", "extruder_tip")):
            for axis, e in s.get("tracking", {}).get(key, {}).items():
                out.append(f"| {what} | {axis} | {_fmt(e['mean'], ' cm', 100)} | "
                           f"{_fmt(e['p95'], ' cm', 100)} | {_fmt(e['max'], ' cm', 100)} |")
        out += ["", "The paper reports extruder deviations of 5 to 6 cm per axis.", "",
                "## Chunks", "",
                "| order | chunk | status | UAV(s) | start (s) | end (s) | layers |",
                "| --- | --- | --- | --- | --- | --- | --- |"]
        for c in s.get("chunks", []):
            out.append(f"| {c['order']} | {c['chunk']} | {c['status']} | "
                       f"{', '.join(c['uav'])} | {_fmt(c['start'], '', 1, 5)} | "
                       f"{_fmt(c['end'], '', 1, 5)} | {c['layers']} |")
    out += ["", "## Links and messages", "",
            "| UAV | odometry received | odometry lost | odometry rejected | setpoints sent | "
            "markers | solver failures | watchdog trips |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, u in s.get("uavs", {}).items():
        out.append(f"| {name} | {u['odometry_received']} | {u['odometry_lost']} | "
                   f"{u.get('odometry_rejected', 'n/a')} | {u['setpoints_sent']} | "
                   f"{u['markers']} | {u['solver_failures']} | {u['watchdog_trips']} |")
    out.append("")
    return out
