"""``groundstation plan MISSION``: decompose the mission's mesh into chunks and a print order."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from ..fleet.scheduling.forecast_output import forecast_schedule, optimised_text, schedule_text
from ..fleet.scheduling.plan_record_store import STORE_FILE
from ..mission import load_mission
from ..planning import SearchProgress, plan_mission, write_plan_outputs
from ..session import planned_dir

NAME = "plan"
HELP = "cut the mission's mesh into printable chunks (beam search) and write the plan"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", help="mission TOML file")
    parser.add_argument("--mesh", type=Path, help="plan this mesh instead of the mission's")
    parser.add_argument("--units", choices=["m", "cm", "mm"],
                        help="unit of the mesh file (default: the mission's [mesh].units)")
    parser.add_argument("--out", type=Path, help="output folder (default: out/<mission name>)")
    parser.add_argument("--seed", type=_seed, help="random seed of the normal sampling")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--no-schedule", action="store_true",
                        help="skip the expected schedule (schedule.csv, schedule.png)")


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError("must be >= 0")
    return value


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    out_dir = args.out or planned_dir(mission)
    console = Console(stderr=True)
    with Progress(TextColumn("[bold]search[/]"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("cuts  {task.fields[info]}"), TimeElapsedColumn(),
                  console=console, disable=args.quiet, transient=True) as bar:
        task = bar.add_task("search", total=mission.search.max_cuts or None, info="")

        def on_progress(p: SearchProgress) -> None:
            info = (f"best h {p.best_h:.1f}, {p.best_chunks} chunks, "
                    f"{p.candidates_evaluated} candidates")
            bar.update(task, total=p.max_iterations,  # the cut limit may be derived (auto)
                       completed=p.max_iterations if p.done else p.iteration, info=info)

        result = plan_mission(mission, mesh_path=args.mesh, seed=args.seed,
                              progress=on_progress, units=args.units)
    plan = write_plan_outputs(result, out_dir)
    print(result.summary())
    print(f"  wrote {out_dir / 'plan.json'}, {len(result.plan.chunks)} chunk STLs, "
          f"chunks.png, bsp_tree.png")
    if not args.no_schedule:
        # the plan of record beside the plan: a run of this plan flies it (session.prepare)
        store = out_dir / STORE_FILE
        schedule = forecast_schedule(plan, mission, out_dir, store)
        if schedule.optimised is not None:
            print(optimised_text(schedule.optimised))
        if schedule.note is not None:
            print(f"  note: {schedule.note}")
        print(schedule_text(schedule))
        if schedule.record_source is not None:
            print(f"  {schedule.record_source}")
        print(f"  wrote {out_dir / 'schedule.csv'}, schedule.png"
              + (", optimised.csv, optimised.png" if schedule.optimised is not None else ""))
    return 0
