"""Ctrl-C always works: after a future-stamped odometry datagram, and twice for the e-stop.

Before the odometry gate, one ODOMETRY stamped 1e15 us froze the ground station's idea of the
vehicle clock; Ctrl-C was logged but the run hung for 14 minutes (its legs never ended). Here
``groundstation run`` is a subprocess, as the operator runs it (slow test, about a minute).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from demo_mission import write_demo
from test_attack_support import odometry_datagram, send_udp

from groundstation.recording import read_log
from groundstation.session import RunSession

ROOT = Path(__file__).resolve().parents[1]


def _mission(tmp_path: Path) -> Path:
    return write_demo(tmp_path, one_uav=True, speed=4.0)


@pytest.mark.slow
def test_ctrl_c_ends_the_run_after_a_future_stamped_sample(tmp_path: Path) -> None:
    out = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "groundstation", "run",
                             str(_mission(tmp_path)), "--out", str(out), "--quiet"], cwd=ROOT,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 150
        live = None
        while time.monotonic() < deadline and proc.poll() is None and live is None:
            time.sleep(0.5)
            found = list(out.glob("*-quick_demo/live.json"))
            live = json.loads(found[0].read_text()) if found else None
        assert live is not None, "the run never flew"
        time.sleep(1.0)  # connected, about to take off
        port = int(live["vehicles"][0]["address"].rsplit(":", 1)[1])
        send_udp(port, odometry_datagram(10**15, -1.5, -1.5, -1.0))
        time.sleep(2.0)
        assert proc.poll() is None, "the run ended before Ctrl-C"
        os.killpg(proc.pid, signal.SIGINT)
        sent = time.monotonic()
        try:
            proc.wait(timeout=90)
        except subprocess.TimeoutExpired:
            pytest.fail("Ctrl-C did not end the run within 90 s")
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    run_dir = next(out.glob("*-quick_demo"))
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["uavs"]["uav1"]["odometry_rejected"] >= 1
    assert s["vehicle_time_s"] < 2000.0  # the forged clock was never adopted
    events = [m.payload.message for m in read_log(run_dir / "run.mcap").on("/events")]
    assert any("signal SIGINT" in m for m in events)
    log = read_log(run_dir / "run.mcap")
    assert log.on("/uav/uav1/status")[-1].payload["armed"] is False  # landed and disarmed
    assert took < 90.0


class _Runner:
    def __init__(self) -> None:
        self.calls: list[str] = []

    def request_stop(self, reason: str) -> None:
        self.calls.append(f"stop: {reason}")

    def emergency_stop(self) -> list[str]:
        self.calls.append("EMERGENCY STOP")
        return []


def test_ctrl_c_twice_is_the_emergency_stop(tmp_path: Path) -> None:
    from groundstation.mission import load_mission

    session = RunSession(load_mission(_mission(tmp_path)), out_root=tmp_path / "runs")
    session.runner = runner = _Runner()
    session.request_stop("signal SIGINT")
    session.request_stop("signal SIGINT")
    assert runner.calls == ["stop: signal SIGINT", "EMERGENCY STOP"]
