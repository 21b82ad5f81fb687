"""End to end: the quick-demo mission printed by two emulated UAVs over real MAVLink/MAVSDK.

One real run (planner, slicer, the emulator as a separate process, MAVSDK links, NMPC, MCAP)
is shared by the assertions below; a second run is interrupted with SIGINT. These are the slow
tests of the suite (about a minute of wall time each).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from demo_mission import write_demo

from groundstation.fleet.run.outcome import exit_code
from groundstation.mission import load_mission
from groundstation.planning import read_plan
from groundstation.recording import read_log
from groundstation.recording.replay import open_replay
from groundstation.reporting.repeatability import compare_runs
from groundstation.session import RunSession

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "missions" / "quick_demo.toml"

pytestmark = pytest.mark.slow
sys.path.insert(0, str(ROOT / "scripts"))
from burners import burners  # noqa: E402


def _fast_demo(folder: Path) -> Path:
    """The quick demo at the tests' pace (tests/demo_mission.py): in strict lockstep the speed
    only sets the pace (the print is the same), and CI's time is short."""
    return write_demo(folder, name="quick_demo.toml")


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> RunSession:
    out = tmp_path_factory.mktemp("runs")
    session = RunSession(load_mission(_fast_demo(out)), out_root=out)
    asyncio.run(session.run())
    return session


def test_every_chunk_is_printed_in_print_order(demo_run: RunSession) -> None:
    s = demo_run.summary
    assert s["completed"], s["errors"]
    assert s["chunks_done"] == s["chunks_total"] == len(demo_run.prepared.plan.chunks)
    plan = demo_run.prepared.plan
    started = sorted((c for c in s["chunks"]), key=lambda c: c["start"])
    assert [c["chunk"] for c in started] == list(plan.order)  # sequential: exactly P_ord
    for c in s["chunks"]:
        assert c["start"] is not None and c["end"] > c["start"]


def test_the_flight_follows_the_forecast(demo_run: RunSession) -> None:
    """One policy: the same chunk-to-UAV assignment in the same order, makespan within 10 %."""
    from forecast_agreement import forecast_agreement

    assert demo_run.summary["completed"], demo_run.summary["errors"]
    flown, expected, makespan, forecast = forecast_agreement(demo_run)
    assert flown == expected
    assert abs(makespan - forecast) <= 0.1 * forecast, (makespan, forecast)


def test_a_clean_run_exits_0_and_says_so(demo_run: RunSession) -> None:
    s = demo_run.summary
    assert s["outcome"] == "completed" and not s["errors"], s["errors"]
    assert exit_code(s) == 0
    for u in s["uavs"].values():  # odometry received -> setpoint sent, measured per step
        lat = u["controller_latency_s"]
        assert lat["count"] == u["control_steps"] and 0 < lat["p50"] <= lat["p99"]


@pytest.fixture(scope="module")
def loaded_run(tmp_path_factory: pytest.TempPathFactory) -> RunSession:
    """The quick demo again, with two CPU burners on the same cores."""
    with burners(2, seconds=1200.0):
        out = tmp_path_factory.mktemp("loaded")
        session = RunSession(load_mission(_fast_demo(out)), out_root=out)
        asyncio.run(session.run())
    return session


def test_a_second_run_on_a_loaded_machine_prints_the_same_chunks_with_the_same_uavs(
        demo_run: RunSession, loaded_run: RunSession) -> None:
    """Strict lockstep: two CPU burners change the speed of the run, not who prints what."""
    assert loaded_run.summary["completed"], loaded_run.summary["errors"]
    c = compare_runs(Path(demo_run.summary["run_dir"]), Path(loaded_run.summary["run_dir"]))
    assert c["same_assignment"], (c["sorties_a"], c["sorties_b"])


def test_a_second_run_on_a_loaded_machine_flies_the_same_print(
        demo_run: RunSession, loaded_run: RunSession) -> None:
    """Bit for bit: every fleet decision is taken with the whole fleet at one control
    instant, and the start is held at the preflight (docs/sitl.md)."""
    c = compare_runs(Path(demo_run.summary["run_dir"]), Path(loaded_run.summary["run_dir"]))
    assert c["max_start_diff_s"] is not None and c["max_start_diff_s"] < 1e-6, c["sorties_b"]
    for uav, tip in c["tips"].items():
        assert tip["common_fraction"] > 0.99, (uav, tip)
        assert tip["tip_rms_m"] < 1e-3, (uav, tip)


def test_summary_has_the_metrics(demo_run: RunSession) -> None:
    run_dir = Path(demo_run.summary["run_dir"])
    s = json.loads((run_dir / "summary.json").read_text())
    assert (run_dir / "report.md").read_text().startswith("# Run report")
    for what in ("uav", "extruder_tip"):
        for axis in "xyz":
            e = s["tracking"][what][axis]
            assert 0 <= e["mean"] <= e["p95"] <= e["max"]
            assert e["p95"] < 0.15  # a sane print; the benchmark measures the real target
    nm = s["nmpc_solve_time_s"]
    assert nm["count"] > 1000 and 0 < nm["median"] <= nm["p95"] <= nm["max"]
    assert s["markers"] > 1000
    for u in s["uavs"].values():
        assert u["odometry_received"] > 1000
        # every setpoint that went out is in the log (control steps and the idle ones)
        assert u["setpoints_logged"] == u["setpoints_sent"] >= u["control_steps"]


def test_log_reads_back_with_the_expected_topics(demo_run: RunSession) -> None:
    log = read_log(Path(demo_run.summary["run_dir"]) / "run.mcap")
    assert log.complete
    topics = log.topics()
    expected = {
        "/uav/uav1/pose": "foxglove.PoseInFrame", "/uav/uav1/state": "aerial_print.UavState",
        "/uav/uav1/reference": "aerial_print.Reference",
        "/uav/uav1/setpoint": "aerial_print.Setpoint", "/uav/uav1/nmpc": "aerial_print.NmpcStats",
        "/uav/uav1/status": "aerial_print.UavStatus", "/tf": "foxglove.FrameTransform",
        "/deposition/markers": "foxglove.SceneUpdate", "/deposition/cloud": "foxglove.PointCloud",
        "/plan/chunks": "foxglove.SceneUpdate", "/plan/toolpaths": "foxglove.SceneUpdate",
        "/chunks/lifecycle": "aerial_print.ChunkEvent", "/events": "foxglove.Log",
    }
    for topic, schema in expected.items():
        assert topics.get(topic) == schema, topic
    assert "quick_demo.toml" in log.attachments
    # every odometry sample the ground station received is in the log
    summary = demo_run.summary
    for name, u in summary["uavs"].items():
        assert len(log.on(f"/uav/{name}/state")) == u["odometry_received"]


def test_markers_only_while_extruding_and_inside_their_chunk(demo_run: RunSession) -> None:
    run_dir = Path(demo_run.summary["run_dir"])
    model = open_replay(run_dir / "run.mcap")
    plan = read_plan(run_dir / "plan")
    assert len(model.marker_xyz) == demo_run.summary["markers"]
    assert np.all(model.marker_chunk >= 0), "a marker was laid while no chunk was printing"
    tolerance = 0.05  # m: a few cm, as the paper's 5-6 cm tracking bound
    for chunk in plan.chunks:
        pts = model.marker_xyz[model.marker_chunk == chunk.id]
        assert len(pts) > 100, chunk.id
        mesh = trimesh.load(chunk.mesh_path, force="mesh")
        lo, hi = mesh.bounds
        inside = np.all((pts >= lo - tolerance) & (pts <= hi + tolerance), axis=1)
        assert inside.mean() > 0.99, (chunk.id, inside.mean())


def test_ctrl_c_lands_everything_and_closes_the_log(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "run", str(DEMO), "--out", str(tmp_path),
         "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    try:
        deadline = time.monotonic() + 120
        run_dir = None
        while time.monotonic() < deadline:
            runs = [p for p in tmp_path.glob("*-quick_demo") if (p / "run.mcap").exists()]
            if runs and (runs[0] / "run.mcap").stat().st_size > 300_000:
                run_dir = runs[0]
                break
            time.sleep(0.5)
        assert run_dir is not None, "the run did not start flying"
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = out.decode(errors="replace")
    assert "Traceback" not in text
    assert proc.returncode == 11  # aborted: not every chunk printed (fleet/run/outcome.py)
    log = read_log(run_dir / "run.mcap")
    assert log.complete, log.loss_note()
    messages = [m.payload.message for m in log.on("/events")]
    assert any("signal SIGINT" in m for m in messages)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert not summary["completed"]
    # everyone who flew is back on the ground and disarmed
    for name in summary["uavs"]:
        status = log.on(f"/uav/{name}/status")
        assert status and status[-1].payload["armed"] is False, name


def test_low_battery_sends_the_uav_home_and_the_other_finishes_its_chunk(tmp_path: Path) -> None:
    text = _fast_demo(tmp_path).read_text()
    # uav1's pack fails during its first chunk (printed from about 21 s to 69 s): drawn 50 times
    # faster from 30 s, it reaches the reserve near 50 s. A pack that is merely small is not
    # this test: the allocator knows battery_wh and never gives such a UAV a chunk it cannot end.
    text += ('\n[[faults.vehicle]]\nuav = "uav1"\nbattery_fault_at = 30.0\n'
             'battery_drain_factor = 50.0\n')
    mission_path = tmp_path / "low_battery.toml"
    mission_path.write_text(text)
    session = RunSession(load_mission(mission_path), out_root=tmp_path / "runs")
    s = asyncio.run(session.run())
    assert s["completed"], s["errors"]
    handed_over = [c for c in s["chunks"] if len({so["uav"] for so in c["sorties"]}) > 1]
    assert handed_over, "no chunk was handed over"
    slices = {sl.chunk_id: sl for sl in session.prepared.slices.slices}
    for c in handed_over:
        sorties = c["sorties"]
        assert sorties[0]["uav"] == "uav1"
        layers = slices[c["chunk"]].path.layers()
        assert sorties[0]["start_layer"] == layers[0]
        for a, b in zip(sorties, sorties[1:]):
            assert b["start_layer"] == a["end_layer"]  # no layer twice, none skipped
        assert sorties[-1]["end_layer"] == layers[-1] + 1
    log = read_log(Path(s["run_dir"]) / "run.mcap")
    messages = [m.payload.message for m in log.on("/events")]
    assert any("uav1: battery low" in m for m in messages)


def test_emergency_stop_lands_every_vehicle_where_it_is(tmp_path: Path) -> None:
    session = RunSession(load_mission(DEMO), out_root=tmp_path)

    async def fly_then_stop() -> tuple[dict, list[str]]:
        task = asyncio.create_task(session.run())
        stopped: list[str] = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not task.done():
            runner = session.runner
            if runner is not None and any(c.status == "printing" and c.layer >= 0
                                          for c in runner.state.chunks.values()):
                stopped = runner.emergency_stop()
                break
            await asyncio.sleep(0.2)
        return await task, stopped

    summary, stopped = asyncio.run(fly_then_stop())
    assert stopped == ["uav1", "uav2"]  # names every vehicle it stops
    assert not summary["completed"] and summary["chunks_done"] == 0
    log = read_log(Path(summary["run_dir"]) / "run.mcap")
    assert log.complete
    messages = [m.payload.message for m in log.on("/events")]
    assert any(m.startswith("EMERGENCY STOP") and "uav1, uav2" in m for m in messages)
    # the printing UAV came down where it was: no flight back to its pad
    state = log.on("/uav/uav1/state")[-1].payload
    assert state["p"][2] < 0.1
    assert math.dist(state["p"][:2], (-1.5, -1.5)) > 0.3
    for name in ("uav1", "uav2"):
        assert log.on(f"/uav/{name}/status")[-1].payload["armed"] is False


def test_summary_scores_the_deposition_against_the_gcode(demo_run: RunSession) -> None:
    """summary.json's ``deposition``: every marker and chunk scored, the print mostly on its
    beads (the issue-17 targets are benchmarks; this guards the wiring and gross failures)."""
    summary = demo_run.summary
    dep = summary["deposition"]
    plan = read_plan(Path(summary["run_dir"]) / "plan")
    assert dep["markers"] == summary["markers"]
    assert set(dep["chunks"]) == {str(c.id) for c in plan.chunks}
    assert sum(c["markers"] for c in dep["chunks"].values()) <= dep["markers"]
    assert dep["bead_width_m"] == demo_run.mission.slicer.bead_width
    assert dep["coverage"] > 0.9
    assert dep["markers_outside_chunk"] <= 0.01 * dep["markers"]
