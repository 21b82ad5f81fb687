"""How fast the bundled emulator runs, on one core.

Prints one JSON line: the real-time factor of one vehicle running flat out (full telemetry,
100 Hz mocap odometry, sent over UDP to a listening socket), and the largest fleet that keeps
real time. The emulator is one thread, so "one core" is measured as simulated seconds per CPU
second of this process (the machine is shared; wall-clock factors are reported too). The
largest fleet is then run paced at speed 1 to confirm that it really keeps the wall clock.
Targets (issue 4): 1 vehicle >= 50x real time; 8 vehicles at real time.
"""

from __future__ import annotations

import json
import math
import socket
import time

from sitl_emulator import EmulatedFleet, fleet_of
from sitl_emulator.ports import free_udp_port_block

MAX_VEHICLES = 250  # system ids 1..250


def sinks(base: int, count: int) -> list[socket.socket]:
    """Bound, never-read sockets: the kernel accepts the datagrams as a ground station would."""
    out = []
    for i in range(count):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", base + i))
        out.append(s)
    return out


def flat_out(vehicles: int, wall_budget: float = 1.5) -> tuple[float, float]:
    """Simulation seconds per CPU second and per wall second, no pacing."""
    base = free_udp_port_block(vehicles)
    listeners = sinks(base, vehicles)
    fleet = EmulatedFleet(fleet_of(vehicles, base_port=base, speed=math.inf))
    try:
        fleet.open()
        fleet.run(duration=0.2)  # warm up
        chunk = 0.5
        sim0, wall0, cpu0 = fleet.time, time.perf_counter(), time.process_time()
        while time.perf_counter() - wall0 < wall_budget:
            fleet.run(duration=chunk)
        sim = fleet.time - sim0
        return sim / (time.process_time() - cpu0), sim / (time.perf_counter() - wall0)
    finally:
        fleet.close()
        for s in listeners:
            s.close()


def paced_keeps_up(vehicles: int, seconds: float = 3.0) -> bool:
    """Run at speed 1 for ``seconds``: did the clock keep up without ever re-anchoring?"""
    base = free_udp_port_block(vehicles)
    listeners = sinks(base, vehicles)
    fleet = EmulatedFleet(fleet_of(vehicles, base_port=base, speed=1.0))
    try:
        wall0 = time.monotonic()
        fleet.run(duration=seconds)
        wall = time.monotonic() - wall0
        return fleet.reanchors == 0 and wall < seconds * 1.05
    finally:
        fleet.close()
        for s in listeners:
            s.close()


def main() -> None:
    single_cpu, single_wall = flat_out(1)
    factors: dict[int, tuple[float, float]] = {}
    n, best, failed = 1, 0, None
    while True:
        factors[n] = flat_out(n, wall_budget=1.0)
        if factors[n][0] < 1.0:
            failed = n
            break
        best = n
        if n == MAX_VEHICLES:
            break
        n = min(2 * n, MAX_VEHICLES)
    if best and failed:  # refine between the last success and the first failure
        lo, hi = best, failed
        while hi - lo > max(1, lo // 8):
            mid = (lo + hi) // 2
            factors[mid] = flat_out(mid, wall_budget=1.0)
            lo, hi = (mid, hi) if factors[mid][0] >= 1.0 else (lo, mid)
        best = lo
    cpu_estimate = best
    # the wall clock decides: bisect with paced runs at speed 1 below the CPU estimate
    lo, hi = 0, best + 1
    while hi - lo > max(1, lo // 10):
        mid = max(1, (lo + hi) // 2)
        if paced_keeps_up(mid):
            lo = mid
        else:
            hi = mid
        if mid == 1 and hi == 1:
            break
    best = lo
    print(json.dumps({
        "benchmark": "sitl",
        "realtime_factor_1_vehicle": round(single_cpu, 1),
        "realtime_factor_1_vehicle_wall": round(single_wall, 1),
        "max_vehicles_at_realtime": best,
        "max_vehicles_by_cpu_time": cpu_estimate,
        "paced_8_vehicles_keep_up": paced_keeps_up(8),
        "flat_out_factor_by_vehicles_cpu": {str(k): round(v[0], 2)
                                            for k, v in sorted(factors.items())},
        "physics_rate_hz": fleet_of(1).physics_rate,
        "odometry_rate_hz": fleet_of(1).mocap.rate,
        "targets": {"realtime_factor_1_vehicle": 50, "max_vehicles_at_realtime": 8},
    }))


if __name__ == "__main__":
    main()
