"""A print flight without a network: the emulator's vehicle, the pilot's observer and NMPC.

Why: a slow instability of the closed loop (the ground station's NMPC and disturbance observer
around the emulated vehicle's true dynamics, varying mass, drag, gusts and its inner attitude
loops) takes minutes of vehicle time to show and depends on nothing but the loop itself. Flying
it through MAVLink at a sped-up wall-clock rate makes the result depend on the machine's load;
here the plant, the mocap, the observer and the controller are stepped on one simulated clock,
so a run is deterministic and takes seconds.

The control path is the pilot's (groundstation/fleet/flight/pilot.py) up to the transport: a control
step on the first mocap sample at or after each control instant, the observer updated with that
sample, the NMPC solved with its estimate, the setpoint converted by ``fleet.frames`` to the
MAVLink attitude and thrust the emulator's endpoint would receive. The setpoint reaches the
autopilot ``delay`` seconds of vehicle time after the sample was delivered (the modelled
odometry-to-setpoint latency; optionally jittered, and samples can be delayed or reordered to
test the observer).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from groundstation.control.controller import NmpcController
from groundstation.control.disturbance import DisturbanceObserver
from groundstation.control.model import ModelParameters
from groundstation.fleet.link import frames
from groundstation.mission.schema import NmpcSettings
from sitl_emulator.autopilot import Result
from sitl_emulator.config import DisturbanceConfig, FleetConfig, MocapConfig, VehicleConfig
from sitl_emulator.frames import attitude_ned_frd_to_enu_flu
from sitl_emulator.quat import from_euler
from sitl_emulator.vehicle import EmulatedVehicle

PHYSICS_DT = 1.0 / 250.0  # the emulator's default physics rate


@dataclass
class FlightRecord:
    """What the flight did, sampled at each control step (vehicle time)."""

    t: list[float] = field(default_factory=list)
    position: list[np.ndarray] = field(default_factory=list)
    reference: list[np.ndarray] = field(default_factory=list)
    inputs: list[np.ndarray] = field(default_factory=list)
    estimate: list[np.ndarray] = field(default_factory=list)
    residual: list[np.ndarray] = field(default_factory=list)  # true unmodelled acceleration
    statuses: list[str] = field(default_factory=list)
    extruding: list[bool] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in
                ("t", "position", "reference", "inputs", "estimate", "residual", "extruding")}

    def error(self) -> np.ndarray:
        """Body tracking error (k, 3), m."""
        return np.asarray(self.position) - np.asarray(self.reference)


@dataclass
class PaperVehicle:
    """The paper mission's emulated UAV (missions/paper_rectangle.toml, uav1)."""

    mass_kg: float = 5.0  # with a full load; hover thrust calibrated for it
    material_m3: float = 0.06
    material_density: float = 30.0
    flow_m3_s: float = 0.1 * 0.02 * 0.1  # bead width x layer height x print speed
    mass_factor: float = 1.1
    drag_factor: float = 1.2
    wind_gust_std: float = 0.5
    mocap_latency: float = 0.01
    position_noise: float = 0.001
    attitude_noise: float = math.radians(0.2)
    seed: int = 0

    def build(self, start: np.ndarray) -> EmulatedVehicle:
        config = FleetConfig(
            vehicles=[VehicleConfig(
                start=(float(start[0]), float(start[1]), 0.0),
                mass_kg=self.mass_kg - self.material_m3 * self.material_density,
                hover_mass_kg=self.mass_kg, hover_thrust=0.5, material_m3=self.material_m3,
                material_density=self.material_density, extruder_flow=self.flow_m3_s)],
            seed=self.seed,
            mocap=MocapConfig(rate=100.0, position_noise=self.position_noise,
                              attitude_noise=self.attitude_noise, latency=self.mocap_latency),
            disturbances=DisturbanceConfig(mass_factor=self.mass_factor,
                                           drag_factor=self.drag_factor,
                                           wind_gust_std=self.wind_gust_std))
        return EmulatedVehicle(config, 0)


def paper_settings(**changes: object) -> NmpcSettings:
    """The paper mission's [nmpc] table (its time budget is a wall-clock limit: lifted here)."""
    base = dict(dt=0.05, horizon=40, q_x=[15, 15, 25, 4, 4, 4, 8, 8], q_u=[3, 15, 15],
                q_du=[3, 15, 15], u_min=[3.0, -0.2, -0.2], u_max=[15.5, 0.2, 0.2],
                rate_max=0.04, time_budget=10.0)
    base.update(changes)
    return NmpcSettings(**base)


def fly(path: object, duration: float, *, settings: NmpcSettings | None = None,
        vehicle: PaperVehicle | None = None, delay: float = 0.0, delay_jitter: float = 0.0,
        extrude: Callable[[float], bool] | None = None, bandwidth: float | None = None,
        sample_filter: Callable[[float], str] | None = None, seed: int = 0,
        observer: bool = True, control_period: float | None = None) -> FlightRecord:
    """Fly ``path`` (a ReferencePath: sample(t) -> p, v) for ``duration`` s of vehicle time.

    ``delay``: vehicle time from a sample's delivery to its setpoint reaching the autopilot,
    plus up to ``delay_jitter`` at random. ``sample_filter(t)`` may return "drop" (the sample
    never arrives) or "late" (it arrives after its successor) for the sample captured at t.
    """
    settings = settings or paper_settings()
    vehicle = vehicle or PaperVehicle()
    rng = random.Random(seed)
    controller = NmpcController(settings)
    model = ModelParameters.from_settings(settings)
    gain = settings.disturbance_bandwidth if bandwidth is None else bandwidth
    obs = DisturbanceObserver(model, gain, settings.disturbance_limit)
    p0, _ = path.sample(np.array([0.0]))
    p0 = np.asarray(p0[0], dtype=float)
    v = vehicle.build(p0)
    _airborne_at(v, p0)
    dt_control = settings.dt if control_period is None else control_period
    g = settings.gravity
    hover_throttle = 0.5
    pending: list[tuple[float, tuple, float]] = []  # (apply at, attitude, throttle)
    held: list = []  # samples held back to arrive late
    rec = FlightRecord()
    next_control: float | None = None
    last_t = -math.inf
    steps = int(round(duration / PHYSICS_DT))
    t = 0.0
    extruder_on = False
    for k in range(1, steps + 1):
        t = k * PHYSICS_DT
        want = bool(extrude(t)) if extrude is not None else False
        if want != extruder_on:
            v.set_extruder(want)
            extruder_on = want
        while pending and pending[0][0] <= t + 1e-12:
            _, q_sp, throttle = pending.pop(0)
            v.autopilot.offboard_setpoint(q_sp, None, throttle)
        v.step(t, PHYSICS_DT)
        arrived = []
        for s in v.mocap.due(t):
            verdict = sample_filter(s.capture_time) if sample_filter is not None else ""
            if verdict == "drop":
                continue
            if verdict == "late":
                held.append(s)
                continue
            arrived.append(s)
            arrived.extend(held)  # the held sample arrives just after its successor
            held.clear()
        for s in arrived:
            ts = s.capture_time
            x = _model_state(s)
            if ts <= last_t:  # overtaken: the pilot neither controls nor estimates on it
                continue
            last_t = ts
            if next_control is not None and ts + 1e-9 < next_control:
                continue
            d = obs.estimate(ts, x) if observer else np.zeros(3)
            out = controller.step(ts, x, path, disturbance=d if observer else None)
            u = np.asarray(out.u, dtype=float)
            obs.applied(ts, x, u)
            r, p, y = frames.attitude_setpoint_ned(u[1], u[2], 0.0)
            q_sp = attitude_ned_frd_to_enu_flu(tuple(frames.euler_ned_to_quat(r, p, y)))
            throttle = frames.thrust_to_normalised(u[0], g, hover_throttle)
            lag = delay + (rng.uniform(0.0, delay_jitter) if delay_jitter > 0 else 0.0)
            pending.append((t + lag, q_sp, throttle))
            pending.sort(key=lambda e: e[0])
            base = ts if next_control is None else next_control
            next_control = max(base + dt_control, ts + 0.5 * dt_control)
            p_ref, _ = path.sample(np.array([ts]))
            rec.t.append(ts)
            rec.position.append(x[:3].copy())
            rec.reference.append(np.asarray(p_ref[0], dtype=float))
            rec.inputs.append(u.copy())
            rec.estimate.append(np.asarray(d, dtype=float).copy())
            rec.residual.append(_residual(v, u, x, model))
            rec.statuses.append(str(out.stats.exit_status))
            rec.extruding.append(extruder_on)
    return rec


def _airborne_at(v: EmulatedVehicle, p: np.ndarray) -> None:
    """Armed, in offboard, level and at rest at ``p`` with the motors at hover."""
    ap = v.autopilot
    assert ap.arm() is Result.ACCEPTED
    ap.offboard_setpoint(from_euler(0.0, 0.0, 0.0), None, 0.5)
    assert ap.set_mode(ap.mode.__class__.OFFBOARD) is Result.ACCEPTED
    v.plant.place((float(p[0]), float(p[1]), float(p[2])), from_euler(0.0, 0.0, 0.0))
    v.plant.thrust = v.plant.p.nominal_weight


def _model_state(sample: object) -> np.ndarray:
    roll, pitch = frames.model_roll_pitch(np.asarray(sample.attitude, dtype=float))
    return np.array([*sample.position, *sample.velocity, roll, pitch], dtype=float)


def _residual(v: EmulatedVehicle, u: np.ndarray, x: np.ndarray,
              model: ModelParameters) -> np.ndarray:
    """The acceleration the NMPC's model does not explain right now (the true disturbance):
    the plant's true acceleration minus the model's for the same state and input."""
    ax, ay, az = v.plant.acceleration
    true_accel = np.array([ax, ay, az - 9.80665])
    roll, pitch = x[6], x[7]
    thrust = u[0]
    predicted = np.array([
        thrust * math.sin(pitch) * math.cos(roll) - model.drag[0] * x[3],
        -thrust * math.sin(roll) - model.drag[1] * x[4],
        thrust * math.cos(pitch) * math.cos(roll) - model.gravity - model.drag[2] * x[5],
    ])
    return true_accel - predicted
