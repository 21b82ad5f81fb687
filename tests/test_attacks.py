"""Hostile or glitching odometry, replayed over loopback against an emulated print.

While uav1 prints, a second program sends two unsigned ODOMETRY datagrams posing as vehicle 1
to the ground station's own port: one stamped 1e15 us (31 years ahead), one 2 km away. Before
the odometry gate the first made the UAV fly away for 15 minutes and the second laid 671,057
markers along a 2 km line. Now both are rejected and logged, the print goes on on the genuine
stream, and the markers stay on their chunks (slow test, about a minute of wall time).
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from demo_mission import write_demo
from test_attack_support import odometry_datagram, send_udp

from groundstation.mission import load_mission
from groundstation.recording import read_log
from groundstation.session import RunSession

pytestmark = pytest.mark.slow


def _mission(tmp_path: Path) -> Path:
    """The quick demo with uav1 alone at the test pace. Strict lockstep (the default) keeps the
    controller on time in vehicle time whatever the load, so the speed only sets the pace: at
    4x the flight alone took 114 s of wall time, and no lockstep wait was ever given up."""
    return write_demo(tmp_path, one_uav=True)


async def _attack(session: RunSession, sent: list[str]) -> None:
    """Wait until uav1 extrudes, then send the two forged samples a second apart."""
    while True:
        await asyncio.sleep(0.05)
        runner = session.runner
        u = runner.uavs.get("uav1") if runner is not None else None
        if u is not None and u.pilot.stats.markers > 50 and u.link.latest is not None:
            break
    port = int(u.link.address.rsplit(":", 1)[1])
    od = u.link.latest
    east, north, up = od.position  # ENU -> NED below
    send_udp(port, odometry_datagram(10**15, north, east, -up))
    sent.append(f"future at t={od.t:.2f}")
    await asyncio.sleep(1.0)
    od = u.link.latest
    # newer than any genuine sample yet, and well inside the clock bound: only the place is off
    send_udp(port, odometry_datagram(int((od.t + 0.1) * 1e6), od.position[1] + 2000.0,
                                     od.position[0], -od.position[2]))
    sent.append(f"2 km at t={od.t:.2f}")


def test_forged_odometry_is_rejected_and_the_print_stays_on_its_chunks(tmp_path: Path) -> None:
    session = RunSession(load_mission(_mission(tmp_path)), out_root=tmp_path / "runs")
    sent: list[str] = []

    async def main() -> dict:
        attack = asyncio.create_task(_attack(session, sent))
        try:
            return await session.run()
        finally:
            attack.cancel()

    s = asyncio.run(main())
    assert len(sent) == 2, sent
    u1 = s["uavs"]["uav1"]
    assert u1["odometry_rejected"] >= 2, u1
    assert u1["odometry_rejected_by_reason"].get("clock", 0) >= 1
    assert u1["odometry_rejected_by_reason"].get("position", 0) >= 1
    # the clock was never adopted: vehicle time and real-time factor stay those of the print
    assert s["vehicle_time_s"] < 2000.0 and s["realtime_factor"] < 50.0, s["vehicle_time_s"]
    # no 2 km line of markers: every marker lies on its chunk. A controller starved by a
    # loaded machine (until strict lockstep) can still drift a few decimetres off its path:
    # then the run must not read "completed" and must say so in its errors
    off = s["markers_off_chunk"]
    worst = max((c["worst_m"] for c in off["by_chunk"].values()), default=0.0)
    assert worst < 1.0, off
    if off["off"]:
        assert not s["completed"]
        assert any("marker(s) laid off chunk" in e for e in s["errors"]), s["errors"]
    else:
        assert s["completed"], s["errors"]
    log = read_log(Path(s["run_dir"]) / "run.mcap")
    events = [m.payload.message for m in log.on("/events")]
    assert any("uav1: odometry sample REJECTED (clock)" in m for m in events)
    assert any("uav1: odometry sample REJECTED (position)" in m for m in events)
    # no fly-away: every state the ground station recorded is inside the geofence
    lo, hi = session.runner.geofence
    for name in ("uav1",):
        p = np.array([m.payload["p"] for m in log.on(f"/uav/{name}/state")])
        assert len(p) and np.all(p >= lo - 1e-6) and np.all(p <= hi + 1e-6), name
