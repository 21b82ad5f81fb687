"""``live.json``: what a flying run leaves in its folder so that ``groundstation estop`` finds it.

Why a file: the operator must be able to stop a run from another terminal, and that terminal
needs to know which process to signal and on which MAVLink ports the vehicles talk. The file
holds no secret (the signing key stays in its own file; only *whether* the run signs is
noted), so it can be as readable as the rest of the run folder. It is written when the fleet is
about to fly and removed when the run ends; a file whose process is gone is *stale* (a crash or
``kill -9``), recognised by the process id and its start time, so a reused pid is not signalled.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ...errors import FleetError
from ...mission import Mission

LIVE_FILE = "live.json"
FORMAT = "aerial-print live run 1"


class NoLiveRunError(FleetError):
    """No flying run was found (no live.json, or an unreadable one)."""

    exit_code = 13


class StaleLiveRunError(NoLiveRunError):
    """A live.json whose ground station is no longer running."""

    exit_code = 14


@dataclass(frozen=True)
class LiveVehicle:
    """One vehicle as the ground station reaches it."""

    name: str
    address: str  # the ground station's MAVLink address for it, e.g. udpin://127.0.0.1:14540


@dataclass(frozen=True)
class LiveRun:
    """The contents of one live.json."""

    path: Path
    pid: int
    pid_start: int | None  # the process's start time (clock ticks since boot), if known
    vehicles: list[LiveVehicle]
    signing: bool
    mission: Path | None
    started: float  # wall time the file was written (s since the epoch)

    @property
    def run_dir(self) -> Path:
        return self.path.parent

    def alive(self) -> bool:
        """True when the ground station that wrote this file is still running."""
        return process_alive(self.pid, self.pid_start)


def process_start_time(pid: int) -> int | None:
    """The start time of process ``pid`` in clock ticks since boot (Linux); None if unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) "
    try:
        return int(fields[19])  # field 22 of proc(5)
    except (IndexError, ValueError):
        return None


def process_alive(pid: int, start: int | None = None) -> bool:
    """True when ``pid`` runs and, if ``start`` is given, is the process that started then."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return False  # someone else's process: not our ground station
    if start is None:
        return True
    now = process_start_time(pid)
    return now is None or now == start


def write_live(run_dir: Path, mission: Mission, addresses: Sequence[str],
               pid: int | None = None) -> Path:
    """Write ``run_dir/live.json`` for the fleet about to fly; ``addresses[i]`` is UAV i's.

    Called by the run just before take-off; :func:`remove_live` when it ends. Written
    atomically, so ``estop`` never reads half a file.
    """
    uavs = mission.fleet.uavs
    if len(addresses) != len(uavs):
        raise ValueError(f"{len(addresses)} addresses for {len(uavs)} UAVs")
    pid = os.getpid() if pid is None else pid
    data = {
        "format": FORMAT,
        "pid": pid,
        "pid_start": process_start_time(pid),
        "started": time.time(),
        "mission": str(mission.source) if mission.source else None,
        "signing": mission.security.signing_key() is not None,
        "vehicles": [{"name": u.name, "address": a} for u, a in zip(uavs, addresses)],
    }
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / LIVE_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)
    return path


def remove_live(run_dir: Path) -> None:
    """Remove ``run_dir/live.json`` (no error when it is already gone)."""
    with contextlib.suppress(FileNotFoundError):
        (Path(run_dir) / LIVE_FILE).unlink()


def read_live(where: Path) -> LiveRun:
    """The live.json of run folder ``where`` (or the file itself); NoLiveRunError if none."""
    where = Path(where)
    path = where / LIVE_FILE if where.is_dir() or not where.suffix else where
    if not path.is_file():
        if not path.parent.is_dir():
            raise NoLiveRunError(f"no such run folder: {path.parent}")
        raise NoLiveRunError(f"{path.parent}: no {LIVE_FILE}, so no ground station is flying "
                             "this run (it has ended, or has not taken off yet)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("format") != FORMAT:
            raise ValueError("not a live-run file")
        vehicles = [LiveVehicle(str(v["name"]), str(v["address"])) for v in data["vehicles"]]
        pid_start = data.get("pid_start")
        mission = data.get("mission")
        return LiveRun(path=path, pid=int(data["pid"]),
                       pid_start=None if pid_start is None else int(pid_start),
                       vehicles=vehicles, signing=bool(data["signing"]),
                       mission=Path(mission) if mission else None,
                       started=float(data.get("started", 0.0)))
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise NoLiveRunError(f"{path}: not a readable {LIVE_FILE} ({exc})") from None


def find_live(runs_root: Path, allow_stale: bool = False) -> LiveRun:
    """The newest run under ``runs_root`` whose ground station is flying.

    Raises :class:`StaleLiveRunError` when only stale files are found (unless
    ``allow_stale``, which returns the newest of them) and :class:`NoLiveRunError` when none.
    """
    runs_root = Path(runs_root)
    files = sorted(runs_root.glob(f"*/{LIVE_FILE}"), key=_mtime, reverse=True)
    if not files:
        raise NoLiveRunError(f"no flying run found: no {runs_root}/*/{LIVE_FILE} "
                             "(give the run folder, or --runs DIR)")
    runs = []
    for path in files:
        with contextlib.suppress(NoLiveRunError):
            runs.append(read_live(path))
    for run in runs:
        if run.alive():
            return run
    if not runs:
        raise NoLiveRunError(f"no readable {LIVE_FILE} under {runs_root}")
    if allow_stale:
        return runs[0]
    raise stale_error(runs[0])


def stale_error(run: LiveRun) -> StaleLiveRunError:
    """The error for a live.json whose ground station is gone."""
    return StaleLiveRunError(
        f"{run.path} is stale: ground station pid {run.pid} is no longer running (it ended "
        "without cleaning up: a crash or kill -9). Its vehicles fall back to their own "
        "offboard-loss failsafe; `groundstation estop --force` sends them the stop anyway")


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return 0.0


# -- emergency stop through the running ground station --------------------------------------------
# ``groundstation estop`` must not take the running ground station's MAVLink ports (it would
# make the ground station declare its links lost in the middle of the stop): it writes a
# request, signals the ground station, and reads the vehicles' answers the ground station
# writes back. The files are in the run folder, next to live.json, and hold no secret.
ESTOP_REQUEST = "estop.request"
ESTOP_ANSWER = "estop.answer.json"


def request_estop(run_dir: Path) -> str:
    """Leave a fresh request (a random token) for the ground station; returns the token."""
    token = secrets.token_hex(8)
    path = Path(run_dir) / ESTOP_REQUEST
    tmp = path.with_suffix(".tmp")
    tmp.write_text(token + "\n")
    os.replace(tmp, path)
    return token


def read_estop_request(run_dir: Path) -> str | None:
    """The token of the pending request, if ``groundstation estop`` left one."""
    try:
        return (Path(run_dir) / ESTOP_REQUEST).read_text().strip() or None
    except OSError:
        return None


def write_estop_answer(run_dir: Path, token: str | None, vehicles: list[dict]) -> Path:
    """The ground station's answer: per vehicle ``{"name", "extruder off", "land"}``, each
    "acked" or why not."""
    path = Path(run_dir) / ESTOP_ANSWER
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"token": token, "vehicles": vehicles}, indent=2) + "\n")
    os.replace(tmp, path)
    return path


def wait_estop_answer(run_dir: Path, token: str, timeout: float) -> list[dict] | None:
    """The vehicles' answers to request ``token``, or None when none came within ``timeout``."""
    path = Path(run_dir) / ESTOP_ANSWER
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError, ValueError, TypeError):
            data = json.loads(path.read_text())
            if data.get("token") == token:
                return list(data["vehicles"])
        time.sleep(0.05)
    return None
