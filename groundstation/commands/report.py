"""``groundstation report RUN.mcap --out DIR``: the paper's figures and a report.md from a log."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..recording.replay import open_replay
from ..reporting import ReportError, write_run_report

NAME = "report"
HELP = "draw the figures of a recorded run (3D paths, per-axis tracking, deposition...)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="the run's MCAP log (run.mcap)")
    parser.add_argument("--out", type=Path, help="output folder (default: <log folder>/report)")
    parser.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"),
                        help="vehicle-time window of the per-axis figure (s); default: 90 s "
                             "from the first chunk start")
    parser.add_argument("--uav", help="UAV of the per-axis figure (default: the busiest)")
    parser.add_argument("--group-size", type=int, default=3,
                        help="chunks per panel of the 3D path figure (default 3)")


def run(args: argparse.Namespace) -> int:
    if args.group_size < 1:
        raise ReportError("--group-size must be at least 1")
    model = open_replay(args.log)
    out = args.out or args.log.parent / "report"
    window = tuple(args.window) if args.window else None
    result = write_run_report(model, out, window=window, uav=args.uav,
                              group_size=args.group_size)
    if not model.complete:
        print(f"note: {model.loss_note}")
    print(f"wrote {result.markdown} and {len(result.figures)} figures in {result.out_dir}")
    return 0
