"""Snapshots of the console's main views on a fixed recorded log (``groundstation replay``),
compared by pytest-textual-snapshot (Textual's own snapshot plugin, so no private Textual API).

The log is a real emulated run kept in ``tests/data/console_run/`` (see the README there). Each
view is drawn at a fixed vehicle time, so nothing in the picture depends on the wall clock. A
view that changes fails with an HTML report (``snapshot_report.html``) showing the stored and
the new picture side by side; if the new one is right, store it with
``.venv/bin/pytest tests/test_tui_snapshots.py --snapshot-update`` and commit
``tests/__snapshots__/``.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from groundstation.recording.replay import ReplayModel, open_replay
from groundstation.tui.app import ConsoleApp
from groundstation.tui.feeds import ReplayFeed

STORED = Path(__file__).parent / "__snapshots__" / "test_tui_snapshots"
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
IDS = [f"{c[0]}-{c[1][0]}x{c[1][1]}" for c in CASES]


@pytest.fixture(scope="module")
def model() -> ReplayModel:
    return open_replay(LOG)


def seek_time(model: ReplayModel, seek: float | str) -> float:
    return model.t_end if seek == "end" else model.chunk_starts()[0][0] + float(seek)


async def settle(pilot) -> None:  # noqa: ANN001
    """Let the views mount and draw the seeked time once more, as the redraw timer would."""
    await pilot.pause(0.2)
    pilot.app.redraw()
    await pilot.pause(0.1)


@pytest.mark.parametrize(("tab", "size", "seek"), CASES, ids=IDS)
def test_view_snapshot(tab: str, size: tuple[int, int], seek: float | str,
                       model: ReplayModel, snap_compare) -> None:
    app = ConsoleApp(ReplayFeed(model, start=seek_time(model, seek)), initial_tab=tab)
    assert snap_compare(app, terminal_size=size, run_before=settle)


def svg_text(svg: str) -> str:
    rows = re.findall(r'<text class="[^"]*" x="[^"]*" y="([^"]*)"[^>]*>([^<]*)</text>', svg)
    by_y: dict[float, str] = {}
    for y, text in rows:
        by_y[float(y)] = by_y.get(float(y), "") + text.replace("&#160;", " ")
    return "\n".join(by_y[y] for y in sorted(by_y))


def test_snapshots_are_not_blank() -> None:
    """A stored picture that lost its content would compare equal forever: check what it says."""
    for case, wanted in (("plan-80x24", ["Π0", "C0", "C1"]),
                         ("fleet-80x24", ["uav1", "uav2", "OFFBOARD", "Preflight"]),
                         ("live-80x24", ["reference", "measured", "markers"]),
                         ("events-80x24", ["preflight", "chunk 0", "chunk 1"])):
        path = STORED / f"test_view_snapshot[{case}].svg"
        text = svg_text(path.read_text())
        for word in wanted:
            assert word in text, (case, word)
