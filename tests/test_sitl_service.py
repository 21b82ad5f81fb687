"""The emulated ground crew renews a vehicle resting disarmed on its pad."""

from __future__ import annotations

from sitl_emulator.config import FleetConfig, VehicleConfig
from sitl_emulator.service import GroundCrew
from sitl_emulator.vehicle import EmulatedVehicle


def test_crew_waits_for_the_service_time_while_resting() -> None:
    crew = GroundCrew(30.0)
    assert not crew.step(0.0, resting=True, needs_service=True)
    assert not crew.step(29.9, resting=True, needs_service=True)
    assert not crew.step(30.0, resting=False, needs_service=True)  # took off again: restart
    assert not crew.step(31.0, resting=True, needs_service=True)
    assert crew.step(61.0, resting=True, needs_service=True) and crew.services == 1
    assert not GroundCrew(0.0).step(1e6, resting=True, needs_service=True)  # 0: never


def test_vehicle_is_serviced_on_the_ground_and_says_so() -> None:
    config = FleetConfig(vehicles=[VehicleConfig(battery_start=0.4, material_m3=0.001)],
                         service_time=5.0)
    v = EmulatedVehicle(config, 0)
    v.extruder.remaining_m3 = 0.0002  # well below the 95 % the crew tops up from
    dt = 1.0 / config.physics_rate
    t = 0.0
    for _ in range(int(4.0 / dt)):
        t += dt
        v.step(t, dt)
    assert v.battery.soc < 0.5  # not yet
    for _ in range(int(1.5 / dt)):
        t += dt
        v.step(t, dt)
    assert v.battery.soc > 0.999  # renewed (the avionics draw a little since)
    assert v.extruder.remaining_m3 == v.extruder.load_m3
    assert any("Serviced" in text for _, _, text in v.autopilot.log)
