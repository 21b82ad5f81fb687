"""SVG snapshots of the console's main views on a fixed replayed log, at 80 x 24.

A view that changes fails here with the new picture written next to the test's temp folder;
look at it (``rsvg-convert x.svg -o x.png``) and, if it is right, refresh the stored pictures
with ``UPDATE_SNAPSHOTS=1 pytest tests/test_tui_snapshots.py``.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from test_replay_support import write_fixture_log

from groundstation.recording.replay import open_replay
from groundstation.tui.app import ConsoleApp
from groundstation.tui.feeds import ReplayFeed

SNAPSHOTS = Path(__file__).parent / "snapshots"
SEEK_T = 83.0  # uav2 resumes chunk 2 (layer 3) after uav1 was sent home for its battery


@pytest.fixture(scope="module")
def replay_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("snap") / "run.mcap"
    write_fixture_log(path)
    return path


async def take(replay_log: Path, tab: str, tmp_path: Path) -> str:
    app = ConsoleApp(ReplayFeed(open_replay(replay_log), start=SEEK_T), initial_tab=tab)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause(0.2)
        app.redraw()
        await pilot.pause(0.1)
        app.save_screenshot(f"{tab}.svg", str(tmp_path))
    return (tmp_path / f"{tab}.svg").read_text()


@pytest.mark.parametrize("tab", ["plan", "fleet", "live", "events"])
async def test_view_snapshot(tab: str, replay_log: Path, tmp_path: Path) -> None:
    svg = await take(replay_log, tab, tmp_path)
    stored = SNAPSHOTS / f"console_{tab}.svg"
    if os.environ.get("UPDATE_SNAPSHOTS") == "1" or not stored.exists():
        stored.write_text(svg)
        if os.environ.get("UPDATE_SNAPSHOTS") != "1":
            pytest.fail(f"no stored snapshot yet: wrote {stored}; check it and commit it")
    assert svg == stored.read_text(), (
        f"the {tab} view changed: new picture in {tmp_path / (tab + '.svg')}")
