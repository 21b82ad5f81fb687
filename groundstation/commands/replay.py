"""``groundstation replay RUN.mcap``: the operator console fed from a recorded log."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import UserError
from ..recording.replay import open_replay

NAME = "replay"
HELP = "replay a recorded run in the console (play, pause, 0.25x-20x, seek by time or chunk)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="the run's MCAP log (run.mcap)")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed, 0.25 to 20")
    parser.add_argument("--start", type=float, help="vehicle time to start at (s)")
    parser.add_argument("--paused", action="store_true", help="start paused")


def run(args: argparse.Namespace) -> int:
    if not 0.25 <= args.speed <= 20:
        raise UserError("--speed must be between 0.25 and 20")
    model = open_replay(args.log)
    from ..tui.app import ConsoleApp
    from ..tui.feeds import ReplayFeed

    feed = ReplayFeed(model, start=args.start, speed=args.speed)
    feed.playing = not args.paused
    app = ConsoleApp(feed)
    if not model.complete:
        app.call_later(app.tell, model.loss_note, "warning")
    app.run()
    return 0
