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
from .service import GroundCrew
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
            drag_factor=dist.drag_factor, motor_factor=dist.motor_factor * vc.motor_factor,
            hover_power=vc.hover_power_w, hover_mass=vc.hover_mass_kg),
            config.start_of(index), vc.yaw)
        self.battery = Battery(vc.battery_wh, vc.battery_cells, vc.battery_start, vc.hover_power_w)
        self.extruder = Extruder(vc.material_m3, vc.extruder_flow, vc.material_density)
        wf = config.faults.wind_factor
        self.wind = Wind(tuple(wf * c for c in dist.wind_mean), dist.wind_gust_std * wf,
                         dist.wind_gust_time, random.Random(seed + 1))
        self.mocap = Mocap(config.mocap, random.Random(seed + 2))
        self.crew = GroundCrew(config.service_time)
        self.params = Parameters(vc.hover_thrust, self.sysid)
        self.autopilot = Autopilot(self.plant, self.battery, self.params)
        self.time = 0.0
        self.boot_time = 0.0  # simulation time the autopilot last booted
        self.rebooting_until: float | None = None
        self.reboots = 0
        self._battery_fault_pending = (vc.battery_drain_factor != 1.0
                                       or vc.battery_resistance_factor != 1.0)
        self._reboot_at = vc.reboot_at if vc.reboot_at > 0 else None
        self._maybe_inject(0.0)

    @property
    def uptime(self) -> float:
        """Seconds since the autopilot booted (``time_boot_ms`` on the wire)."""
        return self.time - self.boot_time

    @property
    def rebooting(self) -> bool:
        return self.rebooting_until is not None

    def reboot(self, duration: float | None = None) -> None:
        """Reboot the autopilot now: motors off at once, silent for ``duration`` seconds, then
        back in Hold, disarmed, with its parameters kept and ``time_boot_ms`` from zero."""
        if self.rebooting:
            return
        self.autopilot.armed = False
        self.extruder.switch(False)
        self.rebooting_until = self.time + (self.config.reboot_duration if duration is None
                                            else duration)
        self.reboots += 1

    def _finish_reboot(self, now: float) -> None:
        old = self.autopilot
        self.autopilot = Autopilot(self.plant, self.battery, self.params)
        self.autopilot.now = now
        self.autopilot.log = old.log  # keep the history for tests and post-mortems
        self.autopilot.heartbeat_due = True
        self.boot_time = now
        self.rebooting_until = None

    def _maybe_inject(self, now: float) -> None:
        vc = self.config
        if self._battery_fault_pending and now >= vc.battery_fault_at:
            self._battery_fault_pending = False
            self.battery.inject_fault(vc.battery_drain_factor, vc.battery_resistance_factor)
        if self._reboot_at is not None and now >= self._reboot_at:
            self._reboot_at = None
            self.reboot()

    def step(self, now: float, dt: float) -> None:
        """Advance from ``now - dt`` to ``now`` (simulation seconds)."""
        self.time = now
        self._maybe_inject(now)
        if self.rebooting_until is not None and now >= self.rebooting_until:
            self._finish_reboot(now)
        ap = self.autopilot
        if self.rebooting:
            ap.now = now
            ap.armed = False
            ap.thrust_sp, ap.attitude_sp, ap.rate_sp = 0.0, ap.attitude_sp, None
        else:
            ap.update(now, dt)
        wind = self.wind.step(dt)
        plant = self.plant
        before = (plant.position, plant.attitude, plant.velocity, plant.rates)
        plant.step(dt, ap.thrust_sp, ap.attitude_sp, ap.rate_sp, ap.armed, wind,
                   self.battery.thrust_factor, self.extruder.material_mass)
        self.battery.step(plant.motor_power, dt)
        if self.extruder.step(dt):
            ap.say(Severity.WARNING, "Extruder: material exhausted, switched off")
        worn = (self.battery.soc < 0.95  # the crew does not swap a pack that only idled
                or self.extruder.remaining_m3 < 0.95 * self.extruder.load_m3)
        if self.crew.step(now, not ap.armed and plant.on_ground, worn):
            self.battery.soc = 1.0
            self.battery.inject_fault(1.0, 1.0)  # a fresh pack: an injected sag goes with the old
            self.extruder.remaining_m3 = self.extruder.load_m3
            self.extruder.ran_out = False
            ap.say(Severity.INFO, "Serviced: battery swapped, material refilled")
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
