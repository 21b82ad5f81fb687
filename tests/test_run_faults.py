"""The runner's reactions to faults, against the real emulator: a lost link, a geofence breach.

Each test flies a variant of the quick-demo mission with a fault from the mission's ``[faults]``
section or a tight ``[run]`` geofence (slow tests, half a minute to a minute each).
"""

from __future__ import annotations

import asyncio
import math
import secrets
from pathlib import Path

import pytest
from demo_mission import write_demo

from groundstation.fleet.run.outcome import exit_code
from groundstation.mission import load_mission
from groundstation.recording import read_log
from groundstation.session import RunSession

pytestmark = pytest.mark.slow


def _events(summary: dict) -> list[str]:
    log = read_log(Path(summary["run_dir"]) / "run.mcap")
    return [m.payload.message for m in log.on("/events")]


def test_a_lost_link_pauses_the_chunk_and_the_print_resumes_at_that_layer(tmp_path: Path) -> None:
    # uav1 is printing the first chunk at t = 35 s; its link drops for 8 s (0.8 s of wall time)
    path = write_demo(tmp_path, '[[faults.vehicle]]\nuav = "uav1"\nlink_drop_at = 35.0\n'
                                 "link_drop_duration = 8.0\n",
                      run_extra="handover_after = 20.0\n")
    session = RunSession(load_mission(path), out_root=tmp_path / "runs")
    s = asyncio.run(session.run())
    assert s["completed"], s["errors"]
    # every chunk printed, but not without error: exit code 10, not 0 (fleet/run/outcome.py)
    assert s["outcome"] == "completed_with_errors" and exit_code(s) == 10
    links = [e for e in s["links"] if e["uav"] == "uav1"]
    assert [e["event"] for e in links][:2] == ["lost", "recovered"]
    assert 30.0 < links[0]["t"] < 50.0
    events = _events(s)
    assert any("uav1: LINK LOST" in m and "extruder state unknown" in m for m in events)
    assert any("paused at layer" in m and "kept for uav1" in m for m in events)
    # the interrupted chunk was finished from the layer it stopped at: none skipped
    slices = {sl.chunk_id: sl for sl in session.prepared.slices.slices}
    resumed = [c for c in s["chunks"] if len(c["sorties"]) > 1]
    assert resumed, "no chunk was interrupted"
    for c in resumed:
        sorties, layers = c["sorties"], slices[c["chunk"]].path.layers()
        assert sorties[0]["uav"] == "uav1" and sorties[0].get("failed")
        for a, b in zip(sorties, sorties[1:]):
            assert b["start_layer"] == a["end_layer"]
        assert sorties[-1]["end_layer"] == layers[-1] + 1
    log = read_log(Path(s["run_dir"]) / "run.mcap")
    extruder = [m.payload["extruder"] for m in log.on("/uav/uav1/status")]
    assert "unknown" in extruder  # recorded as unknown while the link was down


def test_leaving_the_geofence_holds_then_returns_the_uav_to_its_base(tmp_path: Path) -> None:
    # the ceiling is below the transit altitudes: each UAV breaches the fence on its first
    # climb, and is out of the print after it (the run ends without printing). The links are
    # signed (MAVLink 2 signing through the bridge) and the key must appear in no output.
    key = secrets.token_hex(32)
    key_file = tmp_path / "mission.key"
    key_file.write_text(key + "\n")
    key_file.chmod(0o600)
    path = write_demo(tmp_path, '[security]\nsigning_key_file = "mission.key"\n',
                      run_extra="geofence_min = [-4.0, -4.0, -1.0]\n"
                                "geofence_max = [4.0, 4.0, 1.6]\n")
    mission = load_mission(path)
    assert mission.security.signing_key() == bytes.fromhex(key)
    session = RunSession(mission, out_root=tmp_path / "runs")
    s = asyncio.run(session.run())
    events = _events(s)
    breaches = [m for m in events if "GEOFENCE breach" in m]
    assert breaches, events[-20:]
    assert any("holding after the geofence breach" in m for m in events)
    log = read_log(Path(s["run_dir"]) / "run.mcap")
    name = breaches[0].split(":")[0]
    state = log.on(f"/uav/{name}/state")[-1].payload
    base = next(u.base for u in mission.fleet.uavs if u.name == name)
    assert state["p"][2] < 0.1  # landed ...
    assert math.dist(state["p"][:2], base[:2]) < 0.5  # ... back on its pad
    assert log.on(f"/uav/{name}/status")[-1].payload["armed"] is False
    assert not s["completed"]
    assert any("geofence" in e for e in s["errors"])
    # signed all the way (commands were acknowledged, telemetry accepted), key nowhere
    for f in Path(s["run_dir"]).rglob("*"):
        if f.is_file():
            data = f.read_bytes()
            assert key.encode() not in data and bytes.fromhex(key) not in data, f


def test_a_lossy_jittery_network_in_strict_lockstep_never_stalls_the_clock(
        tmp_path: Path) -> None:
    # 5 % loss both ways and up to 50 ms of jitter, strict lockstep (the default): the clock
    # never waits for an answer the network holds back, so no lockstep wait gives up (before,
    # the run stalled at t = 0). A sortie may still fail and be recovered (a setpoint late on
    # a busy machine trips the pilot's watchdog, as it should): every chunk gets printed.
    path = write_demo(tmp_path, "[faults]\nloss_to_vehicle_percent = 5.0\n"
                                 "loss_from_vehicle_percent = 5.0\njitter = 0.05\n")
    session = RunSession(load_mission(path), out_root=tmp_path / "runs")
    s = asyncio.run(session.run())
    sitl_log = (Path(s["run_dir"]) / "sitl.log").read_text()
    assert "gave up 0 time(s)" in sitl_log, sitl_log[-400:]
    assert s["completed"], s["errors"]
    assert all(u["odometry_lost"] > 0 for u in s["uavs"].values())  # the faults were on
