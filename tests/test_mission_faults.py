"""Faults set in the mission reach the emulator: [faults] parsed, validated and mapped."""

from __future__ import annotations

import pytest
from test_faults_support import Gcs
from test_security_support import mission_text, write_mission

from groundstation.errors import MissionError
from groundstation.fleet.link.emulator_process import emulator_config
from groundstation.mission.docs import render
from groundstation.mission.schema import VehicleFaultSettings
from sitl_emulator import EmulatedFleet
from sitl_emulator.config import config_from_dict

FAULTS = """
[faults]
loss_to_vehicle_percent = 5.0
loss_from_vehicle_percent = 40.0
latency = 0.02
jitter = 0.05
wind_factor = 2.5
motor_factor = 0.9
mocap_dropout_duration = 0.2

[[faults.vehicle]]
uav = "uav2"
link_drop_at = 0.5
link_drop_duration = 3.0
battery_fault_at = 10.0
battery_drain_factor = 4.0
battery_resistance_factor = 3.0
motor_factor = 0.8
reboot_at = 1.0
reboot_duration = 0.5
"""


def _mission(tmp_path, extra: str, uavs=("uav1", "uav2")):
    return write_mission(tmp_path, mission_text(uavs=uavs, extra=extra))


def test_mission_faults_become_the_emulator_config(tmp_path):
    mission = _mission(tmp_path, FAULTS)
    config = config_from_dict(emulator_config(mission))  # the emulator's own validation
    f = config.faults
    assert (f.loss_to_vehicle_percent, f.loss_from_vehicle_percent) == (5.0, 40.0)
    assert (f.latency, f.jitter, f.wind_factor) == (0.02, 0.05, 2.5)
    assert config.disturbances.motor_factor == 0.9
    assert config.mocap.dropout_duration == 0.2
    healthy, faulty = config.vehicles
    assert (healthy.link_drop_duration, healthy.reboot_at, healthy.motor_factor) == (0, 0, 1)
    assert (faulty.link_drop_at, faulty.link_drop_duration) == (0.5, 3.0)
    assert (faulty.battery_fault_at, faulty.battery_drain_factor,
            faulty.battery_resistance_factor) == (10.0, 4.0, 3.0)
    assert (faulty.motor_factor, faulty.reboot_at, faulty.reboot_duration) == (0.8, 1.0, 0.5)


def test_a_fault_free_mission_gives_a_fault_free_emulator(tmp_path):
    mission = _mission(tmp_path, "")
    assert not mission.faults.active
    config = config_from_dict(emulator_config(mission))
    default = config_from_dict({"vehicles": [{}]})
    assert config.faults == default.faults
    assert config.disturbances.motor_factor == 1.0
    assert all(v.link_drop_duration == 0 and v.reboot_at == 0 for v in config.vehicles)


def test_the_emulator_applies_the_mission_faults(tmp_path):
    """Run the real emulator on the mapped config: the drop, reboot and weak motor happen."""
    mission = _mission(tmp_path, FAULTS)
    fleet = EmulatedFleet(config_from_dict(emulator_config(mission)))
    gcs = [Gcs(port, fleet) for port in fleet.ports()]
    fleet.start()
    endpoints = list(fleet.endpoints)  # stop() forgets them
    try:
        assert fleet.wait_until(2.0, timeout=20.0)
        for g in gcs:
            g.read(0.05)
    finally:
        fleet.stop()
        for g in gcs:
            g.close()
    healthy, faulty = fleet.vehicles
    assert faulty.reboots == 1 and healthy.reboots == 0
    assert faulty.plant.p.motor_factor == pytest.approx(0.9 * 0.8)
    assert healthy.plant.p.motor_factor == pytest.approx(0.9)
    to_gcs = 1  # FROM_VEHICLE
    drop = endpoints[1].link.counters
    assert drop.lost_dropped[to_gcs] > 0  # the drop window cut uav2's link
    assert endpoints[0].link.counters.lost_dropped[to_gcs] == 0
    healthy_link = endpoints[0].link.counters  # 40 % lost, the rest delayed (jitter)
    lost, delayed = healthy_link.lost_random[to_gcs], healthy_link.delayed[to_gcs]
    assert lost > 100 and 0.3 < lost / (lost + delayed) < 0.5


def test_faults_for_an_unknown_uav_name_the_key(tmp_path):
    with pytest.raises(MissionError) as err:
        _mission(tmp_path, '[faults]\n[[faults.vehicle]]\nuav = "uav7"\nreboot_at = 3.0\n')
    (problem,) = err.value.problems
    assert problem.startswith("faults.vehicle[0].uav: no UAV named 'uav7'")
    assert "uav1, uav2" in problem


def test_bad_fault_values_are_each_reported(tmp_path):
    text = """
[faults]
loss_to_vehicle_percent = 120.0
jitter = -1.0
[[faults.vehicle]]
uav = "uav1"
motor_factor = 0.1
[[faults.vehicle]]
uav = "uav1"
battery_drain_factor = 0.5
[[faults.vehicle]]
link_drop_at = 2.0
"""
    with pytest.raises(MissionError) as err:
        _mission(tmp_path, text)
    problems = "\n".join(err.value.problems)
    for key in ("faults.loss_to_vehicle_percent: must be <= 100",
                "faults.jitter: must be >= 0",
                "faults.vehicle[0].motor_factor: must be > 0.2",
                "faults.vehicle[1].battery_drain_factor: must be >= 1",
                "faults.vehicle[2].uav: is required"):
        assert key in problems, problems


def test_the_same_uav_twice_and_faults_without_the_emulator_are_refused(tmp_path):
    twice = '[faults]\n[[faults.vehicle]]\nuav = "uav1"\n[[faults.vehicle]]\nuav = "uav1"\n'
    with pytest.raises(MissionError, match=r"faults.vehicle\[1\].uav: 'uav1' has faults listed"):
        _mission(tmp_path, twice)
    real = mission_text(uavs=("uav1",), extra="[faults]\nlatency = 0.1\n").replace(
        "[sitl]\n", "[sitl]\nenabled = false\n")
    with pytest.raises(MissionError, match="only the bundled emulator injects faults"):
        write_mission(tmp_path, real)


def test_the_mission_reference_lists_every_per_uav_fault_key():
    doc = render()
    assert "## [faults]" in doc and "## [security]" in doc
    for name in VehicleFaultSettings.__dataclass_fields__:
        assert f"`{name}`" in doc
