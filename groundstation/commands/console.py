"""``groundstation console [MISSION]``: the operator console flying a mission live."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from ..mission import Mission, load_mission
from ..recording.live import live_args, open_live

if TYPE_CHECKING:
    from ..recording.live import LiveView
    from ..tui.feeds import LiveFeed

NAME = "console"
HELP = "operator console: plan, start, watch and command a print (Textual)"
DEFAULT_MISSION = Path(__file__).resolve().parents[2] / "missions" / "quick_demo.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", nargs="?", type=Path,
                        help="mission TOML file (default: the bundled quick_demo mission)")
    parser.add_argument("--out", type=Path, help="run folders go here (default: run.out_dir)")
    parser.add_argument("--start", action="store_true", help="start the run at once")
    live_args(parser)


def build_feed(mission: Mission, out_root: Path, live: LiveView | None = None) -> LiveFeed:
    """The console's live feed: it plans ahead on open (plan, slices, expected schedule), shows
    the mission's fleet before it connects, and flies a :class:`RunSession` on Start."""
    from ..session import RunSession
    from ..tui.feeds import LiveFeed
    from ..tui.preview import preview

    fleet = [(u.name, u.base, u.address) for u in mission.fleet.uavs]
    return LiveFeed(mission.name,
                    session_factory=lambda on_phase: RunSession(mission, out_root, on_phase,
                                                                live=live),
                    plan_factory=lambda on_phase: preview(mission, out_root, on_phase),
                    fleet=fleet)


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission or DEFAULT_MISSION)
    from ..tui.app import ConsoleApp

    notes: list[str] = []
    live = open_live(args, notes.append)
    feed = build_feed(mission, Path(args.out or mission.run.out_dir), live)
    app = ConsoleApp(feed, initial_tab="plan")
    for note in notes:
        app.call_later(app.tell, note)
    if args.start:
        app.call_later(app.action_start)
    try:
        app.run()
    finally:
        if live is not None:
            live.stop()
    return 0
