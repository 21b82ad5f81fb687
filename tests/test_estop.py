"""``groundstation estop`` against a flying emulated vehicle (the emulator as a subprocess).

A VehicleLink flies the vehicle (armed, taken off, extruding) as the ground station would; a
stand-in ground-station process holds the pid in live.json and records the SIGUSR1 it gets;
``groundstation estop`` runs as its own process, as the operator would run it.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_security_support import mission_text, signed_mission, write_mission

from groundstation.fleet.link.emulator_process import EmulatorProcess
from groundstation.fleet.link.estop_marker import (
    LIVE_FILE,
    NoLiveRunError,
    StaleLiveRunError,
    find_live,
    read_live,
    remove_live,
    write_live,
)
from groundstation.fleet.link.vehicle_link import VehicleLink

GROUNDSTATION = Path(sys.executable).parent / "groundstation"
# stands in for `groundstation run`: notes the emergency-stop signal in a file
STAND_IN = ("import signal, sys, time\n"
            "signal.signal(signal.SIGUSR1, lambda *a: open(sys.argv[1], 'w').write('estop'))\n"
            "time.sleep(60)\n")


async def _until(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.05)


async def _fly_and_extrude(link: VehicleLink) -> None:
    await link.connect(timeout=20.0)
    await link.arm()
    await link.takeoff()
    await _until(lambda: link.latest is not None and link.latest.position[2] > 1.0, 30.0,
                 "the take-off")
    await link.set_extruder(True)
    await _until(lambda: link.status.extruder_on, 10.0, "the extruder on")


async def _estop(*args: str, cwd: Path) -> tuple[int, str, str]:
    proc = await asyncio.create_subprocess_exec(
        str(GROUNDSTATION), "estop", *args, cwd=cwd,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 60.0)
    return proc.returncode, out.decode(), err.decode()


def _stand_in(marker: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", STAND_IN, str(marker)])
    time.sleep(0.3)  # its handler is installed
    return proc


def _estop_lands_the_vehicle(mission, tmp_path: Path, unsigned_first: bool) -> None:
    run_dir = tmp_path / "runs" / "20260101-000000-test"
    marker = tmp_path / "signalled"

    async def scenario() -> None:
        with EmulatorProcess(mission, run_dir) as emulator:
            link = VehicleLink.for_mission(mission, 0, emulator.addresses()[0])
            stand_in = _stand_in(marker)
            try:
                await _fly_and_extrude(link)
                write_live(run_dir, mission, emulator.addresses(), pid=stand_in.pid)
                if unsigned_first:  # an estop without the key is ignored by a signing vehicle
                    live = json.loads((run_dir / LIVE_FILE).read_text())
                    (run_dir / LIVE_FILE).write_text(json.dumps({**live, "mission": None}))
                    code, out, err = await _estop(str(run_dir), "--timeout", "1.5",
                                                  cwd=tmp_path)
                    assert code == 1, out + err
                    assert "uav1: extruder off no answer, land no answer" in out
                    assert "no key was found" in err
                    await asyncio.sleep(0.5)
                    assert link.status.extruder_on and link.latest.position[2] > 1.0
                    write_live(run_dir, mission, emulator.addresses(), pid=stand_in.pid)
                # default: the newest flying run under ./runs
                code, out, err = await _estop(cwd=tmp_path)
                assert code == 0, out + err
                assert f"pid {stand_in.pid}): emergency stop signalled" in out
                assert "uav1: extruder off acked, land acked" in out
                assert "Traceback" not in err
                await _until(lambda: not link.status.extruder_on, 5.0, "the extruder off")
                await _until(lambda: link.status.flight_mode == "LAND", 5.0, "Land mode")
                await _until(lambda: not link.status.in_air, 40.0, "the landing")
                assert link.latest.position[2] < 0.1
                assert marker.read_text() == "estop"
            finally:
                stand_in.kill()
                stand_in.wait()
                await link.close()

    asyncio.run(asyncio.wait_for(scenario(), 150.0))


def test_estop_switches_the_extruder_off_and_lands_the_vehicle(tmp_path):
    mission = write_mission(tmp_path, mission_text(speed=4.0))
    _estop_lands_the_vehicle(mission, tmp_path, unsigned_first=False)


def test_estop_of_a_signed_run_signs_with_the_mission_key(tmp_path):
    _estop_lands_the_vehicle(signed_mission(tmp_path, speed=4.0), tmp_path, unsigned_first=True)


def test_missing_and_stale_live_files_are_clear_errors(tmp_path, monkeypatch, capsys):
    from groundstation.cli import main

    mission = write_mission(tmp_path, mission_text())
    runs = tmp_path / "runs"
    runs.mkdir()
    monkeypatch.chdir(tmp_path)
    assert main(["estop"]) == NoLiveRunError.exit_code
    assert "no flying run found" in capsys.readouterr().err
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    write_live(runs / "old-run", mission, ["udpin://127.0.0.1:9"], pid=gone.pid)
    assert main(["estop", str(runs / "old-run")]) == StaleLiveRunError.exit_code
    err = capsys.readouterr().err
    assert "is stale" in err and "--force" in err
    remove_live(runs / "old-run")
    assert main(["estop", str(runs / "old-run")]) == NoLiveRunError.exit_code
    assert f"no {LIVE_FILE}" in capsys.readouterr().err
    # the real command line: the same message, an exit code and no traceback
    write_live(runs / "old-run", mission, ["udpin://127.0.0.1:9"], pid=gone.pid)
    result = subprocess.run([str(GROUNDSTATION), "estop"], cwd=tmp_path, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == StaleLiveRunError.exit_code, result.stderr
    assert "is stale" in result.stderr and "Traceback" not in result.stderr


def test_live_files_hold_no_key_and_a_reused_pid_is_not_the_ground_station(tmp_path):
    mission = signed_mission(tmp_path)
    path = write_live(tmp_path / "run", mission, ["udpin://127.0.0.1:14540"])
    text = path.read_text()
    key_hex = mission.security.signing_key().hex()
    assert key_hex not in text.lower()
    live = read_live(tmp_path / "run")
    assert live.signing and live.alive() and live.vehicles[0].name == "uav1"
    reused = json.loads(text)
    reused["pid_start"] = (reused["pid_start"] or 0) + 1  # same pid, another process
    path.write_text(json.dumps(reused))
    assert not read_live(path).alive()
    with pytest.raises(StaleLiveRunError):
        find_live(tmp_path)
    assert find_live(tmp_path, allow_stale=True).path == path
    path.write_text("{not json")
    with pytest.raises(NoLiveRunError, match="not a readable"):
        read_live(path)


def test_sigusr1_in_run_calls_the_emergency_stop():
    from groundstation.commands.run import emergency_stop

    class Console:
        def print(self, *_a: object) -> None:
            pass

    class Runner:
        stopped = 0

        def emergency_stop(self) -> None:
            self.stopped += 1

    class Session:
        runner = None
        reason = ""

        def request_stop(self, reason: str) -> None:
            self.reason = reason

    session = Session()
    emergency_stop(session, Console())
    assert "before take-off" in session.reason  # nothing flies yet: the run just stops
    session.runner = Runner()
    emergency_stop(session, Console())
    assert session.runner.stopped == 1
