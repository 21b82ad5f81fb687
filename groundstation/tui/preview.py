"""What the console shows before the first take-off: the plan, the slices and the expected
schedule of the mission, prepared on a worker thread while the screen reports the progress.

The same ``prepare`` as a run (cached plans reused), so Start flies exactly what was shown.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..fleet.scheduling.forecast import (
    Schedule,
    chunks_from_slices,
    fleet_from_mission,
    settings_from_mission,
    simulate,
)
from ..mission import Mission
from ..planning import SearchProgress
from ..planning.plan_file import Plan
from ..session import Prepared, prepare

Phase = Callable[[str], None]


@dataclass
class Preview:
    """The prepared mission and its forecast, as the console's views read them."""

    prepared: Prepared
    schedule_lines: list[str] = field(default_factory=list)

    @property
    def plan(self) -> Plan:
        return self.prepared.plan


def preview(mission: Mission, out_root: Path, on_phase: Phase) -> Preview:
    """Plan (or reuse), slice and simulate the print; ``on_phase`` hears every step."""

    def searching(p: SearchProgress) -> None:
        if not p.done:
            on_phase(f"planning: cut {p.iteration}/{p.max_iterations}, best {p.best_chunks} "
                     f"chunks")

    prepared = prepare(mission, Path(out_root), on_phase, search_progress=searching)
    on_phase("forecasting the schedule")
    schedule = simulate(chunks_from_slices(prepared.plan, prepared.slices),
                        fleet_from_mission(mission), settings_from_mission(mission))
    return Preview(prepared, schedule_lines(schedule))


def schedule_lines(schedule: Schedule) -> list[str]:
    """One line of figures, then each UAV's chunks in the order it prints them."""
    f = schedule.figures()
    lines = [f"expected makespan {f['makespan_s']:.0f} s ({schedule.policy}), "
             f"{f['sorties']} sorties, {f['services']} services, utilisation "
             f"{f['utilisation']:.0%}"]
    per_uav: dict[str, list[str]] = {}
    for r in schedule.table():
        per_uav.setdefault(str(r["uav"]), []).append(
            f"C{r['chunk']} {r['start_s']:.0f}-{r['end_s']:.0f} s")
    lines += [f"{uav}: " + ", ".join(items) for uav, items in sorted(per_uav.items())]
    return lines
