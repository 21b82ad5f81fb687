"""``groundstation slice MISSION``: slice every chunk of a plan into G-code and timed UAV paths."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..mission import load_mission
from ..planning import plan_mission, read_plan, write_plan_outputs
from ..slicing.plan_slicing import slice_plan, write_slices

NAME = "slice"
HELP = "slice every chunk of a plan into G-code and timed UAV paths (plans first if needed)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", help="mission TOML file")
    parser.add_argument("--out", type=Path,
                        help="output folder (default: out/<mission name>/slices)")
    parser.add_argument("--plan", type=Path,
                        help="use the plan in this folder instead of planning again")
    parser.add_argument("--backend", choices=["builtin", "cura", "prusa"],
                        help="slicer (default: the mission's slicer.backend)")
    parser.add_argument("--no-pictures", action="store_true",
                        help="skip the tool-path pictures (faster)")


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    out_dir = args.out or Path("out") / mission.name / "slices"
    if args.plan is not None:
        plan = read_plan(args.plan)
        print(f"plan {args.plan}: {len(plan.chunks)} chunks")
    else:
        plan_dir = out_dir.parent / "plan" if args.out is None else out_dir / "plan"
        result = plan_mission(mission)
        plan = write_plan_outputs(result, plan_dir)
        print(result.summary())
        print(f"  wrote the plan to {plan_dir}")
    slices = slice_plan(plan, mission, backend=args.backend)
    summary = write_slices(slices, out_dir, pictures=not args.no_pictures)
    print(slices.table())
    for s in slices.slices:
        for warning in s.toolpath.warnings:
            print(f"  chunk {s.chunk_id}: warning: {warning}")
    pictures = "" if args.no_pictures else " and pictures"
    print(f"wrote G-code, UAV paths (.npz, .csv){pictures} per chunk to {out_dir}; "
          f"summary {summary}")
    return 0
