"""Real MAVSDK 4.1 clients flying the emulator over UDP, as the ground station will."""

from __future__ import annotations

import asyncio
import contextlib
import math

import pytest
from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action.action import ActionAsync
from mavsdk.asyncio.plugins.offboard.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry.telemetry import TelemetryAsync
from mavsdk.component_type import ComponentType
from mavsdk.plugins.action.action import ActionError, ActionResult
from mavsdk.plugins.offboard.offboard import Attitude
from mavsdk.plugins.telemetry.telemetry import FlightMode

from sitl_emulator import EmulatedFleet, VehicleConfig
from sitl_emulator.config import FleetConfig
from sitl_emulator.ports import free_udp_port_block
from sitl_emulator.telemetry import EXTRUDER_ON_SLOT, MATERIAL_LEFT_SLOT

pytestmark = pytest.mark.slow


class Client:
    """One vehicle as MAVSDK sees it: its plugins, built on the discovered system."""

    def __init__(self, system) -> None:
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)


async def first(stream, predicate=lambda _x: True, timeout: float = 10.0):
    """The first item of a MAVSDK stream that satisfies ``predicate``."""

    async def scan():
        async for item in stream:
            if predicate(item):
                return item

    return await asyncio.wait_for(scan(), timeout)


@contextlib.asynccontextmanager
async def emulator_and_mavsdk(vehicles: list[VehicleConfig], speed: float = 2.0):
    """Start a fleet on free ports and one MAVSDK instance listening on all of them."""
    base = free_udp_port_block(len(vehicles))
    fleet = EmulatedFleet(FleetConfig(vehicles=vehicles, base_port=base, speed=speed)).start()
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        for port in fleet.ports():
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        systems = []
        for _ in range(200):
            systems = [s for s in await mavsdk.get_systems() if await s.has_autopilot()]
            if len(systems) == len(vehicles):
                break
            await asyncio.sleep(0.05)
        assert len(systems) == len(vehicles), "MAVSDK did not discover every vehicle"
        by_id = {await s.get_system_id(): Client(s) for s in systems}
        yield fleet, [by_id[i + 1] for i in range(len(vehicles))]
    finally:
        mavsdk.destroy()
        fleet.stop()


async def fly_climb_hover_land(fleet: EmulatedFleet, index: int, c: Client) -> dict:
    """Arm, offboard attitude+thrust climb to 1 m above the pad, hover, land, disarm."""
    pad = fleet.truth(index).position
    await c.action.arm()
    assert await first(c.telemetry.subscribe_armed(), bool)
    hover = await c.param.get_param_float("MPC_THR_HOVER")
    yaw_ned = 90.0  # the vehicles start facing east
    await c.offboard.set_attitude(Attitude(0.0, 0.0, yaw_ned, hover))
    await c.offboard.start()
    await first(c.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD)
    target_up = 1.0
    heights = []
    odometry_stream = c.telemetry.subscribe_odometry()
    start = None
    async for odo in odometry_stream:
        t = odo.time_usec * 1e-6
        start = t if start is None else start
        up = -odo.position_body.z_m - (-pad[2])
        climb = -odo.velocity_body.z_m_s  # body FRD ~ level: -z is up
        thrust = hover * (1.0 + 0.35 * (target_up - up) - 0.25 * climb)
        await c.offboard.set_attitude(Attitude(0.0, 0.0, yaw_ned, min(0.9, max(0.1, thrust))))
        if t - start > 4.0:
            heights.append(up)
        if t - start > 6.0:
            break
    await c.action.land()
    await first(c.telemetry.subscribe_landed_state(), lambda s: s.name == "ON_GROUND",
                timeout=30.0)
    await c.action.disarm()  # on the ground: accepted (PX4 would also disarm by itself)
    await first(c.telemetry.subscribe_armed(), lambda armed: not armed, timeout=10.0)
    return {"hover_heights": heights, "final": fleet.truth(index), "pad": pad}


async def test_two_vehicles_fly_offboard_attitude_and_land():
    vehicles = [VehicleConfig(start=(0.0, 0.0, 0.0)), VehicleConfig(start=(3.0, 1.0, 0.0))]
    async with emulator_and_mavsdk(vehicles) as (fleet, clients):
        positions = await asyncio.gather(*[
            first(c.telemetry.subscribe_position_velocity_ned()) for c in clients])
        # LOCAL_POSITION_NED is NED: north = ENU y, east = ENU x
        assert positions[1].position.north_m == pytest.approx(1.0, abs=0.05)
        assert positions[1].position.east_m == pytest.approx(3.0, abs=0.05)
        results = await asyncio.gather(*[
            fly_climb_hover_land(fleet, i, c) for i, c in enumerate(clients)])
        for r in results:
            heights = r["hover_heights"]
            assert heights, "no hover samples"
            assert min(heights) > 0.7 and max(heights) < 1.3
            final = r["final"]
            assert not final.armed and final.on_ground
            assert math.dist(final.position[:2], r["pad"][:2]) < 0.5
        landed = await first(clients[0].telemetry.subscribe_landed_state())
        assert landed.name == "ON_GROUND"


async def test_low_battery_refuses_arming_with_status_text():
    async with emulator_and_mavsdk([VehicleConfig(battery_start=0.10)]) as (fleet, (c,)):
        texts = []

        async def collect():
            async for st in c.telemetry.subscribe_status_text():
                texts.append(st.text)

        collector = asyncio.create_task(collect())
        await asyncio.sleep(0.2)
        with pytest.raises(ActionError) as refused:
            await c.action.arm()
        assert refused.value.result == ActionResult.COMMAND_DENIED
        for _ in range(100):
            if any("battery low" in t for t in texts):
                break
            await asyncio.sleep(0.02)
        collector.cancel()
        assert any("Arming denied: battery low" in t for t in texts)
        assert not fleet.truth(0).armed
        battery = await first(c.telemetry.subscribe_battery())
        assert battery.remaining_percent == pytest.approx(10.0, abs=1.0)


async def test_extruder_switches_by_actuator_and_reports_material():
    vehicle = VehicleConfig(material_m3=0.0004, extruder_flow=2e-4)
    async with emulator_and_mavsdk([vehicle], speed=2.0) as (fleet, (c,)):
        await c.action.set_actuator(1, 1.0)
        status = await first(c.telemetry.subscribe_actuator_output_status(),
                             lambda s: s.actuator[EXTRUDER_ON_SLOT] == 1.0)
        assert status.actuator[MATERIAL_LEFT_SLOT] <= 0.0004
        assert fleet.truth(0).extruding
        # 2 s of simulation at 2e-4 m^3/s empties the load: the extruder switches itself off
        empty = await first(c.telemetry.subscribe_actuator_output_status(),
                            lambda s: s.actuator[EXTRUDER_ON_SLOT] == 0.0, timeout=15.0)
        assert empty.actuator[MATERIAL_LEFT_SLOT] == 0.0
        with pytest.raises(ActionError):  # no material: switching on is refused
            await c.action.set_actuator(1, 1.0)
        assert fleet.truth(0).mass == pytest.approx(1.5, abs=1e-9)


async def test_takeoff_hold_land_and_parameters():
    async with emulator_and_mavsdk([VehicleConfig(hover_thrust=0.42)]) as (fleet, (c,)):
        assert await c.param.get_param_float("MPC_THR_HOVER") == pytest.approx(0.42)
        await c.param.set_param_float("MIS_TAKEOFF_ALT", 1.2)
        assert await c.param.get_param_int("COM_OBL_RC_ACT") == 4  # int32, bytewise as PX4
        await c.param.set_param_int("COM_OBL_RC_ACT", 5)
        assert fleet.vehicles[0].params["COM_OBL_RC_ACT"] == 5
        await c.action.arm()
        await c.action.takeoff()
        await first(c.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD,
                    timeout=20.0)
        assert fleet.truth(0).position[2] == pytest.approx(1.2, abs=0.2)
        in_air = await first(c.telemetry.subscribe_landed_state())
        assert in_air.name == "IN_AIR"
        with pytest.raises(ActionError):  # PX4 refuses a normal disarm in the air
            await c.action.disarm()
        await c.action.land()
        await first(c.telemetry.subscribe_armed(), lambda armed: not armed, timeout=30.0)
        assert fleet.truth(0).on_ground
