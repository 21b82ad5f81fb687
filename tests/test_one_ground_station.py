"""One ground station per fleet, and the right vehicle on each link (an emulated vehicle in
this process, real MAVSDK links over loopback).

Before, a second ground station bound the same ports and took the telemetry (the first logged
LINK LOST mid-print), and a link connected to the first autopilot it heard: heartbeats from
system ids 2-250 made it connect to the wrong one.
"""

from __future__ import annotations

import asyncio
import socket
import time

import pytest
from test_attack_support import heartbeat_datagram, send_udp

from groundstation.errors import FleetError
from groundstation.fleet.link.vehicle_link import VehicleLink
from sitl_emulator import EmulatedFleet, FleetConfig, VehicleConfig
from sitl_emulator.ports import free_udp_port_block

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def vehicle():
    """One emulated vehicle (system id 1) sending to a free ground-station port."""
    base = free_udp_port_block(1)
    fleet = EmulatedFleet(FleetConfig(vehicles=[VehicleConfig()], base_port=base, speed=2.0))
    fleet.start()
    yield base
    fleet.stop()


def test_a_second_ground_station_on_the_same_port_is_refused(vehicle: int) -> None:
    address = f"udpin://127.0.0.1:{vehicle}"

    async def scenario() -> None:
        first = VehicleLink("uav1", address, system_id=1)
        await first.connect(timeout=20.0)
        try:
            second = VehicleLink("uav1", address, system_id=1)
            with pytest.raises(FleetError, match="already in use.*One ground station per fleet"):
                await second.connect(timeout=5.0)
            # the first one keeps its telemetry
            before = first.status.odometry_count
            await asyncio.sleep(1.0)
            assert first.status.odometry_count > before + 20
        finally:
            await first.close()

    asyncio.run(scenario())


def test_a_port_held_with_reuseaddr_is_refused_too() -> None:
    port = free_udp_port_block(1)
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as MAVSDK binds
    holder.bind(("127.0.0.1", port))
    try:
        link = VehicleLink("uav2", f"udpin://127.0.0.1:{port}", system_id=2)
        with pytest.raises(FleetError, match="uav2: udpin://127.0.0.1:.* already in use"):
            asyncio.run(link.connect(timeout=2.0))
    finally:
        holder.close()


def _spam_heartbeats(port: int, ids: range, until: float) -> None:
    while time.monotonic() < until:
        for sid in ids:
            send_udp(port, heartbeat_datagram(sid))
        time.sleep(0.2)


def test_heartbeats_of_other_system_ids_are_ignored() -> None:
    base = free_udp_port_block(1)
    fleet = EmulatedFleet(FleetConfig(vehicles=[VehicleConfig()], base_port=base, speed=2.0))

    async def scenario() -> VehicleLink:
        link = VehicleLink("uav1", f"udpin://127.0.0.1:{base}", system_id=1)
        connecting = asyncio.create_task(link.connect(timeout=20.0))
        loop = asyncio.get_running_loop()
        # impostors (ids 2-250) are heard for a second before the real vehicle starts
        spam = loop.run_in_executor(None, _spam_heartbeats, base, range(2, 251),
                                    time.monotonic() + 3.0)
        await asyncio.sleep(1.0)
        assert not connecting.done()  # none of them is taken for uav1
        fleet.start()
        try:
            await connecting
            deadline = time.monotonic() + 10.0
            while link.latest is None and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            assert await link._system.get_system_id() == 1
            assert link.latest is not None  # the emulated vehicle's odometry, on its pad
            assert abs(link.latest.position[2]) < 0.2
        finally:
            await spam
            await link.close()
        return link

    try:
        link = asyncio.run(scenario())
    finally:
        fleet.stop()
    assert link.ignored_ids and link.ignored_ids <= set(range(2, 251))


def test_only_other_system_ids_heard_is_a_clear_error() -> None:
    port = free_udp_port_block(1)

    async def scenario() -> None:
        link = VehicleLink("uav3", f"udpin://127.0.0.1:{port}", system_id=3)
        loop = asyncio.get_running_loop()
        spam = loop.run_in_executor(None, _spam_heartbeats, port, range(7, 10),
                                    time.monotonic() + 3.0)
        try:
            with pytest.raises(FleetError, match=r"other system ids \(7, 8, 9\), expected 3"):
                await link.connect(timeout=2.5)
        finally:
            await spam

    asyncio.run(scenario())
