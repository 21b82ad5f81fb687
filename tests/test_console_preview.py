"""The console shows the mission before it flies: opened on a mission, it plans, slices and
forecasts on its own (progress in the status line, never a blank screen), then shows the plan
tree, the chunks, the expected schedule, the fleet and the preflight checklist, all before
Start. Real planner and slicer, no emulator (nothing flies)."""

from __future__ import annotations

import asyncio
import re
from pathlib import Path

from screen import screen_text

from groundstation.commands.console import build_feed
from groundstation.mission import load_mission
from groundstation.tui.app import ConsoleApp

MISSION = Path(__file__).parent / "data" / "console_mission.toml"


def screen_lines(app: ConsoleApp) -> list[str]:
    return screen_text(app).splitlines()


async def test_console_shows_plan_schedule_fleet_and_preflight_before_start(tmp_path) -> None:
    mission = load_mission(MISSION)
    feed = build_feed(mission, tmp_path / "runs")
    app = ConsoleApp(feed, initial_tab="plan")
    statuses: list[str] = []
    async with app.run_test(size=(120, 36)) as pilot:
        loop = asyncio.get_running_loop()
        end = loop.time() + 240
        while loop.time() < end and not feed.state().phase.startswith("ready"):
            app.redraw()
            await pilot.pause(0.1)
            statuses.append(next(line for line in screen_lines(app) if "LIVE" in line))
            assert not feed.state().error, feed.state().error
        assert feed.state().phase.startswith("ready"), (feed.state().phase, app.messages)
        assert not feed.running and feed.session is None  # nothing has flown
        app.redraw()
        await pilot.pause(0.2)
        plan = "\n".join(screen_lines(app))
        await pilot.press("2")
        await pilot.pause(0.2)
        fleet = "\n".join(screen_lines(app))

    # progress was on the status line while the mission was prepared
    assert any("planning" in s or "slicing" in s for s in statuses), statuses[:5]
    assert "ready: s flies the mission" in plan
    # the plan tree and the chunk table: every chunk of the plan is on the screen
    chunks = sorted(feed.state().chunks)
    assert len(chunks) >= 2
    for cid in chunks:
        assert f"C{cid}" in plan
    assert f"chunks 0/{len(chunks)}" in plan
    assert "pending" in plan
    # the expected schedule: its figures and each UAV's chunks
    assert re.search(r"expected makespan \d+ s \(sequential\)", plan), plan
    assert re.search(r"uav\d: C\d+ \d+-\d+ s", plan), plan
    # the fleet as the mission declares it, not connected yet, and the checks to come
    for name in ("uav1", "uav2"):
        assert re.search(rf"{name}\s+not connected", fleet), fleet
        assert re.search(rf"{name}: · odometry  · battery  · on its base  · level", fleet), fleet
    assert "Preflight checklist" in fleet
