"""The emulated vehicle without the network: plant, battery, extruder, wind, mocap, autopilot."""

from __future__ import annotations

import math
import random
import statistics

import pytest

from sitl_emulator import EmulatedFleet, VehicleConfig
from sitl_emulator.autopilot import Result
from sitl_emulator.battery import Battery
from sitl_emulator.config import DisturbanceConfig, FleetConfig, MocapConfig, fleet_of
from sitl_emulator.frames import (
    attitude_enu_flu_to_ned_frd,
    attitude_ned_frd_to_enu_flu,
    enu_to_ned,
    euler_ned_frd,
    ned_to_enu,
)
from sitl_emulator.mocap import Mocap
from sitl_emulator.plant import GRAVITY
from sitl_emulator.quat import from_euler, to_euler
from sitl_emulator.vehicle import EmulatedVehicle
from sitl_emulator.wind import Wind

DT = 1.0 / 500.0


def vehicle(vehicle_config: VehicleConfig | None = None, **config) -> EmulatedVehicle:
    return EmulatedVehicle(FleetConfig(vehicles=[vehicle_config or VehicleConfig()], **config), 0)


class Stepper:
    """Steps one vehicle on its own simulation clock."""

    def __init__(self, v: EmulatedVehicle) -> None:
        self.v = v
        self.t = 0.0

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / DT)):
            self.t += DT
            self.v.step(self.t, DT)


def airborne_offboard(v: EmulatedVehicle, thrust: float, height: float = 5.0) -> Stepper:
    """Armed, in offboard, level at ``height`` with the motors already at hover speed."""
    s = Stepper(v)
    ap = v.autopilot
    assert ap.arm() is Result.ACCEPTED
    yaw = to_euler(v.plant.attitude)[2]
    ap.offboard_setpoint(from_euler(0.0, 0.0, yaw), None, thrust)
    assert ap.set_mode(ap.mode.__class__.OFFBOARD) is Result.ACCEPTED
    v.plant.place((0.0, 0.0, height), from_euler(0.0, 0.0, yaw))
    v.plant.thrust = v.plant.p.nominal_weight
    return s


def hold_setpoint(s: Stepper, seconds: float, thrust: float) -> None:
    ap = s.v.autopilot
    for _ in range(round(seconds / 0.02)):
        ap.offboard_setpoint(ap.offboard.attitude, None, thrust)
        s.run(0.02)


def test_hover_thrust_hovers_the_nominal_vehicle_with_a_full_battery():
    v = vehicle(VehicleConfig(material_m3=0.0))  # nominal: no material on board
    s = airborne_offboard(v, 0.5)
    hold_setpoint(s, 1.0, 0.5)
    assert abs(v.plant.velocity[2]) < 0.02
    assert v.plant.position[2] == pytest.approx(5.0, abs=0.02)


def test_thrust_maps_from_mass_normalised_acceleration():
    """t = T / g * hover_thrust gives T (m/s^2) of specific thrust to the nominal vehicle."""
    v = vehicle(VehicleConfig(hover_thrust=0.4, material_m3=0.0))
    thrust_accel = 12.0
    s = airborne_offboard(v, thrust_accel / GRAVITY * 0.4)
    v.plant.thrust = v.plant.p.nominal_mass * thrust_accel
    hold_setpoint(s, 0.2, thrust_accel / GRAVITY * 0.4)
    climb_rate = v.plant.velocity[2]
    # the motors deliver T per nominal kilogram, scaled only by the pack's extra sag at this
    # higher current; the climb is a little less than T - g because of that and the drag
    specific_thrust = v.plant.thrust / v.plant.p.nominal_mass
    assert specific_thrust == pytest.approx(thrust_accel * v.battery.thrust_factor, rel=0.003)
    assert 0.97 < v.battery.thrust_factor < 1.0
    assert climb_rate / 0.2 == pytest.approx(thrust_accel - GRAVITY, rel=0.12)
    assert climb_rate / 0.2 < thrust_accel - GRAVITY


@pytest.mark.parametrize("make", [
    lambda: vehicle(disturbances=DisturbanceConfig(mass_factor=1.2)),
    lambda: vehicle(disturbances=DisturbanceConfig(motor_factor=0.85)),
    lambda: vehicle(VehicleConfig(battery_start=0.15)),
    lambda: vehicle(VehicleConfig(material_m3=0.005, material_density=30.0)),
], ids=["heavier", "weak-motors", "sagging-battery", "material-load"])
def test_the_same_command_climbs_less_on_a_handicapped_vehicle(make):
    v = make()
    s = airborne_offboard(v, 0.5)
    hold_setpoint(s, 1.0, 0.5)
    assert v.plant.velocity[2] < -0.2


def test_battery_drains_faster_and_sags_more_with_more_thrust():
    drops, voltages = [], []
    for thrust in (0.45, 0.55, 0.65):
        v = vehicle()
        s = airborne_offboard(v, thrust, height=50.0)
        hold_setpoint(s, 2.0, thrust)
        drops.append(1.0 - v.battery.soc)
        voltages.append(v.battery.voltage)
    assert drops[0] < drops[1] < drops[2]
    assert voltages[0] > voltages[1] > voltages[2]
    idle = vehicle()
    Stepper(idle).run(2.0)
    assert 0.0 < 1.0 - idle.battery.soc < drops[0] / 10  # avionics only


def test_battery_energy_accounting_matches_capacity():
    b = Battery(capacity_wh=10.0, cells=4, soc=1.0, hover_power=100.0)
    for _ in range(3600):
        b.step(94.0, 1.0)  # 100 W in total with the avionics, for an hour: 10 Wh are 36 s
        if b.soc <= 0:
            break
    assert b.consumed_j == pytest.approx(36000.0, rel=0.01)
    assert b.thrust_factor == 0.0


def test_floor_holds_a_resting_vehicle_and_catches_a_falling_one():
    v = vehicle(VehicleConfig(start=(1.0, 2.0, 0.3)))
    s = Stepper(v)
    s.run(1.0)
    assert v.plant.position == pytest.approx((1.0, 2.0, 0.3))
    v.plant.place((1.0, 2.0, 2.0))
    s.run(2.0)
    assert v.plant.position[2] == pytest.approx(0.3)
    assert v.plant.on_ground and v.autopilot.landed


def test_inner_attitude_loop_tracks_with_limited_rates():
    v = vehicle()
    s = airborne_offboard(v, 0.5, height=50.0)
    yaw = to_euler(v.plant.attitude)[2]
    target = from_euler(math.radians(30.0), 0.0, yaw + 1.0)
    peak_roll_rate = 0.0
    for _ in range(800):  # 1.6 s: four attitude time constants (0.4 s)
        v.autopilot.offboard_setpoint(target, None, 0.55)
        s.run(DT)
        peak_roll_rate = max(peak_roll_rate, abs(v.plant.rates[0]))
    roll, _pitch, new_yaw = to_euler(v.plant.attitude)
    assert roll == pytest.approx(math.radians(30.0), abs=math.radians(1.5))
    assert new_yaw == pytest.approx(yaw + 1.0, abs=0.05)
    assert peak_roll_rate <= math.radians(220.0) * 1.05  # the rate limit, plus the motor lag
    assert peak_roll_rate > math.radians(60.0)


def test_heavier_inertia_responds_slower():
    def roll_after(inertia_factor: float) -> float:
        v = vehicle(disturbances=DisturbanceConfig(inertia_factor=inertia_factor))
        s = airborne_offboard(v, 0.5, height=50.0)
        yaw = to_euler(v.plant.attitude)[2]
        for _ in range(50):
            v.autopilot.offboard_setpoint(from_euler(0.3, 0.0, yaw), None, 0.5)
            s.run(DT)
        return to_euler(v.plant.attitude)[0]

    assert roll_after(2.0) < roll_after(1.0)


def test_extruder_mass_decreases_and_material_runs_out():
    v = vehicle(VehicleConfig(material_m3=0.001, extruder_flow=1e-3, material_density=500.0))
    start_mass = v.truth().mass
    assert start_mass == pytest.approx(1.5 + 0.5)
    assert v.set_extruder(True)
    Stepper(v).run(0.5)
    assert v.truth().mass == pytest.approx(1.5 + 0.25, abs=1e-3)
    Stepper(v).run(0.6)
    assert not v.extruder.on and v.extruder.remaining_m3 == 0.0
    assert not v.set_extruder(True)
    assert any("material" in text for _t, _s, text in v.autopilot.log)


def test_wind_gusts_are_seeded_and_have_the_configured_spread():
    def series(seed: int) -> list[float]:
        w = Wind((1.0, 0.0, 0.0), 0.5, 0.5, random.Random(seed))
        return [w.step(0.01)[0] for _ in range(40000)]

    a, b, c = series(1), series(1), series(2)
    assert a == b and a != c
    assert statistics.fmean(a) == pytest.approx(1.0, abs=0.08)
    assert statistics.pstdev(a) == pytest.approx(0.5, rel=0.15)


def test_mocap_dropouts_come_in_bursts_of_the_configured_size():
    config = MocapConfig(rate=100.0, dropout_rate=0.1, dropout_duration=0.05)
    m = Mocap(config, random.Random(3))
    received = []
    pose = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for k in range(1, 100001):
        t = k * 0.01
        m.observe(t - 0.01, pose, t, pose)
        received.extend(s.capture_time for s in m.due(t + 1.0))
    lost = 1.0 - len(received) / 100000
    assert lost == pytest.approx(0.1, abs=0.015)
    bursts = [round((b - a) / 0.01) - 1 for a, b in zip(received, received[1:]) if b - a > 0.015]
    assert statistics.fmean(bursts) == pytest.approx(5.0, rel=0.15)  # 0.05 s at 100 Hz


def test_mocap_latency_delays_delivery_but_not_the_stamp():
    m = Mocap(MocapConfig(rate=100.0, latency=0.03, position_noise=0.0), random.Random(0))
    level = (1.0, 0.0, 0.0, 0.0)
    zero = (0.0, 0.0, 0.0)
    # one physics step from t = 0.004 to 0.012 moving 1 -> 3 m: the 0.010 sample sits between
    m.observe(0.004, ((1.0, 0.0, 0.0), level, zero, zero), 0.012,
              ((3.0, 0.0, 0.0), level, zero, zero))
    assert m.due(0.035) == []
    (sample,) = m.due(0.04)
    assert sample.capture_time == pytest.approx(0.01)
    assert sample.position[0] == pytest.approx(2.5)


def test_frames_convert_enu_flu_to_ned_frd():
    assert enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert ned_to_enu(enu_to_ned((1.0, 2.0, 3.0))) == (1.0, 2.0, 3.0)
    # facing east in ENU is yaw 90 deg in NED; FLU pitch up (negative about y) is NED pitch up
    roll, pitch, yaw = euler_ned_frd(from_euler(0.1, -0.2, 0.0))
    assert (roll, pitch, yaw) == pytest.approx((0.1, 0.2, math.pi / 2))
    q = from_euler(0.3, 0.2, 1.0)
    back = attitude_ned_frd_to_enu_flu(attitude_enu_flu_to_ned_frd(q))
    assert back == pytest.approx(q if q[0] >= 0 else tuple(-c for c in q))


def test_arming_checks_and_disarm_rules():
    v = vehicle()
    ap = v.autopilot
    v.plant.place(v.plant.position, from_euler(math.radians(20.0), 0.0, 0.0))
    assert ap.arm() is Result.DENIED
    assert "not level" in ap.log[-1][2]
    assert ap.arm(force=True) is Result.ACCEPTED
    assert ap.disarm() is Result.ACCEPTED
    v.plant.place(v.plant.position)
    assert ap.arm() is Result.ACCEPTED
    assert ap.takeoff(1.0) is Result.ACCEPTED
    s = Stepper(v)
    s.run(3.0)
    assert not v.plant.on_ground
    assert ap.disarm() is Result.DENIED
    assert ap.mode.name == "HOLD"


def test_critical_battery_in_the_air_lands_and_warns():
    v = vehicle(VehicleConfig(battery_start=0.2))
    ap = v.autopilot
    ap.arm()
    ap.takeoff(1.0)
    s = Stepper(v)
    s.run(3.0)
    v.battery.set_soc(0.12)
    s.run(0.1)
    assert any("Low battery" in text for _t, _s, text in ap.log)
    assert ap.mode.name in ("HOLD", "TAKEOFF")  # low: a warning only
    v.battery.set_soc(0.06)
    s.run(0.1)
    assert ap.mode.name == "LAND"
    assert "Critical battery" in ap.log[-1][2]
    s.run(6.0)
    assert v.plant.on_ground and not ap.armed


def test_armed_without_takeoff_disarms_itself():
    v = vehicle()
    v.autopilot.arm()
    Stepper(v).run(10.5)
    assert not v.autopilot.armed


def test_pacing_follows_speed_times_the_wall_clock():
    """With a fake wall clock the simulation time is exactly speed x the elapsed wall time."""
    wall = [0.0]

    def clock() -> float:
        wall[0] += 0.001
        return wall[0]

    fleet = EmulatedFleet(fleet_of(1, speed=7.0), network=False, clock=clock)
    start = wall[0]
    fleet.run(duration=3.0)
    assert fleet.time == pytest.approx(3.0)
    assert (wall[0] - start) * 7.0 == pytest.approx(3.0, rel=0.02)


def _run_seeded(seed: int) -> tuple:
    config = fleet_of(2, seed=seed, disturbances=DisturbanceConfig(wind_gust_std=1.0),
                      mocap=MocapConfig(dropout_rate=0.2, position_noise=0.01))
    fleet = EmulatedFleet(config, network=False)
    for v in fleet.vehicles:
        v.autopilot.arm()
        v.autopilot.takeoff(2.0)
    fleet.step(1500)
    samples = [tuple(s.position for s in v.mocap.due(fleet.time + 1.0)) for v in fleet.vehicles]
    return tuple(fleet.truth(i).position for i in range(2)), tuple(samples)


def test_a_seed_reproduces_wind_noise_and_dropouts_exactly():
    assert _run_seeded(5) == _run_seeded(5)
    assert _run_seeded(5) != _run_seeded(6)
    truth, samples = _run_seeded(5)
    assert truth[0] != truth[1]  # each vehicle has its own random streams
    assert 0 < len(samples[0]) < 600  # 6 s at 100 Hz with 20 % of it lost


def test_return_flies_home_and_lands_but_not_from_the_ground():
    v = vehicle()
    ap = v.autopilot
    assert ap.return_home() is Result.DENIED
    ap.arm()
    ap.takeoff(1.0)
    s = Stepper(v)
    s.run(3.0)
    v.plant.place((4.0, 3.0, 1.5))
    assert ap.return_home() is Result.ACCEPTED
    s.run(15.0)
    assert math.hypot(*v.plant.position[:2]) < 0.4
    assert v.plant.on_ground and not ap.armed


@pytest.mark.parametrize("timeout, armed_after_15_s", [(10.0, False), (0.0, True), (-1.0, True)])
def test_com_disarm_prflt_as_px4_defines_it(timeout: float, armed_after_15_s: bool):
    """Armed on the ground without taking off: disarmed after COM_DISARM_PRFLT seconds, and
    never when it is 0 or less (PX4: off), not at once."""
    fleet = EmulatedFleet(fleet_of(1), network=False)
    ap = fleet.vehicles[0].autopilot
    assert fleet.vehicles[0].params.set("COM_DISARM_PRFLT", timeout)
    assert ap.arm().name == "ACCEPTED"
    fleet.step(int(0.5 * fleet.config.physics_rate))
    assert ap.armed  # never at once
    fleet.step(int(15.0 * fleet.config.physics_rate))
    assert ap.armed is armed_after_15_s
