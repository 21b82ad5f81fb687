"""Pilot tests of the console: live commands through a scripted session, replay controls.

The live tests drive the real app and the real ``LiveFeed`` against a scripted session whose
runner moves two UAVs through a short print and records every operator command (a fake is fine
inside a unit test; the mission runner itself is tested in the fleet tests).
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from test_replay_support import write_fixture_log

from groundstation.recording.replay import open_replay
from groundstation.run_state import ChunkView, PreflightCheck, RunState, UavView
from groundstation.tui.app import ConsoleApp
from groundstation.tui.feeds import LiveFeed, ReplayFeed
from groundstation.tui.screens import ConfirmStopScreen, SeekScreen, parse_time

SIZE = (80, 24)


class ScriptedRunner:
    """Acts on RunState the way the mission runner does, and remembers the commands (the
    console's RunControl, as MissionRunner implements it)."""

    def __init__(self) -> None:
        self.state = RunState(phase="printing")
        for i, name in enumerate(("uav1", "uav2")):
            self.state.uavs[name] = UavView(name, link="up", mode="OFFBOARD", armed=True,
                                            battery=0.9 - 0.1 * i, voltage=16.2, material=0.8,
                                            position=(i - 0.5, 0.0, 1.0),
                                            reference=(i - 0.5, 0.0, 1.0), heartbeat_age=0.02)
        for cid in range(3):
            self.state.chunks[cid] = ChunkView(cid, cid, 0.01, cid < 2, (), layers=4)
        self.calls: list[tuple[str, ...]] = []

    def vehicles(self) -> list[str]:
        return list(self.state.uavs)

    def request_stop(self, reason: str = "stop requested") -> None:
        self.calls.append(("request_stop", reason))

    def _event(self, text: str) -> None:
        self.state.add_event(self.state.vehicle_time, "info", text)

    def pause(self, name: str) -> None:
        self.calls.append(("pause", name))
        self.state.uavs[name].paused = True
        self._event(f"{name}: paused (no new chunks)")

    def resume(self, name: str) -> None:
        self.calls.append(("resume", name))
        self.state.uavs[name].paused = False
        self._event(f"{name}: resumed")

    def return_to_base(self, name: str) -> None:
        self.calls.append(("return_to_base", name))
        self._event(f"{name}: return to base requested")

    def emergency_stop(self) -> list[str]:
        self.calls.append(("emergency_stop",))
        self.state.add_event(self.state.vehicle_time, "error", "EMERGENCY STOP")
        return self.vehicles()


class ScriptedSession:
    """Stands in for RunSession: creates the runner, advances the print until stopped."""

    def __init__(self, on_phase) -> None:  # noqa: ANN001 - the LiveFeed's callback
        self.on_phase = on_phase
        self.runner: ScriptedRunner | None = None
        self.prepared = None
        self.stopped: str | None = None
        self.ticks = 0

    async def run(self) -> dict:
        self.on_phase("starting the emulator (2 vehicles, x20)")
        await asyncio.sleep(0.01)
        self.runner = ScriptedRunner()
        st = self.runner.state
        for name in self.runner.vehicles():
            st.preflight[name] = [PreflightCheck(check, True, "")
                                  for check in ("odometry", "battery", "on its base", "level")]
        st.chunks[0].status, st.chunks[0].uav = "printing", "uav1"
        while self.stopped is None and self.ticks < 2000:
            await asyncio.sleep(0.01)
            self.ticks += 1
            st.vehicle_time += 0.05
            u = st.uavs["uav1"]
            u.position = (u.position[0] + 0.001, 0.0, 1.0)
            u.reference = (u.position[0] + 0.01, 0.0, 1.0)
        st.phase = "done"
        return {"chunks_done": 1, "chunks_total": 3}

    def request_stop(self, reason: str = "stop requested") -> None:
        self.stopped = reason


def live_app() -> tuple[ConsoleApp, LiveFeed, list[ScriptedSession]]:
    made: list[ScriptedSession] = []

    def factory(on_phase):  # noqa: ANN001, ANN202
        made.append(ScriptedSession(on_phase))
        return made[-1]

    feed = LiveFeed("scripted", factory)
    return ConsoleApp(feed), feed, made


async def wait_for(pilot, condition, timeout: float = 5.0) -> None:  # noqa: ANN001
    for _ in range(int(timeout / 0.02)):
        if condition():
            return
        await pilot.pause(0.02)
    raise AssertionError("condition not reached")


async def test_start_pause_resume_return_land() -> None:
    app, feed, sessions = live_app()
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("p")  # nothing connected yet: refused, not raised
        assert app.messages[-1] == "no UAV selected"
        await pilot.press("s")
        await wait_for(pilot, lambda: sessions and sessions[0].runner is not None
                       and app.selected_uav == "uav1")
        runner = sessions[0].runner
        await pilot.press("s")
        assert app.messages[-1] == "the run is already going"
        await pilot.press("p")
        assert runner.calls[-1] == ("pause", "uav1")
        await pilot.pause(0.2)
        assert "‖" in str(app.query_one("#fleet-table").get_cell("uav1", "name"))
        await pilot.press("p")
        assert runner.calls[-1] == ("resume", "uav1")
        await pilot.press("right_square_bracket")
        assert app.selected_uav == "uav2"
        await pilot.press("r")
        assert runner.calls[-1] == ("return_to_base", "uav2")
        await pilot.press("P")
        assert runner.calls[-2:] == [("pause", "uav1"), ("pause", "uav2")]
        await pilot.press("P")  # everyone paused: resumes all
        assert runner.calls[-2:] == [("resume", "uav1"), ("resume", "uav2")]
        await pilot.press("R")
        assert runner.calls[-2:] == [("return_to_base", "uav1"), ("return_to_base", "uav2")]
        await pilot.press("3")
        await pilot.pause(0.3)
        assert len(feed.history("uav1").t) > 1  # live plot history from the polled state
        await pilot.press("l")
        assert sessions[0].stopped == "operator: land"
        await wait_for(pilot, lambda: not feed.running)
        await wait_for(pilot, lambda: "run finished" in app.messages[-1])


async def test_emergency_stop_needs_confirmation_and_names_every_vehicle() -> None:
    app, feed, sessions = live_app()
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("s")
        await wait_for(pilot, lambda: sessions and sessions[0].runner is not None)
        runner = sessions[0].runner
        await pilot.press("exclamation_mark")
        await wait_for(pilot, lambda: isinstance(app.screen, ConfirmStopScreen))
        listed = str(app.screen.query_one("#estop-vehicles").render())
        assert "uav1" in listed and "uav2" in listed
        await pilot.press("n")
        await wait_for(pilot, lambda: not isinstance(app.screen, ConfirmStopScreen))
        assert ("emergency_stop",) not in runner.calls
        assert app.messages[-1] == "emergency stop cancelled"
        await pilot.press("exclamation_mark")
        await wait_for(pilot, lambda: isinstance(app.screen, ConfirmStopScreen))
        await pilot.press("escape")
        await wait_for(pilot, lambda: not isinstance(app.screen, ConfirmStopScreen))
        assert ("emergency_stop",) not in runner.calls
        await pilot.press("exclamation_mark")
        await wait_for(pilot, lambda: isinstance(app.screen, ConfirmStopScreen))
        await pilot.click("#estop-yes")
        await wait_for(pilot, lambda: ("emergency_stop",) in runner.calls)
        assert app.messages[-1].startswith("EMERGENCY STOP")
        sessions[0].request_stop("test over")
        await wait_for(pilot, lambda: not feed.running)


async def test_emergency_stop_refused_without_a_runner_that_can() -> None:
    app, feed, sessions = live_app()
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("exclamation_mark")
        await wait_for(pilot, lambda: isinstance(app.screen, ConfirmStopScreen))
        assert "no vehicle connected" in str(app.screen.query_one("#estop-vehicles").render())
        await pilot.press("y")
        await wait_for(pilot, lambda: app.messages and "no vehicles" in app.messages[-1])


async def test_preflight_checklist_and_palette_commands() -> None:
    app, feed, sessions = live_app()
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("s")
        await wait_for(pilot, lambda: sessions and sessions[0].runner is not None)
        await pilot.press("2")
        await pilot.pause(0.3)
        text = str(app.query_one("#preflight").render())
        assert text.count("✔") == 8 and "uav2" in text
        titles = [c.title for c in app.get_system_commands(app.screen)]
        for wanted in ("Start", "Pause uav1", "Resume uav2", "Return uav1 to base",
                       "Land all", "EMERGENCY STOP", "Pause all", "Return all to base"):
            assert wanted in titles
        sessions[0].request_stop("test over")
        await wait_for(pilot, lambda: not feed.running)


@pytest.fixture(scope="module")
def replay_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("tui") / "run.mcap"
    write_fixture_log(path)
    return path


async def test_replay_controls_seek_and_show_that_time(replay_log: Path) -> None:
    model = open_replay(replay_log)
    feed = ReplayFeed(model)
    app = ConsoleApp(feed)
    async with app.run_test(size=SIZE) as pilot:
        starts = [t for t, _ in model.chunk_starts()]
        await pilot.press("n")
        assert feed.t == starts[0]
        await pilot.press("n", "n")
        assert feed.t == starts[2]
        await pilot.press("b")
        assert feed.t == starts[1]
        await pilot.press("1")  # the plan view shows chunk statuses of that moment
        await pilot.pause(0.2)
        table = app.query_one("#chunk-table")
        assert str(table.get_cell("0", "status")) == "done"
        assert str(table.get_cell("1", "status")) == "printing"
        assert str(table.get_cell("3", "status")) == "pending"
        await pilot.press("g")
        await wait_for(pilot, lambda: isinstance(app.screen, SeekScreen))
        await pilot.press(*"1:30", "enter")
        await wait_for(pilot, lambda: feed.t == 90.0)
        await pilot.press("g")
        await wait_for(pilot, lambda: isinstance(app.screen, SeekScreen))
        await pilot.press(*"abc", "enter")
        assert isinstance(app.screen, SeekScreen)  # stays open and says why
        assert "not a time" in str(app.screen.query_one("#seek-error").render())
        await pilot.press("escape")
        await pilot.press("comma")
        assert feed.t == 85.0
        for _ in range(10):
            await pilot.press("plus")
        assert feed.speed == 20.0
        for _ in range(10):
            await pilot.press("minus")
        assert feed.speed == 0.25
        await pilot.press("plus", "plus", "plus", "plus", "plus", "plus")
        t0 = feed.t
        await pilot.press("space")
        await wait_for(pilot, lambda: feed.t > t0 + 1.0)
        await pilot.press("space")
        t_paused = feed.t
        await pilot.pause(0.3)
        assert feed.t == t_paused
        await pilot.press("s")  # live commands do nothing on a replay
        assert app.check_action("start", ()) is False


def test_parse_time() -> None:
    assert parse_time("95") == 95 and parse_time("1:35.5") == 95.5
    with pytest.raises(ValueError):
        parse_time("x")
    with pytest.raises(ValueError):
        parse_time("nan")


async def test_a_failing_command_is_reported_and_the_console_stays_up() -> None:
    app, feed, sessions = live_app()
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("s")
        await wait_for(pilot, lambda: sessions and sessions[0].runner is not None)
        runner = sessions[0].runner

        def broken(name: str) -> None:
            raise RuntimeError(f"no link to {name}")

        runner.return_to_base = broken
        await pilot.press("r")
        assert app.messages[-1] == "the command failed: RuntimeError: no link to uav1"
        await pilot.press("p")
        await pilot.pause(0.3)
        await pilot.press("p")  # the other commands still reach the runner
        assert runner.calls[-2:] == [("pause", "uav1"), ("resume", "uav1")]
        await pilot.press("exclamation_mark", "y")  # and the e-stop still works
        await wait_for(pilot, lambda: ("emergency_stop",) in runner.calls)
        sessions[0].request_stop("test over")
        await wait_for(pilot, lambda: not feed.running)
