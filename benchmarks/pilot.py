"""The ground station's per-sample cost: ``python benchmarks/pilot.py``.

At 10x with two UAVs the pilot sees 2,000 odometry samples and 400 control steps per second of
wall time, all in one Python thread next to MAVSDK's callbacks. This feeds a real ``Pilot``
(real MCAP log, real NMPC, a stand-in link that only counts what it is asked to send) with
odometry along a transit path and prints one JSON line: microseconds per odometry sample
without and with a control step, the frame conversion alone, and the share of one core that
two UAVs at 10x would take.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # never let this folder shadow a standard module

import numpy as np  # noqa: E402

from groundstation.control import NmpcController  # noqa: E402
from groundstation.fleet.flight.legs import Leg, PolylinePath  # noqa: E402
from groundstation.fleet.flight.pilot import Pilot  # noqa: E402
from groundstation.fleet.link import frames  # noqa: E402
from groundstation.fleet.link.vehicle_state import Odometry, VehicleStatus  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.recording.run_log import RunLog  # noqa: E402

SAMPLES = 20_000
STEPS = 4_000


class CountingLink:
    """Stands in for VehicleLink: no network, it only counts the setpoints."""

    name = "uav1"
    hover_thrust = 0.5

    def __init__(self) -> None:
        self.status = VehicleStatus()
        self.latest = None
        self.on_odometry = None
        self.sent = 0

    def send_attitude(self, *args: float) -> None:
        self.sent += 1


def _samples(path: PolylinePath, n: int, dt: float) -> list[Odometry]:
    t = np.arange(n) * dt
    p, v = path.sample(np.minimum(t, path.duration))
    out = []
    for i in range(n):
        pos_ned = (p[i][1], p[i][0], -p[i][2])
        vel_ned = (v[i][1], v[i][0], -v[i][2])
        pe, ve, q, roll, pitch, yaw = frames.odometry_sample_to_enu(
            pos_ned, (1.0, 0.0, 0.0, 0.0), vel_ned, False)
        out.append(Odometry(float(t[i]), pe, ve, q, roll, pitch, yaw))
    return out


def main() -> dict:
    mission = load_mission(ROOT / "missions" / "paper_rectangle.toml")
    path = PolylinePath(np.array([[1.0, 2.0, 1.5], [3.0, 2.0, 1.5], [3.0, 4.0, 1.8]]), 0.6, 0.4)
    with tempfile.TemporaryDirectory() as tmp:
        log = RunLog(Path(tmp) / "run.mcap")
        # odometry only (no leg in flight): conversion, tip, deposition check, the state record
        idle = Pilot(CountingLink(), None, mission, log, 0)
        samples = _samples(path, SAMPLES, 0.01)
        start = time.perf_counter()
        for od in samples:
            idle._on_odometry(od, latest=False)
        per_sample = (time.perf_counter() - start) / SAMPLES
        start = time.perf_counter()
        for _ in range(SAMPLES):
            frames.odometry_sample_to_enu((1.0, 2.0, -1.5), (1.0, 0.01, 0.02, 0.3),
                                          (0.1, 0.2, 0.0), False)
        per_convert = (time.perf_counter() - start) / SAMPLES
        # every sample a control step, tracking the leg it is on
        controller = NmpcController(mission.nmpc)
        controller.warm_up()
        pilot = Pilot(CountingLink(), controller, mission, log, 1)
        pilot.streaming = True
        pilot.leg = Leg("transit", path)
        pilot.leg.t0 = 0.0
        steps = _samples(path, STEPS, 0.05)
        start = time.perf_counter()
        for od in steps:
            pilot._next_control_t = None
            pilot._on_odometry(od, latest=True)
        per_step = (time.perf_counter() - start) / STEPS
        solve = float(np.median(pilot.stats.solve_times))
        log.close()
    two_uavs_10x = 2 * 10 * (100 * per_sample + 20 * per_step)
    return {
        "benchmark": "pilot",
        "us_per_odometry_sample": round(1e6 * per_sample, 1),
        "us_per_frame_conversion": round(1e6 * per_convert, 1),
        "us_per_control_step": round(1e6 * per_step, 1),
        "nmpc_solve_median_us": round(1e6 * solve, 1),
        "core_share_two_uavs_at_10x": round(two_uavs_10x, 3),
        "setpoints_sent": pilot.link.sent,
    }


if __name__ == "__main__":
    print(json.dumps(main()))
