"""``groundstation console [MISSION]``: the operator console flying a mission live."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..mission import load_mission

NAME = "console"
HELP = "operator console: plan, start, watch and command a print (Textual)"
DEFAULT_MISSION = Path(__file__).resolve().parents[2] / "missions" / "quick_demo.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", nargs="?", type=Path,
                        help="mission TOML file (default: the bundled quick_demo mission)")
    parser.add_argument("--out", type=Path, help="run folders go here (default: run.out_dir)")
    parser.add_argument("--start", action="store_true", help="start the run at once")


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission or DEFAULT_MISSION)
    from ..session import RunSession, prepare
    from ..tui.app import ConsoleApp
    from ..tui.feeds import LiveFeed

    out_root = args.out or mission.run.out_dir
    feed = LiveFeed(mission.name,
                    session_factory=lambda on_phase: RunSession(mission, out_root, on_phase),
                    plan_factory=lambda: prepare(mission, Path(out_root)))
    app = ConsoleApp(feed, initial_tab="plan")
    if args.start:
        app.call_later(app.action_start)
    app.run()
    return 0
