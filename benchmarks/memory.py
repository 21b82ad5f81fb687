"""Ground-station memory over a long print: ``python benchmarks/memory.py [--hours H]``.

A real ``Pilot`` (real NMPC, real MCAP log, real deposition) prints a ring, extruding all the
time, on synthetic mocap odometry at 100 Hz with a control step at 20 Hz, as fast as the
machine allows (no emulator, no network: only the ground station's own memory is measured).
Prints one JSON line: the resident set size (RSS) at the start and the end, and its growth per
printed hour, in total and without the deposit itself (the markers are the print: they grow
with the material laid, 24 bytes each in each of the runner's two stores).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # never let this folder shadow a standard module

import numpy as np  # noqa: E402

from groundstation.control import NmpcController  # noqa: E402
from groundstation.fleet.flight.deposition import MarkerStore  # noqa: E402
from groundstation.fleet.flight.legs import Leg  # noqa: E402
from groundstation.fleet.flight.pilot import Pilot  # noqa: E402
from groundstation.fleet.link import frames  # noqa: E402
from groundstation.fleet.link.vehicle_state import Odometry, VehicleStatus  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.recording.run_log import RunLog  # noqa: E402

ODOMETRY_RATE = 100.0  # Hz
RADIUS, SPEED, HEIGHT = 0.5, 0.1, 1.5  # the ring: m, m/s, m


class RingPath:
    """A ring printed for ever (the ReferencePath protocol, always extruding, one layer)."""

    duration = 1e9

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = SPEED / RADIUS
        a = w * np.asarray(t, float)
        p = np.stack([RADIUS * np.cos(a), RADIUS * np.sin(a), np.full_like(a, HEIGHT)], axis=1)
        v = np.stack([-SPEED * np.sin(a), SPEED * np.cos(a), np.zeros_like(a)], axis=1)
        return p, v

    def extruding_at(self, t: float) -> bool:
        return True

    def layer_at(self, t: float) -> int:
        return 0


class QuietLink:
    """Stands in for VehicleLink: no network; the extruder reports nothing (unknown)."""

    name = "uav1"
    hover_thrust = 0.5

    def __init__(self) -> None:
        self.status = VehicleStatus()
        self.latest: Odometry | None = None
        self.on_odometry = None

    def send_attitude(self, *args: float) -> None:
        pass


def rss_bytes() -> int:
    """This process's resident set size (Linux /proc)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def main(hours: float) -> dict:
    mission = load_mission(ROOT / "missions" / "paper_rectangle.toml")
    path = RingPath()
    rng = np.random.default_rng(0)
    deposited, per_uav = MarkerStore(), MarkerStore()

    def on_markers(_uav: str, pts: np.ndarray) -> None:  # the runner keeps two stores
        deposited.add(pts)
        per_uav.add(pts)

    with tempfile.TemporaryDirectory() as tmp:
        log = RunLog(Path(tmp) / "run.mcap", flush_interval=mission.logging.flush_interval,
                     chunk_size=mission.logging.chunk_size)
        controller = NmpcController(mission.nmpc)
        controller.warm_up()
        link = QuietLink()
        pilot = Pilot(link, controller, mission, log, 0, on_markers=on_markers)
        pilot.streaming = True
        pilot.extruder_commanded = pilot.extruder_confirmed = True
        pilot.leg = Leg("print", path, chunk_id=0)
        pilot.leg.t0 = 0.0
        n = int(hours * 3600.0 * ODOMETRY_RATE)
        warm = n // 10  # the first tenth settles allocator pools and caches
        rss0 = None
        wall = time.perf_counter()
        for i in range(n):
            t = i / ODOMETRY_RATE
            p, v = path.sample(np.array([t]))
            pos = p[0] + rng.normal(0.0, 0.002, 3)
            pe, ve, q, roll, pitch, yaw = frames.odometry_sample_to_enu(
                (pos[1], pos[0], -pos[2]), (1.0, 0.0, 0.0, 0.0), (v[0][1], v[0][0], 0.0), False)
            od = Odometry(t, pe, ve, q, roll, pitch, yaw)
            link.latest = od
            pilot._on_odometry(od, latest=True)
            if i == warm:
                rss0, t0, markers0 = rss_bytes(), t, len(deposited)
        rss1, t1, markers1 = rss_bytes(), (n - 1) / ODOMETRY_RATE, len(deposited)
        wall = time.perf_counter() - wall
        log.close()
    printed_h = (t1 - t0) / 3600.0
    growth = (rss1 - rss0) / printed_h
    marker_bytes = 2 * 24 * (markers1 - markers0) / printed_h
    return {
        "benchmark": "memory",
        "printed_hours_measured": round(printed_h, 3),
        "control_steps": pilot.stats.control_steps,
        "markers": markers1,
        "rss_start_mb": round(rss0 / 2**20, 1),
        "rss_end_mb": round(rss1 / 2**20, 1),
        "rss_growth_mb_per_printed_hour": round(growth / 2**20, 1),
        "markers_mb_per_printed_hour": round(marker_bytes / 2**20, 1),
        "rss_growth_without_markers_mb_per_printed_hour": round(
            (growth - marker_bytes) / 2**20, 1),
        "wall_s": round(wall, 1),
        "ring_circumference_m": round(2 * math.pi * RADIUS, 2),
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=0.25,
                        help="printed hours to simulate (default 0.25; growth is per hour)")
    print(json.dumps(main(parser.parse_args().hours)))
