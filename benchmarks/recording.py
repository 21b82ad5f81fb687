"""Benchmark the run log's hot path: odometry + control-rate messages into a zstd MCAP.

Prints one JSON line: messages per second for the mix a flying UAV produces (100 Hz pose+state,
20 Hz reference/setpoint/nmpc/tf), bytes per message on disk, and the time to read it back.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from groundstation.recording import read_log
from groundstation.recording.run_log import RunLog


def main(seconds_of_flight: float = 60.0, uavs: int = 2) -> dict:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.mcap"
        log = RunLog(path, epoch_ns=0)
        rng = np.random.default_rng(0)
        n_odom = int(seconds_of_flight * 100)
        q = np.array([1.0, 0, 0, 0])
        count = 0
        t0 = time.perf_counter()
        for k in range(n_odom):
            t = k * 0.01
            for u in range(uavs):
                name = f"uav{u}"
                p, v = rng.normal(size=3), rng.normal(size=3)
                log.odometry(name, t, p, v, q, 0.01, -0.02, 0.0, p - [0, 0, 0.5])
                count += 2
                if k % 5 == 0:
                    log.reference(name, t, p, v, p, True, 3, 1, "print")
                    log.setpoint(name, t, 9.81, 0.01, 0.02, 0.5)
                    log.nmpc(name, t, 12, "converged", 4e-4, 1e-6, 3.2)
                    log.transform(name, t, p, q)
                    count += 4
        elapsed = time.perf_counter() - t0
        log.close()
        size = path.stat().st_size
        r0 = time.perf_counter()
        contents = read_log(path)
        read_s = time.perf_counter() - r0
    assert len(contents.messages) == count
    return {
        "benchmark": "recording",
        "messages": count,
        "write_messages_per_s": round(count / elapsed),
        "write_us_per_message": round(1e6 * elapsed / count, 2),
        "bytes_per_message": round(size / count, 1),
        "read_messages_per_s": round(count / read_s),
        "flight_seconds_per_wall_second_2uav": round(seconds_of_flight / elapsed, 1),
    }


if __name__ == "__main__":
    print(json.dumps(main()))
