"""``groundstation estop`` against a running, signed print: it goes through the ground station.

Before, estop bound the ground station's own MAVLink ports to talk to the vehicles; the ground
station then heard nothing and logged LINK LOST on every UAV in the middle of the emergency
stop. Now estop leaves a request, signals the ground station, and prints the answers the
vehicles gave the ground station over its own (signed) links (slow test, about a minute).
"""

from __future__ import annotations

import asyncio
import signal
import sys
from pathlib import Path

import pytest
from test_security_support import signed_mission

from groundstation.recording import read_log
from groundstation.session import RunSession

GROUNDSTATION = Path(sys.executable).parent / "groundstation"
QUICK = "[search]\nnormals = 32\nplane_spacing = 0.05\n[slicer]\nlayer_height = 0.05\n" \
        "bead_width = 0.1\n[nmpc]\ntime_budget = 0.005\n"

pytestmark = pytest.mark.slow


def test_estop_of_a_running_signed_print_goes_through_the_ground_station(tmp_path: Path) -> None:
    mission = signed_mission(tmp_path, speed=4.0, extra=QUICK)
    session = RunSession(mission, out_root=tmp_path / "runs")
    seen: dict = {}

    async def operator() -> None:
        while True:  # until uav1 extrudes
            await asyncio.sleep(0.05)
            r = session.runner
            if r is not None and "uav1" in r.uavs and r.uavs["uav1"].pilot.stats.markers > 20:
                break
        proc = await asyncio.create_subprocess_exec(
            str(GROUNDSTATION), "estop", str(session.run_dir), "--timeout", "8",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        out, err = await asyncio.wait_for(proc.communicate(), 60.0)
        seen.update(code=proc.returncode, out=out.decode(), err=err.decode(),
                    markers=session.runner.state.markers)

    async def main() -> dict:
        asyncio.get_running_loop().add_signal_handler(signal.SIGUSR1, session.emergency_stop)
        op = asyncio.create_task(operator())
        try:
            return await session.run()
        finally:
            asyncio.get_running_loop().remove_signal_handler(signal.SIGUSR1)
            if not op.done():
                op.cancel()

    s = asyncio.run(main())
    assert seen, "estop never ran"
    out = seen["out"]
    assert seen["code"] == 0, out + seen["err"]
    assert "emergency stop signalled" in out
    assert "uav1: extruder off acked, land acked (through the ground station)" in out
    assert "directly" not in out and "Traceback" not in seen["err"]
    log = read_log(Path(s["run_dir"]) / "run.mcap")
    events = [m.payload.message for m in log.on("/events")]
    assert any("EMERGENCY STOP" in m for m in events)
    assert not any("LINK LOST" in m for m in events), [m for m in events if "LINK" in m]
    assert s["links"] == []
    assert s["markers"] - seen["markers"] < 50  # the extruder went off with the answer
    state = log.on("/uav/uav1/state")[-1].payload
    assert state["p"][2] < 0.2  # landed where it was
    assert log.on("/uav/uav1/status")[-1].payload["armed"] is False
    assert not s["completed"]
    assert any(e.startswith("emergency stop") for e in s["errors"]), s["errors"]
