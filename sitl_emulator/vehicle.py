"""One emulated vehicle: plant, battery, extruder, wind, mocap and autopilot stepped together."""

from __future__ import annotations

import random
from dataclasses import dataclass

from .autopilot import Autopilot, Severity
from .battery import Battery
from .config import FleetConfig
from .extruder import Extruder
from .mocap import Mocap
from .params import Parameters
from .plant import PlantParameters, QuadrotorPlant
from .quat import Quat, Vec
from .wind import Wind


@dataclass(frozen=True)
class TrueState:
    """A snapshot of the ground truth (ENU world, FLU body), for tests and benchmarks."""

    time: float
    position: Vec
    velocity: Vec
    attitude: Quat
    rates: Vec
    on_ground: bool
    armed: bool
    mode: str
    battery_soc: float
    battery_voltage: float
    mass: float
    material_m3: float
    extruding: bool
    wind: Vec


class EmulatedVehicle:
    """Vehicle ``index`` of a fleet: system id ``index + 1``."""

    def __init__(self, config: FleetConfig, index: int) -> None:
        vc = config.vehicles[index]
        dist = config.disturbances
        self.index = index
        self.sysid = index + 1
        self.config = vc
        # one stream of random numbers per purpose, so that e.g. changing the mocap rate does not
        # change the wind a seeded run sees
        seed = config.seed * 1000003 + index * 7919
        self.plant = QuadrotorPlant(PlantParameters(
            nominal_mass=vc.mass_kg, hover_thrust=vc.hover_thrust, inertia_nominal=vc.inertia,
            mass_factor=dist.mass_factor, inertia_factor=dist.inertia_factor,
            drag_factor=dist.drag_factor, motor_factor=dist.motor_factor,
            hover_power=vc.hover_power_w, hover_mass=vc.hover_mass_kg),
            config.start_of(index), vc.yaw)
        self.battery = Battery(vc.battery_wh, vc.battery_cells, vc.battery_start, vc.hover_power_w)
        self.extruder = Extruder(vc.material_m3, vc.extruder_flow, vc.material_density)
        self.wind = Wind(dist.wind_mean, dist.wind_gust_std, dist.wind_gust_time,
                         random.Random(seed + 1))
        self.mocap = Mocap(config.mocap, random.Random(seed + 2))
        self.params = Parameters(vc.hover_thrust, self.sysid)
        self.autopilot = Autopilot(self.plant, self.battery, self.params)
        self.time = 0.0

    def step(self, now: float, dt: float) -> None:
        """Advance from ``now - dt`` to ``now`` (simulation seconds)."""
        self.time = now
        ap = self.autopilot
        ap.update(now, dt)
        wind = self.wind.step(dt)
        plant = self.plant
        before = (plant.position, plant.attitude, plant.velocity, plant.rates)
        plant.step(dt, ap.thrust_sp, ap.attitude_sp, ap.rate_sp, ap.armed, wind,
                   self.battery.thrust_factor, self.extruder.material_mass)
        self.battery.step(plant.motor_power, dt)
        if self.extruder.step(dt):
            ap.say(Severity.WARNING, "Extruder: material exhausted, switched off")
        self.mocap.observe(now - dt, before, now,
                           (plant.position, plant.attitude, plant.velocity, plant.rates))

    def set_extruder(self, on: bool) -> bool:
        ok = self.extruder.switch(on)
        if not ok:
            self.autopilot.say(Severity.WARNING, "Extruder: no material left")
        return ok

    def truth(self) -> TrueState:
        p = self.plant
        return TrueState(
            time=self.time, position=p.position, velocity=p.velocity, attitude=p.attitude,
            rates=p.rates, on_ground=p.on_ground, armed=self.autopilot.armed,
            mode=self.autopilot.mode.name, battery_soc=self.battery.soc,
            battery_voltage=self.battery.voltage,
            mass=p.p.dry_mass + self.extruder.material_mass,
            material_m3=self.extruder.remaining_m3, extruding=self.extruder.on,
            wind=self.wind.velocity)
