"""Where the console's picture comes from: a live run, or a log played back.

Both feeds hand the console the same things (a :class:`RunState`, the preflight checks, the
plan's BSP tree and chunk meshes, reference-vs-measured history per UAV), so every view works the
same on a live print and on a replay. Commands go to the live run's runner; a replay has
playback controls instead. No Textual here: the app owns the screen, the feeds own the data.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import re
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import UserError
from ..planning.plan_file import Plan

if TYPE_CHECKING:
    from .preview import Preview
from ..recording.replay import ReplayModel
from ..run_control import RunControl, RunningSession
from ..run_state import ChunkView, PreflightCheck, RunState, UavView
from .library_log import LibraryLog

HISTORY_SECONDS = 30.0
SPEEDS = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)


@dataclass
class History:
    """Reference and measured body positions of one UAV over the recent past."""

    t: np.ndarray
    reference: np.ndarray  # (n, 3)
    measured: np.ndarray  # (n, 3)


class CommandRefused(UserError):
    """An operator command cannot be carried out now (shown in the console, not raised)."""


class Feed:
    """What every feed offers; see the module docstring."""

    is_replay = False
    title = ""

    def state(self) -> RunState:
        raise NotImplementedError

    def preflight(self) -> dict[str, list[PreflightCheck]]:
        """Each UAV's preflight checks: as the runner took them (live), as logged (replay)."""
        return self.state().preflight

    def plan_tree(self) -> dict | None:
        return None

    def chunk_meshes(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        return {}

    def schedule_lines(self) -> list[str]:
        """The expected schedule (figures, then each UAV's chunks); empty when unknown."""
        return []

    def history(self, uav: str, seconds: float = HISTORY_SECONDS) -> History:
        raise NotImplementedError

    def tick(self, wall_dt: float) -> None:
        """Called at every redraw with the wall time since the last one."""

    def events(self) -> list[tuple[float, str, str]]:
        """(t, level, text) of the run so far, oldest first."""
        return self.state().events


# -- replay --------------------------------------------------------------------------------------
class ReplayFeed(Feed):
    """A recorded run, played at 0.25x to 20x, paused, or seeked (by time or to chunk starts)."""

    is_replay = True

    def __init__(self, model: ReplayModel, start: float | None = None, speed: float = 1.0) -> None:
        self.model = model
        self.t = model.clamp(model.t_start if start is None else start)
        self.playing = False
        self.speed = self._nearest_speed(speed)
        self.title = f"REPLAY {model.path.name}"
        self._cache_t: float | None = None
        self._cache: RunState | None = None

    @staticmethod
    def _nearest_speed(speed: float) -> float:
        return min(SPEEDS, key=lambda s: abs(np.log(s) - np.log(max(speed, 1e-3))))

    # playback
    def tick(self, wall_dt: float) -> None:
        if self.playing:
            self.t = self.model.clamp(self.t + wall_dt * self.speed)
            if self.t >= self.model.t_end:
                self.playing = False

    def toggle_play(self) -> bool:
        if not self.playing and self.t >= self.model.t_end:
            self.t = self.model.t_start
        self.playing = not self.playing
        return self.playing

    def faster(self) -> float:
        i = SPEEDS.index(self.speed)
        self.speed = SPEEDS[min(i + 1, len(SPEEDS) - 1)]
        return self.speed

    def slower(self) -> float:
        i = SPEEDS.index(self.speed)
        self.speed = SPEEDS[max(i - 1, 0)]
        return self.speed

    def seek(self, t: float) -> float:
        self.t = self.model.clamp(t)
        return self.t

    def seek_by(self, dt: float) -> float:
        return self.seek(self.t + dt)

    def next_chunk(self) -> float | None:
        t = self.model.next_chunk_start(self.t)
        return None if t is None else self.seek(t)

    def previous_chunk(self) -> float | None:
        t = self.model.previous_chunk_start(self.t)
        return None if t is None else self.seek(t)

    # data
    def state(self) -> RunState:
        if self._cache_t != self.t or self._cache is None:
            self._cache = self.model.state_at(self.t)
            self._cache_t = self.t
        return self._cache

    def plan_tree(self) -> dict | None:
        return self.model.plan_tree

    def chunk_meshes(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        return self.model.chunk_meshes

    def history(self, uav: str, seconds: float = HISTORY_SECONDS) -> History:
        w = self.model.window(uav, self.t - seconds, self.t)
        return History(w.t, w.reference, w.measured)


# -- live ----------------------------------------------------------------------------------------
class LiveFeed(Feed):
    """A run of the mission through a session (``groundstation.session.RunSession``).

    ``session_factory(on_phase)`` builds the session; ``plan_factory()`` (optional) plans and
    slices ahead of the start so the operator can inspect the plan first. Commands are refused
    with a reason (never raised to the screen) when there is no runner yet.

    The session runs on an event loop of its own, in its own thread: a slow frame of the screen
    must never delay a setpoint (at 5x emulator speed PX4's offboard timeout is 0.2 s of wall
    time). The console reads the runner's state through a snapshot taken once per frame and
    sends every command to the run's loop, where the runner's own code runs it.
    """

    COMMAND_TIMEOUT = 5.0  # s to wait for the run's loop to carry out a command

    def __init__(self, title: str,
                 session_factory: Callable[[Callable[[str], None]], RunningSession],
                 plan_factory: Callable[[Callable[[str], None]], Preview] | None = None,
                 fleet: Sequence[tuple[str, tuple[float, float, float], str]] = ()) -> None:
        self.title = f"LIVE {title}"
        self._session_factory = session_factory
        self._plan_factory = plan_factory
        self.session: RunningSession | None = None
        self._idle = RunState(phase="idle")
        self._plan: Plan | None = None
        self._meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._history: dict[str, deque] = {}
        self._snapshot: RunState | None = None
        self._run_loop: asyncio.AbstractEventLoop | None = None
        self.library_log = LibraryLog()
        self.summary: dict | None = None
        self.running = False
        self.schedule: list[str] = []  # the expected schedule, once planned
        for name, base, address in fleet:  # the mission's fleet, before anything connects
            self._idle.uavs[name] = UavView(name, link="not connected",
                                            mode=address or "emulator",
                                            position=(base[0], base[1], base[2]))

    # the run
    def _phase(self, message: str) -> None:
        """The session's progress callback (called on the run's thread)."""
        self._idle.phase = message.split(":")[0].split(" (")[0]
        self._idle.add_event(self._idle.vehicle_time, "info", message)

    def _progress(self, message: str) -> None:
        """Progress of planning ahead: the whole line goes to the status line; steps, not the
        beam search's every iteration, go to the event log."""
        self._idle.phase = message
        if not message.startswith("planning: cut "):
            self._idle.add_event(self._idle.vehicle_time, "info", message)

    @property
    def can_plan(self) -> bool:
        return self._plan_factory is not None

    async def plan(self) -> None:
        """Plan, slice and forecast (cached plans are reused) so that the plan view, the
        chunks and the expected schedule fill before the start."""
        if self._plan_factory is None:
            raise CommandRefused("this console cannot plan ahead; start the run")
        self._idle.phase = "planning"
        try:
            prepared = await asyncio.to_thread(self._plan_factory, self._progress)
        except UserError as exc:
            self._idle.phase = "planning failed"
            self._idle.error = exc.message
            self._idle.add_event(self._idle.vehicle_time, "error", exc.message)
            raise
        self._set_plan(prepared.plan)
        self.schedule = list(prepared.schedule_lines)
        if not self.running:
            self._idle.phase = "ready: s flies the mission"

    async def run(self) -> dict | None:
        """Run the whole session (plan, slice, emulator, flight) on its own thread and loop;
        returns its summary."""
        if self.running:
            raise CommandRefused("the run is already going")
        self.running = True
        self.session = self._session_factory(self._phase)
        try:
            self.summary = await self._fly_on_own_thread()
        except UserError as exc:
            self._idle.error = exc.message
            self._idle.add_event(self._idle.vehicle_time, "error", exc.message)
            st = self._runner_state()
            if st is not None:
                st.error = exc.message
                st.add_event(st.vehicle_time, "error", exc.message)
        except asyncio.CancelledError:
            # the console is closing while the run goes on (see wait()): still running
            raise
        except Exception:
            self._ended()
            raise
        self._ended()
        return self.summary

    def _ended(self) -> None:
        self.wait(5.0)
        self.running = False
        self._run_loop = None
        self.tick(0.0)  # the final state, even if no frame follows

    async def _fly_on_own_thread(self) -> dict:
        """``session.run()`` on a new loop in a thread of its own (not an executor thread:
        :meth:`wait` lets the console wait for the vehicles to land after the screen closed)."""
        ui_loop = asyncio.get_running_loop()
        finished: asyncio.Future = ui_loop.create_future()

        def report(result: object, exc: BaseException | None) -> None:
            if finished.done():
                return
            if exc is None:
                finished.set_result(result)
            else:
                finished.set_exception(exc)

        def fly() -> None:
            result, error = None, None
            try:
                result = asyncio.run(self._fly())
            except BaseException as exc:  # noqa: BLE001 - handed to the console's loop
                error = exc
            with contextlib.suppress(RuntimeError):  # the console has closed its loop
                ui_loop.call_soon_threadsafe(report, result, error)

        self._thread = threading.Thread(target=fly, name="mission-run")
        self._thread.start()
        return await finished

    async def _fly(self) -> dict:
        self._run_loop = asyncio.get_running_loop()
        if self.session is None:
            raise CommandRefused("no run to fly")
        return await self.session.run()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the run's thread ended (True) or ``timeout`` passed (False)."""
        thread = getattr(self, "_thread", None)
        if thread is not None:
            thread.join(timeout)
            return not thread.is_alive()
        return True

    def _set_plan(self, plan: Plan | None) -> None:
        if plan is None or plan is self._plan:
            return
        self._plan = plan
        self._meshes = load_chunk_meshes(plan)
        for c in plan.chunks:
            self._idle.chunks.setdefault(c.id, ChunkView(c.id, c.order, c.volume_m3, c.seed,
                                                         tuple(c.depends_on)))

    def _runner(self) -> RunControl | None:
        return self.session.runner if self.session is not None else None

    def _runner_state(self) -> RunState | None:
        runner = self._runner()
        return runner.state if runner is not None else None

    # data
    def state(self) -> RunState:
        if self._snapshot is None:
            self.tick(0.0)
        assert self._snapshot is not None  # tick() always takes one
        return self._snapshot

    def events(self) -> list[tuple[float, str, str]]:
        return self.state().events

    def plan_tree(self) -> dict | None:
        return getattr(self._plan, "tree", None)

    def chunk_meshes(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        return self._meshes

    def schedule_lines(self) -> list[str]:
        return self.schedule

    def tick(self, wall_dt: float) -> None:
        """Once per frame: copy the runner's state (it changes on the run's thread), note the
        library warnings in the event log, extend the plot history."""
        prepared = self.session.prepared if self.session is not None else None
        if prepared is not None:
            self._set_plan(prepared.plan)
        for level, text in self.library_log.drain():
            self._idle.add_event(self._idle.vehicle_time, level, text)
        st = self._runner_state()
        if st is None:
            self._snapshot = copy_state(self._idle, self._idle.events)
            return
        self._idle.vehicle_time = st.vehicle_time
        self._snapshot = copy_state(st, merge_events(self._idle.events, list(st.events)))
        for name, u in self._snapshot.uavs.items():
            if u.position is None:
                continue
            buf = self._history.setdefault(name, deque(maxlen=4000))
            if buf and buf[-1][0] >= st.vehicle_time:
                continue
            ref = u.reference if u.reference is not None else (np.nan,) * 3
            buf.append((st.vehicle_time, u.position, ref))

    def history(self, uav: str, seconds: float = HISTORY_SECONDS) -> History:
        since = self.state().vehicle_time - seconds
        rows = [r for r in self._history.get(uav, ()) if r[0] >= since]
        if not rows:
            return History(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
        t = np.array([r[0] for r in rows])
        return History(t, np.array([r[2] for r in rows], float),
                       np.array([r[1] for r in rows], float))

    # commands
    def _on_run_loop(self, fn: Callable[..., object], *args: object) -> object:
        """Call ``fn(*args)`` on the run's loop (the runner is not thread-safe); its result."""
        loop = self._run_loop
        if loop is None or loop.is_closed():
            raise CommandRefused("the run is not going")
        done: concurrent.futures.Future = concurrent.futures.Future()

        def job() -> None:
            try:
                done.set_result(fn(*args))
            except BaseException as exc:  # noqa: BLE001 - handed to the caller below
                done.set_exception(exc)

        try:
            loop.call_soon_threadsafe(job)
        except RuntimeError as exc:  # the loop closed between the check and the call
            raise CommandRefused("the run has just ended") from exc
        try:
            return done.result(timeout=self.COMMAND_TIMEOUT)
        except concurrent.futures.TimeoutError as exc:
            if done.done():  # the command itself raised TimeoutError
                raise
            raise CommandRefused(f"the run did not take the command within "
                                 f"{self.COMMAND_TIMEOUT:g} s") from exc

    def _need_runner(self) -> RunControl:
        runner = self._runner()
        if runner is None or not runner.vehicles():
            raise CommandRefused("no vehicles connected yet")
        return runner

    def _need_uav(self, name: str) -> RunControl:
        runner = self._need_runner()
        if name not in runner.vehicles():
            raise CommandRefused(f"no UAV named {name}")
        return runner

    def pause(self, name: str) -> str:
        self._on_run_loop(self._need_uav(name).pause, name)
        return f"{name}: paused (finishes its chunk, takes no new one)"

    def resume(self, name: str) -> str:
        self._on_run_loop(self._need_uav(name).resume, name)
        return f"{name}: resumed"

    def pause_all(self) -> str:
        runner = self._need_runner()
        for name in runner.vehicles():
            self._on_run_loop(runner.pause, name)
        return "all UAVs paused"

    def resume_all(self) -> str:
        runner = self._need_runner()
        for name in runner.vehicles():
            self._on_run_loop(runner.resume, name)
        return "all UAVs resumed"

    def return_to_base(self, name: str) -> str:
        self._on_run_loop(self._need_uav(name).return_to_base, name)
        return f"{name}: returning to base at the end of its layer"

    def return_all(self) -> str:
        runner = self._need_runner()
        for name in runner.vehicles():
            self._on_run_loop(runner.return_to_base, name)
        return "all UAVs return to base"

    def land(self, reason: str = "operator: land") -> str:
        if self.session is None or not self.running:
            raise CommandRefused("nothing is flying")
        self._on_run_loop(self.session.request_stop, reason)
        return "stopping the print: extruders off, every UAV home and landed"

    def emergency_stop(self) -> str:
        names = self._on_run_loop(self._need_runner().emergency_stop)
        listed = ", ".join(names) if isinstance(names, list | tuple) and names else "every vehicle"
        return f"EMERGENCY STOP: extruders off, landing where they are: {listed}"

    def vehicles(self) -> list[str]:
        return list(self.state().uavs)


def copy_state(st: RunState, events: list[tuple[float, str, str]]) -> RunState:
    """A shallow copy of a state another thread keeps changing, safe to iterate for a frame."""
    uavs = dict(sorted(dict(st.uavs).items(), key=lambda kv: name_order(kv[0])))
    return RunState(phase=st.phase, vehicle_time=st.vehicle_time, uavs=uavs,
                    chunks=dict(st.chunks), events=events, markers=st.markers,
                    deposits=list(st.deposits), error=st.error, preflight=dict(st.preflight))


def name_order(name: str) -> tuple:
    """Sort key putting uav2 before uav10 (the runner lists UAVs in the order they connected)."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name))


def merge_events(*lists: list[tuple[float, str, str]]) -> list[tuple[float, str, str]]:
    """Events of several sources in time order (stable: same-time events keep their order)."""
    return sorted((e for lst in lists for e in lst), key=lambda e: e[0])


def load_chunk_meshes(plan: Plan | None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Vertices and faces of every chunk of a plan, read from its STL files (missing: skipped)."""
    import trimesh

    out = {}
    for c in getattr(plan, "chunks", ()):
        path = Path(c.mesh_path)
        if not path.is_file():
            continue
        with contextlib.suppress(ValueError, OSError):
            mesh: Any = trimesh.load(path, force="mesh")  # a Trimesh (force)
            out[c.id] = (np.asarray(mesh.vertices, float), np.asarray(mesh.faces, int))
    return out
