"""SVG snapshots of the console's main views on a fixed recorded log (``groundstation replay``).

The log is a real emulated run kept in ``tests/data/console_run/`` (see the README there). Each
view is drawn at a fixed vehicle time, so nothing in the picture depends on the wall clock. A
view that changes fails here and its new picture is left in the test's temp folder; look at it
(``rsvg-convert new.svg -o new.png``) and, if it is right, refresh the stored pictures with
``UPDATE_SNAPSHOTS=1 pytest tests/test_tui_snapshots.py``.
"""

from __future__ import annotations

import difflib
import os
import re
from pathlib import Path

import pytest

from groundstation.recording.replay import ReplayModel, open_replay
from groundstation.tui.app import ConsoleApp
from groundstation.tui.feeds import ReplayFeed

SNAPSHOTS = Path(__file__).parent / "snapshots"
LOG = Path(__file__).parent / "data" / "console_run" / "run.mcap"
# (view, terminal size, seek): seek is seconds after the first chunk start, or "end"
CASES = [
    ("plan", (80, 24), 12.0),
    ("fleet", (80, 24), 12.0),
    ("live", (80, 24), 12.0),
    ("events", (80, 24), "end"),
    ("plan", (120, 40), 40.0),
    ("live", (120, 40), 40.0),
]


@pytest.fixture(scope="module")
def model() -> ReplayModel:
    return open_replay(LOG)


def seek_time(model: ReplayModel, seek: float | str) -> float:
    return model.t_end if seek == "end" else model.chunk_starts()[0][0] + float(seek)


async def take(model: ReplayModel, tab: str, size: tuple[int, int], t: float,
               tmp_path: Path) -> str:
    app = ConsoleApp(ReplayFeed(model, start=t), initial_tab=tab)
    async with app.run_test(size=size) as pilot:
        await pilot.pause(0.2)
        app.redraw()
        await pilot.pause(0.1)
        return app.export_screenshot(title="aerial-print console")


def svg_lines(svg: str) -> list[str]:
    """The text rows of a Textual SVG, for a readable diff in the failure message."""
    rows = re.findall(r'<text class="[^"]*" x="[^"]*" y="([^"]*)"[^>]*>([^<]*)</text>', svg)
    by_y: dict[float, str] = {}
    for y, text in rows:
        by_y[float(y)] = by_y.get(float(y), "") + text.replace("&#160;", " ")
    return [by_y[y] for y in sorted(by_y)]


def updating() -> bool:
    return os.environ.get("UPDATE_SNAPSHOTS") == "1"


@pytest.mark.parametrize(("tab", "size", "seek"), CASES,
                         ids=[f"{c[0]}-{c[1][0]}x{c[1][1]}" for c in CASES])
async def test_view_snapshot(tab: str, size: tuple[int, int], seek: float | str,
                             model: ReplayModel, tmp_path: Path) -> None:
    svg = await take(model, tab, size, seek_time(model, seek), tmp_path)
    name = f"console_{tab}.svg" if size == (80, 24) else f"console_{tab}_{size[0]}x{size[1]}.svg"
    stored = SNAPSHOTS / name
    if updating():
        stored.write_text(svg)
        return
    if not stored.exists():
        (tmp_path / name).write_text(svg)
        pytest.fail(f"no stored snapshot {stored}: the new one is {tmp_path / name}; look at it "
                    "and store it with UPDATE_SNAPSHOTS=1")
    expected = stored.read_text()
    if svg != expected:
        (tmp_path / name).write_text(svg)
        diff = "\n".join(difflib.unified_diff(svg_lines(expected), svg_lines(svg), "stored",
                                              "now", lineterm="", n=0))
        pytest.fail(f"the {tab} view at {size[0]}x{size[1]} changed; new picture "
                    f"{tmp_path / name}\n{diff or '(same text, other colours or layout)'}")


def test_snapshots_are_not_blank() -> None:
    """A stored picture that lost its content would compare equal forever: check what it says."""
    for name, wanted in (("console_plan.svg", ["Π0", "C0", "C1"]),
                         ("console_fleet.svg", ["uav1", "uav2", "OFFBOARD", "Preflight"]),
                         ("console_live.svg", ["reference", "measured", "markers"]),
                         ("console_events.svg", ["preflight", "chunk 0", "chunk 1"])):
        text = "\n".join(svg_lines((SNAPSHOTS / name).read_text()))
        for word in wanted:
            assert word in text, (name, word)
