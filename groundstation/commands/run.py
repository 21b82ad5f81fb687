"""``groundstation run MISSION``: the main job, a full (emulated) print of a mission, headless."""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
from collections.abc import Callable
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)

from ..fleet.run.outcome import exit_code
from ..mission import load_mission
from ..recording.live import live_args, open_live
from ..session import RunSession

NAME = "run"
HELP = ("plan, slice and print a mission with the emulated (or real) fleet, logging to runs/; "
        "exit code 0: every chunk printed without error, 10: printed with errors, 11: aborted")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", help="mission TOML file")
    parser.add_argument("--out", type=Path, help="folder for runs and plan cache "
                                                 "(default: the mission's run.out_dir)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR",
                        help="carry on an interrupted run: chunks it finished are not printed "
                             "again, the one it was printing goes on at its layer")
    live_args(parser)


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    console = Console(stderr=True)
    live = open_live(args, lambda msg: console.print(f"[bold]>[/] {msg}"))
    session = RunSession(mission, out_root=args.out,
                         on_phase=lambda msg: console.print(f"[bold]>[/] {msg}"),
                         resume_from=args.resume, live=live)
    release = _route_mavsdk_log(session.run_dir / "mavsdk.log", console)
    try:
        summary = asyncio.run(_fly(session, console, args.quiet))
    finally:
        release()
        if live is not None:
            live.stop()
    console.print(f"run folder: {session.run_dir}")
    done, total = summary["chunks_done"], summary["chunks_total"]
    tip = summary["tracking"]["extruder_tip"]
    if tip:
        p95 = ", ".join(f"{a} {100 * tip[a]['p95']:.1f}" for a in "xyz")
        console.print(f"extruder-tip p95 error (cm): {p95}")
    rt = summary.get("realtime_factor")
    console.print(f"{done}/{total} chunks printed, {summary['markers']} markers, "
                  f"real-time factor {rt:.1f}x" if rt else f"{done}/{total} chunks printed")
    for err in summary["errors"]:
        console.print(f"[red]error:[/] {err}")
    code = exit_code(summary)
    console.print(f"outcome: {summary.get('outcome')} (exit code {code})")
    return code


def _route_mavsdk_log(path: Path, console: Console) -> Callable[[], None]:
    """MAVSDK's own log lines go to ``path`` (warnings and errors also to the terminal), so
    they do not tear the progress bars; the vehicles' messages are in the run's event log."""
    try:
        from mavsdk import logging as mavsdk_logging
    except ImportError:
        return lambda: None
    levels = ("debug", "info", "warning", "error")
    state: dict = {"file": None}

    def on_line(level: int, message: str, _file: str | None, _line: int) -> bool:
        name = levels[min(max(int(level), 0), len(levels) - 1)]
        if state["file"] is None:
            path.parent.mkdir(parents=True, exist_ok=True)
            state["file"] = open(path, "a", buffering=1)  # noqa: SIM115 - closed in release
        state["file"].write(f"{name}: {message}\n")
        if name in ("warning", "error"):
            console.print(f"[yellow]MAVSDK {name}:[/] {message}")
        return True  # handled: MAVSDK does not print it

    mavsdk_logging.log_subscribe(on_line)

    def release() -> None:
        mavsdk_logging.log_unsubscribe()
        if state["file"] is not None:
            state["file"].close()

    return release


async def _fly(session: RunSession, console: Console, quiet: bool) -> dict:
    # MAVSDK delivers telemetry on its own thread, which needs the GIL for every sample: a short
    # switch interval keeps it from queueing behind a control step (CPython's default is 5 ms)
    sys.setswitchinterval(0.0001)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, session.request_stop, f"signal {sig.name}")
    loop.add_signal_handler(signal.SIGUSR1, emergency_stop, session, console)
    task = asyncio.create_task(session.run())
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=console,
                  disable=quiet, transient=False) as bar:
        chunks_bar = None
        uav_bars: dict[str, TaskID] = {}
        while not task.done():
            await asyncio.wait({task}, timeout=0.5)
            runner = session.runner
            if runner is None:
                continue
            state = runner.state
            if chunks_bar is None and state.chunks:
                chunks_bar = bar.add_task("chunks", total=len(state.chunks), info="")
            if chunks_bar is not None:
                bar.update(chunks_bar, completed=state.chunks_done,
                           info=f"t={state.vehicle_time:.0f} s, {state.markers} markers")
            for name, u in state.uavs.items():
                if name not in uav_bars:
                    uav_bars[name] = bar.add_task(f"  {name}", total=1, info="")
                view = state.chunks.get(u.chunk) if u.chunk is not None else None
                info = f"{u.state:<9} batt {u.battery:.0%}" if u.battery == u.battery else u.state
                if view is not None:
                    info += f"  chunk {view.id} layer {u.layer}"
                bar.update(uav_bars[name], completed=1 if u.state == "inactive" else 0,
                           info=info)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
        loop.remove_signal_handler(sig)
    return task.result()


def emergency_stop(session: RunSession, console: Console) -> None:
    """SIGUSR1 (sent by ``groundstation estop``): extruders off, every UAV lands in place.

    Before the fleet flies there is nothing to land: the run is stopped before take-off.
    """
    console.print("[bold red]EMERGENCY STOP[/] requested (SIGUSR1)")
    session.emergency_stop()
