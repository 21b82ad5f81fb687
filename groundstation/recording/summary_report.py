"""``report.md`` of a run, written from its summary: what happened, how well, what went wrong."""

from __future__ import annotations

from pathlib import Path


def _fmt(x: object, unit: str = "", scale: float = 1.0, digits: int = 3) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float | int):
        return f"{x * scale:.{digits}g}{unit}"
    return str(x)


def render_report(summary: dict) -> str:
    """Markdown for one run."""
    s = summary
    out = [f"# Run report: {s['mission']}", ""]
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
    out += ["", "## Tracking while printing (absolute error per axis)", "",
            "| what | axis | mean | p95 | max |", "| --- | --- | --- | --- | --- |"]
    for what, key in (("UAV body", "uav"), ("extruder tip", "extruder_tip")):
        for axis, e in s.get("tracking", {}).get(key, {}).items():
            out.append(f"| {what} | {axis} | {_fmt(e['mean'], ' cm', 100)} | "
                       f"{_fmt(e['p95'], ' cm', 100)} | {_fmt(e['max'], ' cm', 100)} |")
    out += ["", "The paper reports extruder deviations of 5 to 6 cm per axis.", "",
            "## Chunks", "", "| order | chunk | status | UAV(s) | start (s) | end (s) | layers |",
            "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in s.get("chunks", []):
        out.append(f"| {c['order']} | {c['chunk']} | {c['status']} | {', '.join(c['uav'])} | "
                   f"{_fmt(c['start'], '', 1, 5)} | {_fmt(c['end'], '', 1, 5)} | "
                   f"{c['layers']} |")
    out += ["", "## Links and messages", "",
            "| UAV | odometry received | odometry lost | odometry rejected | setpoints sent | "
            "markers | solver failures | watchdog trips |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, u in s.get("uavs", {}).items():
        out.append(f"| {name} | {u['odometry_received']} | {u['odometry_lost']} | "
                   f"{u.get('odometry_rejected', 'n/a')} | {u['setpoints_sent']} | "
                   f"{u['markers']} | {u['solver_failures']} | {u['watchdog_trips']} |")
    return "\n".join(out) + "\n"


def write_report(summary: dict, run_dir: Path) -> Path:
    path = Path(run_dir) / "report.md"
    path.write_text(render_report(summary))
    return path
