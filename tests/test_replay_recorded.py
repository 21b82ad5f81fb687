"""Replay of a real recorded run (``tests/data/console_run``): seeking shows the right state.

The expected values come from reading the MCAP file directly with the ``mcap`` library (chunk
events, marker spheres), not from the replay model under test.
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from rich.console import Console

from groundstation.errors import LogError
from groundstation.recording.reader import read_log
from groundstation.recording.replay import ReplayModel, open_replay
from groundstation.tui.app import ConsoleApp
from groundstation.tui.feeds import ReplayFeed

LOG = Path(__file__).parent / "data" / "console_run" / "run.mcap"
SIZE = (80, 24)


def screen_text(app: ConsoleApp) -> str:
    width, height = app.size
    console = Console(width=width, height=height, file=io.StringIO(), force_terminal=True,
                      record=True, legacy_windows=False)
    console.print(app.screen._compositor.render_update(full=True))
    return console.export_text()


class LogFacts:
    """What the log file says, read with the mcap library alone."""

    def __init__(self, path: Path) -> None:
        self.starts: list[tuple[float, int, str]] = []  # (t, chunk, uav) of "started"
        self.marker_t: list[float] = []
        epoch = None
        stamped: list[tuple[int, int]] = []  # (log time, spheres) of marker messages
        with path.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _schema, _channel, message in reader.iter_messages(topics=["/chunks/lifecycle"]):
                event = json.loads(message.data)
                if epoch is None:
                    epoch = message.log_time - round(event["t"] * 1e9)
                if event["event"] == "started":
                    self.starts.append((event["t"], event["chunk"], event["uav"]))
            f.seek(0)
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _s, _c, message, scene in reader.iter_decoded_messages(
                    topics=["/deposition/markers"]):
                n = sum(len(e.spheres) for e in scene.entities if e.id.startswith("markers/"))
                stamped.append((message.log_time, n))
        self.epoch = epoch
        for log_time, n in stamped:
            self.marker_t.extend([(log_time - epoch) / 1e9] * n)

    def markers_until(self, t: float) -> int:
        return int(np.count_nonzero(np.array(self.marker_t) <= t + 1e-9))


@pytest.fixture(scope="module")
def facts() -> LogFacts:
    return LogFacts(LOG)


@pytest.fixture(scope="module")
def model() -> ReplayModel:
    return open_replay(LOG)


def test_the_fixed_log_is_a_whole_real_run(model: ReplayModel, facts: LogFacts) -> None:
    assert model.complete and model.loss_note == "log complete"
    assert [(pytest.approx(t), c) for t, c, _ in facts.starts] == model.chunk_starts()
    assert len(model.marker_t) == len(facts.marker_t) > 1000
    assert model.plan_tree is not None and set(model.chunk_meshes) == set(model.chunks)
    assert all(c.status == "done" for c in model.state_at(model.t_end).chunks.values())


async def test_seeking_to_each_chunk_start_shows_that_chunk_printing(
        model: ReplayModel, facts: LogFacts) -> None:
    feed = ReplayFeed(model)
    app = ConsoleApp(feed, initial_tab="plan")
    async with app.run_test(size=SIZE) as pilot:
        for t, chunk, uav in facts.starts:
            await pilot.press("1", "n")
            assert feed.t == pytest.approx(t)
            await pilot.pause(0.1)
            table = app.query_one("#chunk-table")
            assert str(table.get_cell(str(chunk), "status")) == "printing"
            assert str(table.get_cell(str(chunk), "uav")) == uav
            await pilot.press("2")
            await pilot.pause(0.1)
            row = next(line for line in screen_text(app).splitlines()
                       if line.strip().startswith(uav))
            assert f"C{chunk} L" in row and "ARM" in row, row
        await pilot.press("n")  # no chunk after the last one: says so, stays
        assert app.messages[-1] == "no chunk starts after this time"
        assert feed.t == pytest.approx(facts.starts[-1][0])


async def test_deposition_view_counts_the_markers_logged_up_to_the_seek_time(
        model: ReplayModel, facts: LogFacts) -> None:
    first = facts.starts[0][0]
    times = [0.0, first + 3.0, first + 17.5, facts.starts[-1][0] + 11.0, model.t_end]
    feed = ReplayFeed(model)
    app = ConsoleApp(feed, initial_tab="live")
    async with app.run_test(size=SIZE) as pilot:
        counts = []
        for t in times:
            feed.seek(t)
            app.redraw()
            await pilot.pause(0.1)
            expected = facts.markers_until(t)
            counts.append(expected)
            screen = screen_text(app)
            assert f"deposition: {expected} markers" in screen, (t, expected)
            assert re.search(rf"markers {expected}\b", screen.splitlines()[0])  # status line
            state = feed.state()
            assert sum(len(p) for _, p in state.deposits) == expected
            dots = app.query_one("#deposition")
            drawn = any(ch not in " ⠀\n" for ch in str(dots.render()))
            assert drawn == (expected > 0), t
        assert counts[0] == 0 and counts == sorted(counts) and counts[-1] == len(facts.marker_t)


@pytest.mark.parametrize("seed", [1, 2, 3])
async def test_a_killed_writer_log_opens_and_says_what_was_lost(tmp_path: Path,
                                                                seed: int) -> None:
    data = LOG.read_bytes()
    cut = int(np.random.default_rng(seed).uniform(0.2, 0.95) * len(data))
    killed = tmp_path / "run.mcap"
    killed.write_bytes(data[:cut])
    model = open_replay(killed)
    assert not model.complete
    note = model.loss_note
    assert note.startswith("log was not closed (writer killed?)")
    recovered = int(re.search(r"recovered (\d+) messages", note).group(1))
    assert 0 < recovered < len(read_log(LOG).messages)
    assert f"of {cut} bytes at the end unreadable" in note
    assert f"the log stops at vehicle time {model.t_end:.1f} s" in note
    whole = open_replay(LOG)
    assert 0 < model.t_end < whole.t_end
    end = model.state_at(model.t_end)
    assert end.phase == "log ends"
    assert end.markers == len(model.marker_t) <= whole.markers_until(model.t_end + 1.0).stop
    feed = ReplayFeed(model, start=model.t_end)
    app = ConsoleApp(feed, initial_tab="fleet")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.1)
        status = screen_text(app).splitlines()[0]
        assert "log cut short" in status, status


def test_a_log_cut_before_any_message_is_refused_with_a_reason(tmp_path: Path) -> None:
    data = LOG.read_bytes()
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:200])
    with pytest.raises(LogError, match="no messages could be read"):
        open_replay(head)


def test_report_writes_every_figure_from_the_recorded_log(tmp_path: Path,
                                                          model: ReplayModel) -> None:
    from groundstation.cli import main

    out = tmp_path / "report"
    assert main(["report", str(LOG), "--out", str(out)]) == 0
    figures = {"fig4_paths_3d.png", "fig5_axes.png", "fig6_deposition_sequence.png",
               "tracking_error_histograms.png", "battery.png", "nmpc_solve_time.png"}
    assert {p.name for p in out.glob("*.png")} == figures
    for name in figures:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    md = (out / "report.md").read_text()
    assert set(re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)) == figures
    assert f"{len(model.chunks)} of {len(model.chunks)} chunks printed" in md
