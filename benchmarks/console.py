"""Console and replay speed: open a log, state at a time, one redraw of each view, report.

Writes the tests' scripted two-UAV log (tests/test_replay_support.py), then prints one JSON line:
open_ms (read + index the log), state_at_ms (median), redraw_ms per view (median time of the
app's redraw call at 80 x 24, before Textual paints), report_s (every figure and report.md).
"""

from __future__ import annotations

import asyncio
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_replay_support import write_fixture_log  # noqa: E402

from groundstation.recording.replay import open_replay  # noqa: E402
from groundstation.reporting import write_run_report  # noqa: E402
from groundstation.tui.app import ConsoleApp  # noqa: E402
from groundstation.tui.feeds import ReplayFeed  # noqa: E402


async def redraw_times(log: Path, repeats: int = 20) -> dict[str, float]:
    out = {}
    model = open_replay(log)
    for tab in ("plan", "fleet", "live", "events"):
        feed = ReplayFeed(model, start=10.0)
        app = ConsoleApp(feed, initial_tab=tab)
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.pause(0.2)
            times = []
            for k in range(repeats):
                feed.seek(10.0 + 4.0 * k)  # a new moment each frame, so everything redraws
                t0 = time.perf_counter()
                app.redraw()
                times.append(time.perf_counter() - t0)
            out[tab] = round(1e3 * statistics.median(times), 2)
    return out


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "run.mcap"
        write_fixture_log(log)
        t0 = time.perf_counter()
        model = open_replay(log)
        open_ms = 1e3 * (time.perf_counter() - t0)
        samples = []
        for k in range(200):
            t0 = time.perf_counter()
            model.state_at(model.t_end * k / 200)
            samples.append(time.perf_counter() - t0)
        redraw = asyncio.run(redraw_times(log))
        t0 = time.perf_counter()
        write_run_report(model, Path(d) / "report")
        report_s = time.perf_counter() - t0
    print(json.dumps({"benchmark": "console",
                      "odometry_samples": sum(len(u.state_t) for u in model.uavs.values()),
                      "open_ms": round(open_ms, 1),
                      "state_at_ms": round(1e3 * statistics.median(samples), 3),
                      "redraw_ms": redraw, "report_s": round(report_s, 2)}))


if __name__ == "__main__":
    main()
