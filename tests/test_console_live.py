"""The console flying a real short mission: pilot tests against the emulator subprocess.

One emulated run of ``tests/data/console_mission.toml`` (the real RunSession: planner, slicer,
``sitl_emulator`` as a separate process, MAVSDK links, NMPC, MCAP log) is driven from the
console exactly as an operator would with ``groundstation console``: start, pause and resume
a UAV, return one to base, an emergency stop cancelled, then confirmed. What the console showed
at each step is kept (screen text, RunState copies) and checked by the tests below, so one run
serves them all (about 40 s of wall time).
"""

from __future__ import annotations

import asyncio
import copy
import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from groundstation.mission import load_mission
from groundstation.recording.replay import open_replay
from groundstation.run_state import RunState
from groundstation.session import RunSession
from groundstation.tui.app import ConsoleApp
from groundstation.tui.feeds import LiveFeed
from groundstation.tui.screens import ConfirmStopScreen

pytestmark = pytest.mark.slow

MISSION = Path(__file__).parent / "data" / "console_mission.toml"
SIZE = (80, 24)
NAMES = ("uav1", "uav2")


def screen_text(app: ConsoleApp) -> str:
    """What the terminal shows now, as plain text (the same render as an SVG screenshot)."""
    width, height = app.size
    console = Console(width=width, height=height, file=io.StringIO(), force_terminal=True,
                      record=True, legacy_windows=False)
    console.print(app.screen._compositor.render_update(
        full=True, screen_stack=app._background_screens))
    return console.export_text()


@dataclass
class Seen:
    """What the console showed (and the runner held) at each step of the scripted operator."""

    screens: dict[str, str] = field(default_factory=dict)
    states: dict[str, RunState] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    running_after_cancel: bool = False
    summary: dict | None = None
    run_dir: Path | None = None


async def until(pilot, condition, what: str, timeout: float = 60.0) -> None:  # noqa: ANN001
    """Poll ``condition`` while the console runs; fail saying what never happened and what
    the event log said meanwhile."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while loop.time() < end:
        if condition():
            return
        await pilot.pause(0.05)
    events = "\n".join(f"{t:7.1f} {level:7} {text}" for t, level, text
                       in pilot.app.feed.events()[-25:])
    raise AssertionError(f"never happened within {timeout:g} s: {what}; the console said "
                         f"{pilot.app.messages[-3:]}; last events:\n{events}")


def event_texts(feed: LiveFeed) -> list[str]:
    return [text for _t, _level, text in feed.events()]


async def frame(pilot, app: ConsoleApp) -> str:  # noqa: ANN001
    app.redraw()
    await pilot.pause(0.05)
    return screen_text(app)


async def operate(app: ConsoleApp, feed: LiveFeed, seen: Seen) -> None:
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("s")
        await until(pilot, lambda: all(len(feed.preflight().get(n, ())) == 4 for n in NAMES),
                    "every preflight check listed", 120)
        seen.screens["preflight"] = await frame(pilot, app)
        await until(pilot, lambda: feed.state().uavs["uav1"].chunk is not None
                    and feed.state().uavs["uav1"].layer >= 0
                    and np.isfinite(feed.state().uavs["uav1"].tracking_error), "uav1 printing")
        await pilot.pause(0.3)  # a few solves and some layer progress
        seen.screens["printing"] = await frame(pilot, app)
        seen.states["printing"] = copy.deepcopy(feed.state())

        # return uav1 to base while it prints: it ends its layer, flies home and lands
        assert app.selected_uav == "uav1"
        await pilot.press("r")
        await until(pilot, lambda: "uav1: return to base requested" in event_texts(feed),
                    "the runner took the return to base")

        # pause and resume uav2 (idle on its pad): no new chunk while paused
        await pilot.press("right_square_bracket")
        assert app.selected_uav == "uav2"
        await pilot.press("p")
        await until(pilot, lambda: feed.state().uavs["uav2"].paused, "uav2 paused")
        seen.screens["paused"] = await frame(pilot, app)
        await pilot.press("4")
        seen.screens["paused_events"] = await frame(pilot, app)
        await pilot.press("2")
        await pilot.press("p")
        await until(pilot, lambda: not feed.state().uavs["uav2"].paused, "uav2 resumed")
        seen.screens["resumed"] = await frame(pilot, app)

        await until(pilot, lambda: "uav1: Disarmed after landing" in event_texts(feed),
                    "uav1 landed after its return to base")
        await until(pilot, lambda: feed.state().uavs["uav2"].chunk is not None
                    and feed.state().uavs["uav2"].armed, "uav2 took over the print")
        seen.states["after_rtb"] = copy.deepcopy(feed.state())

        # emergency stop, cancelled: nothing stops
        await pilot.press("exclamation_mark")
        await until(pilot, lambda: isinstance(app.screen, ConfirmStopScreen), "the e-stop dialog")
        await pilot.pause(0.1)
        seen.screens["estop_dialog"] = screen_text(app)
        await pilot.press("n")
        await until(pilot, lambda: not isinstance(app.screen, ConfirmStopScreen), "dialog closed")
        seen.messages.append(app.messages[-1])
        await pilot.pause(1.0)
        seen.running_after_cancel = feed.running
        seen.states["after_cancel"] = copy.deepcopy(feed.state())

        # emergency stop, confirmed: every vehicle lands where it is and the run ends
        await pilot.press("exclamation_mark")
        await until(pilot, lambda: isinstance(app.screen, ConfirmStopScreen), "the e-stop dialog")
        told = len(app.messages)
        await pilot.press("y")
        await until(pilot, lambda: not isinstance(app.screen, ConfirmStopScreen), "dialog closed")
        await until(pilot, lambda: not feed.running, "the run ended after the emergency stop", 90)
        await pilot.press("2")
        seen.screens["end_fleet"] = await frame(pilot, app)
        await pilot.press("4")
        seen.screens["end_events"] = await frame(pilot, app)
        seen.states["end"] = copy.deepcopy(feed.state())
        seen.events = list(feed.events())
        seen.summary = feed.summary
        seen.run_dir = feed.session.run_dir
        seen.messages.extend(app.messages[told:])


@pytest.fixture(scope="module")
def seen(tmp_path_factory: pytest.TempPathFactory) -> Seen:
    out = tmp_path_factory.mktemp("console_live")
    mission = load_mission(MISSION)
    feed = LiveFeed(mission.name, lambda on_phase: RunSession(mission, out, on_phase))
    record = Seen()
    asyncio.run(operate(ConsoleApp(feed, initial_tab="fleet"), feed, record))
    return record


def fleet_row(screen: str, name: str) -> str:
    rows = [line for line in screen.splitlines() if line.strip().startswith(name)]
    assert rows, f"no fleet row for {name} in\n{screen}"
    return rows[0]


def test_preflight_checklist_shows_every_check_before_arming(seen: Seen) -> None:
    screen = seen.screens["preflight"]
    assert "Preflight checklist" in screen
    for name in NAMES:
        line = next(x for x in screen.splitlines() if x.strip().startswith(f"{name}:"))
        for check in ("odometry", "battery", "on its base", "level"):
            assert f"✔ {check}" in line, line
    texts = [t for _, _, t in seen.events]
    last_check = max(i for i, t in enumerate(texts) if " preflight " in t)
    first_arm = min(i for i, t in enumerate(texts) if "Armed by external command" in t)
    assert last_check < first_arm


def test_fleet_rows_show_live_values(seen: Seen) -> None:
    screen, st = seen.screens["printing"], seen.states["printing"]
    u = st.uavs["uav1"]
    row = fleet_row(screen, "uav1")
    m = re.search(r"uav1\s+up (\d+\.\d)s\s+(\S+)\s+ARM\s+(\d+)% (\d+\.\d)V\s+(\d+)%\s+"
                  r"C(\d+) L(\d+)\s+\S+\s+(\d+\.\d)\s+(\d+\.\d\d)ms", row)
    assert m, row
    age, mode, battery, volts, material, chunk, layer, err_cm, solve_ms = m.groups()
    assert float(age) < 1.0 and mode == u.mode == "OFFBOARD"
    assert abs(int(battery) - 100 * u.battery) <= 1.0 and abs(float(volts) - u.voltage) < 0.2
    assert 0 < int(material) <= 100
    assert int(chunk) == u.chunk and int(layer) == u.layer
    assert 0.0 < float(err_cm) < 20.0  # cm: a vehicle that tracks its reference
    assert 0.0 < float(solve_ms) < 50.0
    bar = re.search(r"L\d+\s+(\S{6})\s", row).group(1)
    assert u.progress > 0 and any(c in bar for c in "▏▎▍▌▋▊▉█"), bar  # progress is drawn
    idle = fleet_row(screen, "uav2")
    assert re.search(r"uav2\s+up \d+\.\ds\s+\S+\s+off\s+\d+% \d+\.\dV", idle), idle
    assert "uav1" in screen and "printing" in screen  # status line: phase and selection


def test_pause_and_resume_flip_the_runner_state_and_show(seen: Seen) -> None:
    assert "uav2 ‖" in fleet_row(seen.screens["paused"], "uav2")
    assert "uav2: paused (no new chunks)" in seen.screens["paused_events"]
    assert "‖" not in fleet_row(seen.screens["resumed"], "uav2")
    texts = [t for _, _, t in seen.events]
    assert texts.index("uav2: paused (no new chunks)") < texts.index("uav2: resumed")


def test_return_to_base_lands_that_uav_and_the_other_takes_over(seen: Seen) -> None:
    texts = [t for _, _, t in seen.events]
    asked = texts.index("uav1: return to base requested")
    landed = texts.index("uav1: Disarmed after landing")
    assert asked < landed
    st = seen.states["after_rtb"]
    assert st.uavs["uav2"].chunk is not None
    assert st.chunks[0].status in ("printing", "done")
    assert any(t.startswith("chunk ") and "(uav2" in t for t in texts[landed - 5:])


def test_emergency_stop_cancelled_stops_nothing(seen: Seen) -> None:
    dialog = seen.screens["estop_dialog"]
    assert "EMERGENCY STOP" in dialog
    for name in NAMES:
        assert re.search(rf"- {name} \((\S+), (armed|disarmed)", dialog), dialog
    assert "armed, z" in dialog  # the flying one, with its height
    assert seen.messages[0] == "emergency stop cancelled"
    assert seen.running_after_cancel
    st = seen.states["after_cancel"]
    assert st.uavs["uav2"].armed and st.uavs["uav2"].mode == "OFFBOARD"
    assert not any("EMERGENCY STOP" in t for _, _, t in st.events)


def test_emergency_stop_confirmed_lands_every_vehicle_and_ends_the_run(seen: Seen) -> None:
    said = seen.messages[1]  # the first thing the console said after the confirmation
    assert said.startswith("EMERGENCY STOP") and all(name in said for name in NAMES), said
    assert re.fullmatch(r"run finished: [01] of 2 chunks printed", seen.messages[-1])
    texts = [t for _, _, t in seen.events]
    stop = next(i for i, t in enumerate(texts) if t.startswith("EMERGENCY STOP"))
    assert "uav1, uav2" in texts[stop]
    assert "uav2: Disarmed after landing" in texts[stop:]
    end = seen.states["end"]
    assert end.phase == "done"
    assert not any(u.armed for u in end.uavs.values())
    for name in NAMES:  # the fleet view shows them disarmed
        assert re.search(rf"{name}\s+\S+ \S+\s+\S+\s+off\s", fleet_row(seen.screens["end_fleet"],
                                                                     name))
    assert seen.summary is not None and not seen.summary["completed"]
    assert "EMERGENCY STOP" in seen.screens["end_events"]
    # the log the run left ends with every vehicle on the ground, disarmed
    model = open_replay(seen.run_dir / "run.mcap")
    assert model.complete
    final = model.state_at(model.t_end)
    for name in NAMES:
        assert final.uavs[name].armed is False, name
        assert final.uavs[name].position[2] < 0.2, final.uavs[name].position
