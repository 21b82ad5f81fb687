"""``groundstation mission-doc``: print the mission format reference generated from the schema."""

from __future__ import annotations

import argparse

from ..mission.docs import render

NAME = "mission-doc"
HELP = "print the mission file format reference (Markdown)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser


def run(args: argparse.Namespace) -> int:
    del args
    print(render(), end="")
    return 0
