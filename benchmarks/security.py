"""What signing and the emergency stop cost: per-frame signing time, estop round trips.

1. ``FrameSigner.sign`` and ``.check`` on an ODOMETRY frame (the most frequent message).
2. ``stop_vehicles`` against an emulated fleet whose ground-station ports are held by live
   VehicleLinks (MAVSDK, signed or not), as during a real run: wall time until every vehicle
   acknowledged extruder-off and land, and the longest odometry gap the links saw meanwhile
   (estop takes each port over while it waits for the acks).

Prints one JSON line at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import time

from pymavlink.dialects.v20 import common as mavlink

from groundstation.fleet.link.estop_marker import LiveVehicle
from groundstation.fleet.link.mavlink_estop import stop_vehicles
from groundstation.fleet.link.signing import FrameSigner
from groundstation.fleet.link.vehicle_link import VehicleLink
from sitl_emulator import EmulatedFleet, FleetConfig, VehicleConfig
from sitl_emulator.ports import free_udp_port_block

KEY = bytes(range(32))


def signing_cost(frames: int) -> dict:
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = mavlink.MAVLink_odometry_message(
        1, 1, 8, 0.1, 0.2, -1.0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [0] * 21, [0] * 21).pack(encoder)
    sender, receiver = FrameSigner(KEY), FrameSigner(KEY)
    t0 = time.perf_counter()
    signed = [sender.sign(frame) for _ in range(frames)]
    t1 = time.perf_counter()
    accepted = sum(receiver.check(f) for f in signed)
    t2 = time.perf_counter()
    assert accepted == frames
    return {"sign_us": round((t1 - t0) / frames * 1e6, 2),
            "check_us": round((t2 - t1) / frames * 1e6, 2)}


async def _estop_round(vehicles: int, key: bytes | None, rounds: int, speed: float) -> dict:
    base = free_udp_port_block(vehicles)
    fleet = EmulatedFleet(FleetConfig(
        vehicles=[VehicleConfig(start=(2.0 * i, 0.0, 0.0)) for i in range(vehicles)],
        base_port=base, speed=speed, signing_key=key.hex() if key else "")).start()
    addresses = [f"udpin://127.0.0.1:{base + i}" for i in range(vehicles)]
    links = [VehicleLink(f"uav{i + 1}", a, signing_key=key) for i, a in enumerate(addresses)]
    gaps: list[float] = []
    last: dict[str, float] = {}
    try:
        await asyncio.gather(*(link.connect(timeout=20.0) for link in links))
        for link in links:
            def on_odometry(_sample: object, _latest: bool, name: str = link.name) -> None:
                now = time.monotonic()
                if name in last:
                    gaps.append(now - last[name])
                last[name] = now
            link.on_odometry = on_odometry
        await asyncio.sleep(1.0)
        live = [LiveVehicle(link.name, link.address) for link in links]
        walls, acked, worst_gap = [], 0, 0.0
        loop = asyncio.get_running_loop()
        for _ in range(rounds):
            gaps.clear()
            t0 = time.perf_counter()
            results = await loop.run_in_executor(None, stop_vehicles, live, key, 3.0)
            walls.append(time.perf_counter() - t0)
            acked += sum(len(r.answers) == 2 for r in results)  # answered both (any result)
            await asyncio.sleep(0.5)
            worst_gap = max(worst_gap, max(gaps, default=0.0))
    finally:
        for link in links:
            await link.close()
        fleet.stop()
    return {"vehicles": vehicles, "signed": key is not None, "rounds": rounds,
            "answered_both": acked, "of": rounds * vehicles,
            "estop_ms_median": round(1e3 * statistics.median(walls), 1),
            "estop_ms_max": round(1e3 * max(walls), 1),
            "longest_odometry_gap_ms": round(1e3 * worst_gap, 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, default=3)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--speed", type=float, default=1.0, help="emulator speed factor")
    p.add_argument("--frames", type=int, default=20000, help="frames for the signing cost")
    args = p.parse_args()
    out = {"signing": signing_cost(args.frames)}
    for key in (None, KEY):
        name = "estop_signed" if key else "estop_open"
        out[name] = asyncio.run(_estop_round(args.vehicles, key, args.rounds, args.speed))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
