"""``groundstation gcode FILE``: read any slicer's G-code and summarise what it would print."""

from __future__ import annotations

import argparse
import json

from ..slicing.gcode_interpreter import read_gcode_file
from ..slicing.gcode_summary import summarise_toolpath

NAME = "gcode"
HELP = "summarise a G-code file: layers, extruded and travel length, bounds, volume, warnings"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="G-code file")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--filament-diameter", type=float, metavar="MM",
                        help="filament diameter in mm for the volume (default: from the file's "
                             "filament_diameter comment, else 1.75)")
    parser.add_argument("--chord-tolerance", type=float, default=0.002, metavar="M",
                        help="max error of linearised arcs (m), default 0.002")


def run(args: argparse.Namespace) -> int:
    toolpath = read_gcode_file(args.file, filament_diameter_mm=args.filament_diameter,
                               chord_tolerance=args.chord_tolerance)
    summary = summarise_toolpath(toolpath)
    if args.json:
        print(json.dumps(summary.to_dict(), indent=2))
    else:
        print(summary.text())
    return 0
