"""The operator console: one Textual app over a live run or a replayed log.

The app owns the screen and the key bindings, nothing else: every number it shows comes from a
:class:`~groundstation.tui.feeds.Feed`, every command goes to the feed (and from there to the
mission runner). A timer redraws the visible view at 8 Hz whatever the telemetry rate.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterable
from typing import Any, cast

from rich.text import Text
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.notifications import SeverityLevel
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Static, TabbedContent, TabPane

from ..errors import UserError
from .feeds import Feed, LiveFeed, ReplayFeed
from .library_log import capture_mavsdk
from .panes import EventPane, FleetPane, LivePane, PlanPane, event_line, show
from .screens import ConfirmStopScreen, SeekScreen

REDRAW_HZ = 8.0
LIVE_ONLY = {"start", "plan", "pause_uav", "pause_all", "rtb_uav", "rtb_all", "land", "estop"}
REPLAY_ONLY = {"play", "faster", "slower", "seek_back", "seek_forward", "next_chunk",
               "previous_chunk", "seek_prompt"}


class ConsoleApp(App[None]):
    """``ConsoleApp(feed)``: a :class:`LiveFeed` for a run, a :class:`ReplayFeed` for a log."""

    TITLE = "aerial-print console"
    CSS = """
    #status { height: 1; background: $boost; padding: 0 1; }
    #last-event { height: 1; padding: 0 1; background: $boost; }
    TabbedContent { height: 1fr; }
    TabPane { padding: 0; }
    """
    BINDINGS = [
        Binding("1", "show_tab('plan')", "Plan", show=False),
        Binding("2", "show_tab('fleet')", "Fleet", show=False),
        Binding("3", "show_tab('live')", "Live", show=False),
        Binding("4", "show_tab('events')", "Events", show=False),
        Binding("left_square_bracket", "select_uav(-1)", "UAV-", show=False),
        Binding("right_square_bracket", "select_uav(1)", "UAV+", show=False),
        # live
        Binding("s", "start", "Start"),
        Binding("c", "plan", "Plan", show=False),
        Binding("p", "pause_uav", "Pause/resume"),
        Binding("P", "pause_all", "Pause all", show=False),
        Binding("r", "rtb_uav", "RTB"),
        Binding("R", "rtb_all", "RTB all", show=False),
        Binding("l", "land", "Land all"),
        Binding("exclamation_mark", "estop", "E-STOP", priority=True),
        # replay
        Binding("space", "play", "Play/pause", priority=True),
        Binding("plus,equals_sign", "faster", "Faster", key_display="+"),
        Binding("minus", "slower", "Slower", key_display="-"),
        Binding("comma", "seek_back", "-5 s", show=False),
        Binding("full_stop", "seek_forward", "+5 s", show=False),
        Binding("n", "next_chunk", "Next chunk"),
        Binding("b", "previous_chunk", "Prev chunk", show=False),
        Binding("g", "seek_prompt", "Go to"),
    ]

    def __init__(self, feed: Feed, initial_tab: str = "fleet") -> None:
        super().__init__()
        self.feed = feed
        self.initial_tab = initial_tab
        self.selected_uav: str | None = None
        self._last_wall = time.monotonic()
        self.redraw_count = 0
        self.messages: list[str] = []  # what the operator was told, newest last
        self._quit_asked = False
        self._release_library_log: Callable[[], None] | None = None

    # -- layout ----------------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield Static(id="status")
        with TabbedContent(initial=self.initial_tab):
            with TabPane("Plan", id="plan"):
                yield PlanPane()
            with TabPane("Fleet", id="fleet"):
                yield FleetPane()
            with TabPane("Live", id="live"):
                yield LivePane()
            with TabPane("Events", id="events"):
                yield EventPane()
        yield Static(id="last-event")
        yield Footer()

    def on_mount(self) -> None:
        self.status_line = self.query_one("#status", Static)
        self.last_event = self.query_one("#last-event", Static)
        self.tabs = self.query_one(TabbedContent)
        self.panes: dict[str, PlanPane | FleetPane | LivePane | EventPane] = {
            "plan": self.query_one(PlanPane), "fleet": self.query_one(FleetPane),
            "live": self.query_one(LivePane), "events": self.query_one(EventPane)}
        self.sub_title = self.feed.title
        self._release_library_log = (capture_mavsdk(self.feed.library_log)
                                     if isinstance(self.feed, LiveFeed) else None)
        self.redraw()
        self.set_interval(1.0 / REDRAW_HZ, self.redraw)
        if isinstance(self.feed, LiveFeed) and self.feed.can_plan:
            self.action_plan()  # the mission shows before it flies: plan, slice, forecast

    def on_unmount(self) -> None:
        if self._release_library_log is not None:
            self._release_library_log()

    def run(self, *args: Any, **kwargs: Any) -> Any:
        """Run the console; if it was closed during a flight, wait for every UAV to land."""
        result = super().run(*args, **kwargs)
        feed = self.feed
        if isinstance(feed, LiveFeed) and feed.running:
            print("console closed during the run: waiting for every UAV to land...",
                  file=sys.stderr, flush=True)
            feed.wait()
        return result

    async def action_quit(self) -> None:
        """Quitting during a flight asks once, then lands every UAV (the run ends itself)."""
        feed = self.feed
        if isinstance(feed, LiveFeed) and feed.running:
            if not self._quit_asked:
                self._quit_asked = True
                self.tell("a run is going: ctrl+q again lands every UAV and closes the console",
                          "warning")
                return
            with contextlib.suppress(UserError):
                feed.land("console closed")
        self.exit()

    # -- redraw ----------------------------------------------------------------------------------
    def redraw(self) -> None:
        """Advance the feed by the wall time since the last frame and redraw what is visible."""
        now = time.monotonic()
        self.feed.tick(now - self._last_wall)
        self._last_wall = now
        state = self.feed.state()
        names = list(state.uavs)
        if names and self.selected_uav not in names:
            self.selected_uav = names[0]
        show(self.status_line, self._status_text())
        events = self.feed.events()
        show(self.last_event, event_line(events[-1]) if events else Text("no events yet",
                                                                         style="dim"))
        active = self.tabs.active or self.initial_tab
        self.last_event.display = active != "events"  # the log itself shows the newest line
        pane = self.panes.get(active)
        if pane is not None:
            pane.redraw(self.feed, self.selected_uav)
        self.redraw_count += 1

    def _status_text(self) -> Text:
        st = self.feed.state()
        text = Text(no_wrap=True, overflow="ellipsis")
        if isinstance(self.feed, ReplayFeed):
            f = self.feed
            text.append("REPLAY ", style="bold black on cyan")
            text.append(f" {'▶ playing' if f.playing else '‖ paused'} {f.speed:g}x  ", style="bold")
            text.append(f"t {f.t:6.1f}/{f.model.t_end:.1f} s  ")
            if not f.model.complete:
                text.append("log cut short  ", style="bold yellow")
        else:
            text.append("LIVE ", style="bold black on green")
            text.append(f" t {st.vehicle_time:6.1f} s  ")
        text.append(f"{st.phase}  ", style="bold")
        if st.error:  # before the counters: at 80 columns the end of the line is cut
            text.append(f"{st.error}  ", style="bold red")
        text.append(f"chunks {st.chunks_done}/{len(st.chunks)}  markers {st.markers}")
        selected = f"  [{self.selected_uav}]" if self.selected_uav else ""
        if len(text.plain) + len(selected) <= self.size.width - 2:  # the fleet table shows it too
            text.append(selected, style="bold")
        return text

    def on_tabbed_content_tab_activated(self, event: TabbedContent.TabActivated) -> None:
        self.redraw()

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.data_table.id == "fleet-table" and event.row_key is not None:
            self.selected_uav = str(event.row_key.value)

    # -- helpers ---------------------------------------------------------------------------------
    def tell(self, message: str, severity: SeverityLevel = "information") -> None:
        self.messages.append(message)
        self.notify(message, severity=severity, timeout=4)

    def _command(self, fn: Callable[..., str], *args: object) -> None:
        try:
            self.tell(fn(*args))
        except UserError as exc:
            self.tell(exc.message, "warning")
        except Exception as exc:  # noqa: BLE001 - the console must stay up (e-stop, land)
            self.tell(f"the command failed: {type(exc).__name__}: {exc}", "error")
        self.redraw()

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in LIVE_ONLY:
            return not self.feed.is_replay
        if action in REPLAY_ONLY:
            return self.feed.is_replay
        return True

    # -- tabs and selection ----------------------------------------------------------------------
    def action_show_tab(self, tab: str) -> None:
        self.tabs.active = tab

    def action_select_uav(self, step: int) -> None:
        names = list(self.feed.state().uavs)
        if not names:
            return
        i = names.index(self.selected_uav) if self.selected_uav in names else 0
        self.selected_uav = names[(i + step) % len(names)]
        self.redraw()

    # -- live commands ---------------------------------------------------------------------------
    def action_start(self) -> None:
        feed = self.feed
        if not isinstance(feed, LiveFeed) or feed.running:
            self.tell("the run is already going" if isinstance(feed, LiveFeed) else
                      "a replay cannot fly", "warning")
            return
        self.tell("starting the run: plan, slice, emulator, preflight, print")
        self.run_worker(self._run_live(feed), group="run", exclusive=True, exit_on_error=False)

    async def _run_live(self, feed: LiveFeed) -> None:
        planning = getattr(self, "_plan_worker", None)
        if planning is not None and not planning.is_finished:
            # the run prepares the same plan folder: let the preview finish writing it first
            self.tell("waiting for planning to finish, then flying")
            with contextlib.suppress(Exception):
                await planning.wait()
        try:
            summary = await feed.run()
        except UserError as exc:
            self.tell(exc.message, "error")
            return
        except Exception as exc:  # noqa: BLE001 - keep the console up so the operator can act
            self.tell(f"internal error in the run: {type(exc).__name__}: {exc}", "error")
            return
        if summary is not None:
            done, total = summary.get("chunks_done"), summary.get("chunks_total")
            self.tell(f"run finished: {done} of {total} chunks printed")

    def action_plan(self) -> None:
        if isinstance(self.feed, LiveFeed):
            if self.feed.running:
                self.tell("the run is going: it flies the plan it prepared", "warning")
                return
            self._plan_worker = self.run_worker(self._plan_live(self.feed), group="plan",
                                                exclusive=True, exit_on_error=False)

    async def _plan_live(self, feed: LiveFeed) -> None:
        try:
            await feed.plan()
        except UserError as exc:
            self.tell(exc.message, "error")
            return
        except Exception as exc:  # noqa: BLE001 - the console stays up; Start still works
            self.tell(f"planning failed: {type(exc).__name__}: {exc}", "error")
            return
        self.redraw()
        self.tell("plan ready: chunks, schedule and preflight shown; s flies the mission")

    def _uav_state(self, name: str | None) -> bool:
        st = self.feed.state().uavs.get(name or "")
        return bool(st and st.paused)

    def action_pause_uav(self) -> None:
        if not isinstance(self.feed, LiveFeed) or self.selected_uav is None:
            self.tell("no UAV selected", "warning")
            return
        fn = self.feed.resume if self._uav_state(self.selected_uav) else self.feed.pause
        self._command(fn, self.selected_uav)

    def action_pause_all(self) -> None:
        if isinstance(self.feed, LiveFeed):
            st = self.feed.state().uavs.values()
            fn = self.feed.resume_all if st and all(u.paused for u in st) else self.feed.pause_all
            self._command(fn)

    def action_rtb_uav(self) -> None:
        if isinstance(self.feed, LiveFeed) and self.selected_uav is not None:
            self._command(self.feed.return_to_base, self.selected_uav)

    def action_rtb_all(self) -> None:
        if isinstance(self.feed, LiveFeed):
            self._command(self.feed.return_all)

    def action_land(self) -> None:
        if isinstance(self.feed, LiveFeed):
            self._command(self.feed.land)

    def action_estop(self) -> None:
        if not isinstance(self.feed, LiveFeed):
            return
        feed = self.feed
        vehicles = []
        for name, u in feed.state().uavs.items():
            where = "" if u.position is None else f", z {u.position[2]:.1f} m"
            vehicles.append(f"{name} ({u.mode}, {'armed' if u.armed else 'disarmed'}{where})")

        def decided(confirmed: bool | None) -> None:
            if confirmed:
                self._command(feed.emergency_stop)
            else:
                self.tell("emergency stop cancelled")

        self.push_screen(ConfirmStopScreen(vehicles), decided)

    # -- replay controls -------------------------------------------------------------------------
    def _replay(self) -> ReplayFeed | None:
        return self.feed if isinstance(self.feed, ReplayFeed) else None

    def action_play(self) -> None:
        if (f := self._replay()) is not None:
            f.toggle_play()
            self.redraw()

    def action_faster(self) -> None:
        if (f := self._replay()) is not None:
            f.faster()
            self.redraw()

    def action_slower(self) -> None:
        if (f := self._replay()) is not None:
            f.slower()
            self.redraw()

    def action_seek_back(self) -> None:
        if (f := self._replay()) is not None:
            f.seek_by(-5.0)
            self.redraw()

    def action_seek_forward(self) -> None:
        if (f := self._replay()) is not None:
            f.seek_by(5.0)
            self.redraw()

    def action_next_chunk(self) -> None:
        if (f := self._replay()) is not None:
            if f.next_chunk() is None:
                self.tell("no chunk starts after this time")
            self.redraw()

    def action_previous_chunk(self) -> None:
        if (f := self._replay()) is not None:
            if f.previous_chunk() is None:
                self.tell("no chunk starts before this time")
            self.redraw()

    def action_seek_prompt(self) -> None:
        f = self._replay()
        if f is None:
            return

        def chosen(t: float | None) -> None:
            if t is not None:
                f.seek(t)
                self.redraw()

        self.push_screen(SeekScreen(f.model.t_start, f.model.t_end), chosen)

    # -- command palette -------------------------------------------------------------------------
    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        yield from super().get_system_commands(screen)
        if self.feed.is_replay:
            yield SystemCommand("Play / pause", "replay: toggle playback", self.action_play)
            yield SystemCommand("Faster", "replay speed up (to 20x)", self.action_faster)
            yield SystemCommand("Slower", "replay speed down (to 0.25x)", self.action_slower)
            yield SystemCommand("Next chunk start", "seek to the next chunk start",
                                self.action_next_chunk)
            yield SystemCommand("Previous chunk start", "seek to the previous chunk start",
                                self.action_previous_chunk)
            yield SystemCommand("Go to time", "seek to a vehicle time", self.action_seek_prompt)
            return
        live = cast(LiveFeed, self.feed)  # not a replay: the live feed's commands
        yield SystemCommand("Plan", "plan and slice the mission now", self.action_plan)
        yield SystemCommand("Start", "fly the mission", self.action_start)
        for name in self.feed.state().uavs:
            yield SystemCommand(f"Pause {name}", "finish the chunk, take no new one",
                                lambda n=name: self._command(live.pause, n))
            yield SystemCommand(f"Resume {name}", "take chunks again",
                                lambda n=name: self._command(live.resume, n))
            yield SystemCommand(f"Return {name} to base", "end of the current layer, then home",
                                lambda n=name: self._command(live.return_to_base, n))
        yield SystemCommand("Pause all", "every UAV", lambda: self._command(live.pause_all))
        yield SystemCommand("Resume all", "every UAV",
                            lambda: self._command(live.resume_all))
        yield SystemCommand("Return all to base", "every UAV", self.action_rtb_all)
        yield SystemCommand("Land all", "stop the print: everyone home and landed",
                            self.action_land)
        yield SystemCommand("EMERGENCY STOP", "extruders off, every vehicle lands where it is "
                            "(asks first)", self.action_estop)
