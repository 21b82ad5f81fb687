"""``kill -9`` of the ground station mid-print, then ``groundstation run --resume RUN_DIR``.

The killed run's log must open with everything that was flushed, and the resumed run must
finish the print without printing a finished chunk again (slow test, about a minute).
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from demo_mission import write_demo

from groundstation.errors import MissionError
from groundstation.mission import load_mission
from groundstation.recording import read_log
from groundstation.recording.replay import open_replay
from groundstation.session import RunSession

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _log_state(run_dir: Path) -> tuple[set[int], int]:
    """(chunks done, newest log time in ns) of a run's log as flushed so far."""
    try:
        log = read_log(run_dir / "run.mcap")
    except Exception:  # noqa: BLE001 - not written yet
        return set(), 0
    done = {int(m.payload["chunk"]) for m in log.on("/chunks/lifecycle")
            if m.payload["event"] == "done"}
    return done, max((m.log_time_ns for m in log.messages), default=0)


def _running(pattern: str) -> bool:
    found = subprocess.run(["pgrep", "-f", pattern], capture_output=True)
    return found.returncode == 0


def test_a_killed_run_keeps_its_log_and_resumes_without_reprinting(tmp_path: Path) -> None:
    mission_path = write_demo(tmp_path, name="demo.toml")
    out = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "groundstation", "run", str(mission_path),
                             "--out", str(out), "--quiet"], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    run_dir, seen_ns, done = None, 0, set()
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(1.0)
            dirs = [d for d in out.glob("*-quick_demo") if d.is_dir()]
            if not dirs:
                continue
            run_dir = dirs[0]
            done, seen_ns = _log_state(run_dir)
            if done:  # a chunk is finished and the next one is under way: kill it now
                break
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the ground station and its emulator
        proc.wait(timeout=10)
    assert run_dir is not None and done, proc.stderr.read().decode()[-2000:]
    # its emulator (own session, so the kill did not reach it) notices and stops by itself:
    # vehicles of a dead run must not stream into the next run's ports
    config = str(run_dir / "sitl_config.json")
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and _running(config):
        time.sleep(0.25)
    assert not _running(config), "the emulator outlived its ground station"

    log = read_log(run_dir / "run.mcap")
    assert not log.complete and "not closed" in log.loss_note()
    assert max(m.log_time_ns for m in log.messages) >= seen_ns  # nothing flushed was lost
    replay = open_replay(run_dir / "run.mcap")  # the console's replay opens it too
    assert not replay.complete and replay.loss_note
    assert set(replay.uav_names) == {"uav1", "uav2"}
    at_end = replay.state_at(replay.t_end)  # the cut-short log shows what was printed
    assert {cid for cid, c in at_end.chunks.items() if c.status == "done"} == done
    assert not (run_dir / "summary.json").exists()

    # a different plan cannot resume it
    other = tmp_path / "other.toml"
    other.write_text(mission_path.read_text().replace("normals = 32", "normals = 24"))
    with pytest.raises(MissionError, match="planned from another mesh"):
        asyncio.run(RunSession(load_mission(other), out_root=out, resume_from=run_dir).run())

    session = RunSession(load_mission(mission_path), out_root=out, resume_from=run_dir)
    s = asyncio.run(session.run())
    assert s["completed"], s["errors"]
    assert s["resumed_from"]["done_before"] == sorted(done)
    for c in s["chunks"]:
        if c["chunk"] in done:
            assert c["sorties"] == []  # never printed again
        else:
            assert c["sorties"], c
    cont = {int(k): v for k, v in s["resumed_from"]["continued_at_layer"].items()}
    for c in s["chunks"]:
        if c["chunk"] in cont:
            assert c["sorties"][0]["start_layer"] == cont[c["chunk"]]
