"""The expected schedule for people: a table (console and ``schedule.csv``) and a Gantt chart.

``groundstation plan`` calls :func:`forecast_schedule` after writing the plan, so the operator
sees who is expected to print what, and when, before anything flies. With ``run.schedule =
"optimised"`` the optimised schedule (CP-SAT, with its proven lower bound) is solved first,
written as ``optimised.csv`` and ``optimised.png``, and the forecast flies it as the plan of
record, as the runner will.
"""

from __future__ import annotations

import csv
from pathlib import Path

from ...errors import FleetError
from .forecast import (
    Schedule,
    chunks_from_slices,
    fleet_from_mission,
    settings_from_mission,
    simulate,
)

SCHEDULE_CSV = "schedule.csv"
SCHEDULE_PNG = "schedule.png"
OPTIMISED_CSV = "optimised.csv"
OPTIMISED_PNG = "optimised.png"


def schedule_text(schedule: Schedule) -> str:
    """Aligned table: chunk, UAV, start, end, layers; then the figures."""
    lines = [f"{'chunk':>5}  {'uav':>8}  {'start s':>8}  {'end s':>8}  layers"]
    for r in schedule.table():
        lines.append(f"{r['chunk']:>5}  {r['uav']:>8}  {r['start_s']:>8.1f}  {r['end_s']:>8.1f}"
                     f"  {r['start_layer']}-{r['end_layer'] - 1} ({r['layers']})")
    f = schedule.figures()
    lines.append(f"expected makespan {f['makespan_s']:.0f} s ({schedule.policy}), "
                 f"{f['sorties']} sorties, {f['services']} services, utilisation "
                 f"{f['utilisation']:.0%}, deconfliction waits {f['wait_s']:.0f} s"
                 + (f", {f['step_asides']} step-asides" if f["step_asides"] else ""))
    return "\n".join(lines)


def optimised_text(result: object) -> str:
    """The optimised schedule's figures in one line (the table is the forecast's format)."""
    f = result.figures()
    return (f"optimised schedule ({f['status']}): makespan {f['makespan_s']:.0f} s, proven "
            f"lower bound {f['lower_bound_s']:.0f} s (gap {100 * f['gap']:.1f} %), "
            f"{f['sorties']} chunks, {f['landings']} landings, solved in {f['solve_s']:.1f} s")


def write_schedule_csv(schedule: Schedule, path: Path) -> Path:
    rows = schedule.table()
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path


def plot_gantt(schedule: Schedule, path: Path, title: str = "expected schedule") -> Path:
    """One row per UAV: print sorties (labelled with the chunk), services, transits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = schedule.uavs
    fig, ax = plt.subplots(figsize=(11, 0.7 * len(names) + 1.6))
    cmap = plt.get_cmap("tab20")
    for s in schedule.sorties:
        y = names.index(s.uav)
        ax.barh(y, s.start - s.takeoff, left=s.takeoff, color="0.85", height=0.5)
        if s.home > s.end:
            ax.barh(y, s.home - s.end, left=s.end, color="0.85", height=0.5)
        ax.barh(y, s.end - s.start, left=s.start, color=cmap(s.chunk_id % 20), height=0.7,
                edgecolor="black", linewidth=0.5)
        ax.text((s.start + s.end) / 2, y, str(s.chunk_id), ha="center", va="center", fontsize=8)
    for name, a, b in schedule.services:
        ax.barh(names.index(name), b - a, left=a, color="white", edgecolor="tab:red",
                hatch="//", height=0.5)
    ax.set_yticks(range(len(names)), names)
    ax.invert_yaxis()
    ax.set_xlabel("time (s)")
    ax.set_title(f"{title} ({schedule.policy}): makespan {schedule.makespan:.0f} s; "
                 "grey transit, hatched service")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def forecast_schedule(plan: object, mission: object, out_dir: Path | str,
                      store: Path | None = None) -> Schedule:
    """Slice the plan, simulate the print, write ``schedule.csv`` and ``schedule.png`` (and the
    optimised schedule's ``optimised.csv`` and ``optimised.png`` when the mission asks for it:
    then ``schedule.optimised`` holds it and the simulation follows it, unless
    ``run.schedule = "best"`` found the reactive policy's forecast shorter). ``store``: the
    plan record store the runs of this plan read (:mod:`.plan_record_store`), or None."""
    from ...slicing import slice_plan
    from .optimised_plan import geometry_schedule
    from .plan_record_store import stored_plan_of_record

    out = Path(out_dir)
    slices = slice_plan(plan, mission)
    chunks = chunks_from_slices(plan, slices)
    choice = stored_plan_of_record(mission, chunks, store)
    record, result = choice.record, choice.optimised
    settings = settings_from_mission(mission)
    fleet = fleet_from_mission(mission)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if result is not None:  # first: the model's schedule stands even if the forecast fails
            model = geometry_schedule(result, chunks, fleet, settings)
            write_schedule_csv(model, out / OPTIMISED_CSV)
            plot_gantt(model, out / OPTIMISED_PNG, f"optimised schedule, bound "
                       f"{result.lower_bound:.0f} s")
        try:
            schedule = choice.forecast or simulate(chunks, fleet, settings, plan=record,
                                                   plan_lands=choice.lands)
            if choice.note is not None:
                schedule.note = choice.note
        except FleetError as exc:
            if record is None:
                raise
            # the plan of record can walk the forecast's live rule into a deadlock
            # (docs/fleet.md); the operator still gets the model's schedule and, if it flies,
            # the reactive forecast, and is told
            try:
                schedule = simulate(chunks, fleet, settings)
            except FleetError as again:
                raise FleetError(f"no expected schedule: the forecast following the optimised "
                                 f"schedule failed ({exc.message}), the reactive one too "
                                 f"({again.message}); {OPTIMISED_CSV} and {OPTIMISED_PNG} "
                                 "hold the model's schedule") from again
            schedule.note = (f"the forecast following the optimised schedule failed "
                             f"({exc.message}); schedule.csv is the reactive forecast")
        schedule.optimised = result
        schedule.record_source = choice.source
        write_schedule_csv(schedule, out / SCHEDULE_CSV)
        plot_gantt(schedule, out / SCHEDULE_PNG)
    except OSError as exc:
        raise FleetError(f"cannot write the schedule into {out}: {exc}") from exc
    return schedule
