"""``groundstation estop [RUN_DIR]``: emergency stop of a running print from another terminal.

The running ground station is asked first (a request file and SIGUSR1): it switches the
extruders off and lands every vehicle in place over its own links, and writes back what each
vehicle answered. Its MAVLink ports stay its own: taking them would make it lose its links in
the middle of the stop. Only when no ground station runs (``--force``), or it does not answer
within ``--timeout``, is every vehicle sent extruder-off and land over MAVLink directly. One
line per vehicle says whether it acknowledged.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from ..errors import UserError
from ..fleet.link.estop_marker import (
    LiveRun,
    find_live,
    read_live,
    request_estop,
    stale_error,
    wait_estop_answer,
)
from ..fleet.link.mavlink_estop import STOP_COMMANDS, StopResult, stop_vehicles
from ..mission import Mission, load_mission
from ..mission.schema import SecuritySettings

NAME = "estop"
HELP = "emergency stop of a running print: extruders off, every UAV lands where it is"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", nargs="?", type=Path,
                        help="the run folder (default: the newest flying run under --runs)")
    parser.add_argument("--mission", type=Path,
                        help="mission file whose [security] key signs the commands (default: "
                             "the mission the run recorded; or AERIAL_PRINT_SIGNING_KEY)")
    parser.add_argument("--runs", type=Path,
                        help="where run folders are (default: the mission's run.out_dir, "
                             "else ./runs)")
    parser.add_argument("--timeout", type=float, default=3.0,
                        help="seconds to wait for the vehicles' acks (default 3)")
    parser.add_argument("--force", action="store_true",
                        help="send the MAVLink stop even when the run's ground station is gone")


def run(args: argparse.Namespace) -> int:
    if not args.timeout > 0:
        raise UserError(f"--timeout: must be > 0, got {args.timeout}")
    mission = load_mission(args.mission) if args.mission else None
    live = _locate(args, mission)
    ok = True
    if live.alive():
        answers = _through_ground_station(live, args.timeout)
        if answers is not None:
            for r in answers:
                print(r.line())
            return 0 if all(r.acked for r in answers) else 1
        print(f"ground station (pid {live.pid}) gave no answer in {args.timeout:g} s; "
              "stopping the vehicles directly")
    elif args.force:
        print(f"ground station (pid {live.pid}) is not running; stopping the vehicles directly")
    else:
        raise stale_error(live)
    key = None
    if live.signing:
        key, problem = _signing_key(live, mission)
        if problem:
            print(f"warning: {problem}; commands go out unsigned and will be ignored",
                  file=sys.stderr)
            ok = False
    results = stop_vehicles(live.vehicles, key=key, timeout=args.timeout)
    for r in results:
        print(r.line())
    return 0 if ok and all(r.acked for r in results) else 1


def _through_ground_station(live: LiveRun, timeout: float) -> list[StopResult] | None:
    """Ask the running ground station to stop its fleet and report its vehicles' answers:
    it holds their MAVLink ports, and taking them from it would make it lose its links in
    the middle of the stop. None when it did not answer (then the vehicles are stopped
    directly)."""
    token = request_estop(live.run_dir)
    try:
        os.kill(live.pid, signal.SIGUSR1)
    except OSError as exc:  # it ended a moment ago
        print(f"ground station (pid {live.pid}): cannot signal it ({exc.strerror})")
        return None
    print(f"ground station (pid {live.pid}): emergency stop signalled")
    answers = wait_estop_answer(live.run_dir, token, timeout)
    if answers is None:
        return None
    results = []
    for a in answers:
        r = StopResult(str(a.get("name")), "", note="through the ground station")
        for command, what in STOP_COMMANDS.items():
            r.answers[command] = str(a.get(what, "no answer"))
        results.append(r)
    return results


def _locate(args: argparse.Namespace, mission: Mission | None) -> LiveRun:
    if args.run_dir is not None:
        return read_live(args.run_dir)
    root = args.runs or (mission.run.out_dir if mission is not None else Path("runs"))
    return find_live(root, allow_stale=args.force)


def _signing_key(live: LiveRun, mission: Mission | None) -> tuple[bytes | None, str]:
    """The run's key from --mission, the recorded mission file, or the environment."""
    try:
        if mission is None and live.mission is not None and live.mission.is_file():
            mission = load_mission(live.mission)
        security = mission.security if mission is not None else SecuritySettings()
        key = security.signing_key()
    except UserError as exc:
        return None, f"no signing key: {exc.message}"
    if key is None:
        return None, ("the run signs MAVLink but no key was found (pass --mission, or set "
                      "AERIAL_PRINT_SIGNING_KEY)")
    return key, ""
