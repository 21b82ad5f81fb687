"""The emulator's configuration: what the vehicles are and how the world disturbs them.

Why a schema of its own: the emulator must not import ``groundstation``, yet the ground station
writes a file for it (TOML or JSON, same keys). The sections are pydantic dataclasses declared
with :func:`~sitl_emulator.settings.setting` (default, bounds and doc string in one line);
:func:`config_from_dict` reports *every* problem at once, names its key path, and rejects
unknown keys so that a typo never silently falls back to a default. Angles are written in
degrees (``*_deg`` keys) and held in radians.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path
from typing import Any, ClassVar

from .errors import SitlConfigError
from .settings import (
    Messages,
    Problem,
    Section,
    describe,
    file_key,
    rules,
    section,
    setting,
    validate_file,
)

Vec3 = tuple[float, float, float]
VEHICLE_SPACING = 2.0  # m, east spacing of vehicles whose start is not given


class _Words(Messages):
    """How the emulator has always worded its problems."""

    top = "<top>"
    non_empty_strings = True

    def bound(self, op: str, bound: float, value: float) -> str:
        return f"must be {op} {bound:g}, got {value:g}"

    def angle_bound(self, bound: float) -> float:
        return math.degrees(bound)

    def number(self, raw: Any) -> str:
        return f"must be a finite number, got {raw!r}"

    not_finite = number

    def boolean(self, raw: Any) -> str:
        return "must be true or false"

    def string(self, raw: Any) -> str:
        return "must be a non-empty string"

    def tables(self, raw: Any) -> str:
        return "must be an array of tables"

    def vector(self, tp: Any, raw: Any, length: int | None, meta: dict) -> list[Problem]:
        ok = (isinstance(raw, list) and len(raw) == 3
              and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                      for v in raw))
        if not ok:
            return [("", f"must be an array of 3 finite numbers, got {raw!r}")]
        if meta.get("gt") == 0 and any(v <= 0 for v in raw):
            return [("", "every component must be > 0")]
        return []


class _Section(Section):
    MESSAGES: ClassVar[Messages] = _Words()


_opt = setting


@section
class MocapConfig(_Section):
    """The emulated motion-capture system (Vicon-like) that sends ODOMETRY."""

    rate: float = _opt(100.0, gt=0, le=1000, doc="ODOMETRY rate (Hz, simulation time)")
    position_noise: float = _opt(0.0005, ge=0, le=1, doc="std of white position noise (m)")
    attitude_noise: float = _opt(math.radians(0.1), angle=True, ge=0, le=math.radians(30),
                                 doc="std of attitude noise per axis")
    velocity_noise: float = _opt(0.01, ge=0, le=10, doc="std of velocity noise (m/s)")
    rate_noise: float = _opt(0.005, ge=0, le=10, doc="std of angular-rate noise (rad/s)")
    latency: float = _opt(0.005, ge=0, le=1, doc="delay from capture to sending (s)")
    dropout_rate: float = _opt(0.0, ge=0, lt=1, doc="long-run fraction of samples lost")
    dropout_duration: float = _opt(0.05, gt=0, le=10,
                                   doc="mean length of one dropout burst (s)")


@section
class DisturbanceConfig(_Section):
    """How the true vehicles and the air differ from what a controller assumes."""

    mass_factor: float = _opt(1.0, gt=0.2, le=5, doc="true dry mass / nominal mass")
    inertia_factor: float = _opt(1.0, gt=0.2, le=5, doc="true inertia / nominal inertia")
    drag_factor: float = _opt(1.0, ge=0, le=20, doc="true drag / nominal drag")
    motor_factor: float = _opt(1.0, gt=0.2, le=2,
                               doc="true motor thrust / nominal (below 1: weak motors)")
    wind_mean: Vec3 = _opt((0.0, 0.0, 0.0), doc="mean wind, ENU (m/s)")
    wind_gust_std: float = _opt(0.0, ge=0, le=20, doc="std of wind gusts per axis (m/s)")
    wind_gust_time: float = _opt(2.0, gt=0, le=600,
                                 doc="correlation time of the gusts (s)")


@section
class FaultConfig(_Section):
    """Faults of the radio link and the air, the same for every vehicle (all off by default).

    Times are simulation seconds. Loss and delay apply to whole UDP datagrams, as a radio or a
    congested network loses and delays them; a delayed datagram may overtake another (jitter).
    """

    loss_to_vehicle_percent: float = _opt(0.0, ge=0, le=100,
                                          doc="datagrams to the vehicles lost at random (%)")
    loss_from_vehicle_percent: float = _opt(0.0, ge=0, le=100,
                                            doc="datagrams from the vehicles lost at random (%)")
    latency: float = _opt(0.0, ge=0, le=5, doc="extra one-way delay of every datagram (s)")
    jitter: float = _opt(0.0, ge=0, le=5,
                         doc="random extra delay per datagram, uniform in [0, jitter] (s)")
    wind_factor: float = _opt(1.0, ge=0, le=20,
                              doc="wind (mean and gusts) relative to [disturbances] "
                                  "(above 1: stronger than nominal)")


@section
class VehicleConfig(_Section):
    """One emulated vehicle; vehicle i gets system id i + 1 and UDP port base_port + i."""

    start: Vec3 | None = _opt(None, doc="start (base pad) position, ENU (m); default: "
                                        f"vehicles in a row {VEHICLE_SPACING} m apart on x")
    yaw: float = _opt(0.0, angle=True, ge=-math.pi, le=math.pi,
                      doc="start heading, ENU (0 faces east, counter-clockwise)")
    mass_kg: float = _opt(1.5, gt=0.05, le=100, doc="nominal mass without material (kg)")
    hover_thrust: float = _opt(0.5, gt=0.05, lt=0.95,
                               doc="normalised thrust that hovers the nominal vehicle")
    hover_mass_kg: float = _opt(0.0, ge=0, le=200,
                                doc="mass (kg) that hover_thrust hovers, e.g. dry mass plus a "
                                    "full material load; 0: mass_kg")
    inertia: Vec3 = _opt((0.029, 0.029, 0.055), gt=0, doc="nominal principal inertia, FLU (kg m^2)")
    battery_wh: float = _opt(100.0, gt=0, le=10000, doc="battery capacity (Wh)")
    battery_cells: int = _opt(4, ge=1, le=14, doc="LiPo cells in series")
    battery_start: float = _opt(1.0, ge=0, le=1, doc="state of charge at start (0..1)")
    hover_power_w: float = _opt(250.0, gt=0, le=100000,
                                doc="electrical power to hover the nominal vehicle (W)")
    material_m3: float = _opt(0.0005, ge=0, le=1, doc="material load (m^3)")
    material_density: float = _opt(30.0, gt=0, le=10000, doc="material density (kg/m^3)")
    extruder_flow: float = _opt(1e-6, gt=0, le=1, doc="material flow while on (m^3/s)")
    # faults of this vehicle (docs/sitl.md, "Fault injection"); the defaults change nothing
    motor_factor: float = _opt(1.0, gt=0.2, le=2,
                               doc="this vehicle's thrust / nominal, on top of "
                                   "disturbances.motor_factor (below 1: a weak motor set)")
    battery_drain_factor: float = _opt(1.0, ge=1, le=100,
                                       doc="energy drawn / modelled, from battery_fault_at "
                                           "(above 1: the pack empties faster)")
    battery_resistance_factor: float = _opt(1.0, ge=1, le=100,
                                            doc="internal resistance / modelled, from "
                                                "battery_fault_at (above 1: sags more)")
    battery_fault_at: float = _opt(0.0, ge=0, doc="simulation time the battery fault starts (s)")
    link_drop_at: float = _opt(0.0, ge=0, doc="simulation time the link drops (s)")
    link_drop_duration: float = _opt(0.0, ge=0, le=86400,
                                     doc="length of the link drop, both directions (s); "
                                         "0: no drop")
    reboot_at: float = _opt(0.0, ge=0, doc="simulation time the autopilot reboots (s); 0: never")
    reboot_duration: float = _opt(2.0, gt=0, le=600,
                                  doc="silence while rebooting (s): no MAVLink, motors off")


@section
class FleetConfig(_Section):
    """Everything one emulator process runs."""

    vehicles: list[VehicleConfig] = _opt(default_factory=lambda: [VehicleConfig()],
                                         doc="array of [[vehicles]] tables, one per vehicle")
    speed: float = _opt(1.0, gt=0, doc="simulation speed factor (K times real time)")
    seed: int = _opt(0, ge=0, doc="random seed of noise, wind and dropouts")
    base_port: int = _opt(14540, ge=1024, le=65535, doc="UDP port of vehicle 0")
    host: str = _opt("127.0.0.1", doc="address the ground station listens on")
    physics_rate: float = _opt(250.0, ge=250, le=5000, doc="plant integration rate (Hz)")
    lockstep_lead: float = _opt(0.12, ge=0, le=10,
                                doc="the clock runs at most this far past a vehicle's last "
                                    "offboard setpoint (s of simulation time); 0: no lockstep")
    lockstep_max_wait: float = _opt(0.5, gt=0, le=10,
                                    doc="wall time the clock waits for a late setpoint before "
                                        "it gives up and the offboard-loss failsafe may act (s)")
    lockstep: bool = _opt(False, doc="strict lockstep: the clock never passes an odometry "
                                     "sample's time plus lockstep_latency before the ground "
                                     "station has answered it (docs/sitl.md); false: paced by "
                                     "the wall clock, with lockstep_lead")
    lockstep_latency: float = _opt(0.02, ge=0, le=1,
                                   doc="strict lockstep: modelled controller latency, the "
                                       "setpoint of sample t is applied at t + this (s)")
    lockstep_timeout: float = _opt(3.0, gt=0, le=600,
                                   doc="strict lockstep: wall time without an answer before a "
                                       "vehicle reports it and runs on (s)")
    lockstep_start_timeout: float = _opt(60.0, gt=0, le=3600,
                                         doc="strict lockstep: wall time the clock waits at "
                                             "the start for every vehicle's ground station (s)")
    service_time: float = _opt(0.0, ge=0, le=3600,
                               doc="a vehicle resting disarmed on the ground this long gets a "
                                   "fresh battery and a full material load (s); 0: never")
    mocap: MocapConfig = _opt(default_factory=MocapConfig, doc="[mocap] table")
    disturbances: DisturbanceConfig = _opt(default_factory=DisturbanceConfig,
                                           doc="[disturbances] table")
    faults: FaultConfig = _opt(default_factory=FaultConfig, doc="[faults] table")
    signing_key: str = _opt("", secret=True,
                            doc="MAVLink 2 signing secret, 64 hex digits (32 bytes); empty: "
                                "no signing. With a key, unsigned or wrongly signed commands "
                                "and setpoints are rejected and everything sent is signed")

    def cross_check(self) -> list[Problem]:
        n = len(self.vehicles)
        problems = []
        if n == 0:
            problems.append(("vehicles", "at least one vehicle is needed"))
        if n > 250:
            problems.append(("vehicles", "at most 250 vehicles (system ids 1..250)"))
        if self.base_port + n - 1 > 65535:
            problems.append(("base_port", f"{self.base_port} + {n} vehicles runs past port "
                             "65535"))
        return problems

    @classmethod
    def read_signing_key(cls, raw: Any) -> list[str]:
        """Check a hex key without ever echoing it: error messages end up in logs."""
        if not isinstance(raw, str):
            return ["must be a string of 64 hex digits"]
        if raw == "":
            return []
        try:
            key = bytes.fromhex(raw)
        except ValueError:
            return ["must be 64 hex digits (0-9, a-f); the value is not shown"]
        if len(key) != 32:
            return [f"must be 32 bytes (64 hex digits), got {len(key)} bytes; the value is "
                    "not shown"]
        return []

    def start_of(self, index: int) -> Vec3:
        """Start position of vehicle ``index`` (ENU), filling in the default row."""
        start = self.vehicles[index].start
        if start is None:
            return (VEHICLE_SPACING * index, 0.0, 0.0)
        return start

    def check(self) -> None:
        """Validate a programmatically built config the same way a file is validated.

        ``speed = math.inf`` (free running, for benchmarks) is allowed here but not in files.
        """
        plain = self if math.isfinite(self.speed) else dataclasses.replace(self, speed=1.0)
        config_from_dict(config_to_dict(plain))

    @property
    def signing_secret(self) -> bytes | None:
        """The 32-byte signing key, or None when signing is off."""
        return bytes.fromhex(self.signing_key) if self.signing_key else None

    def replace(self, **changes: Any) -> FleetConfig:
        return dataclasses.replace(self, **changes)


def fleet_of(count: int, **changes: Any) -> FleetConfig:
    """A config of ``count`` default vehicles, with top-level fields changed."""
    return FleetConfig(vehicles=[VehicleConfig() for _ in range(count)], **changes)


# --- loading ---------------------------------------------------------------------------------


def load_config(path: str | Path) -> FleetConfig:
    """Read a TOML (``.toml``) or JSON (``.json``) file into a validated :class:`FleetConfig`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SitlConfigError([f"cannot read the file: {exc.strerror or exc}"], str(path)) from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise SitlConfigError([f"not valid {path.suffix.lstrip('.') or 'TOML'}: {exc}"],
                              str(path)) from None
    if not isinstance(data, dict):
        raise SitlConfigError(["the top level must be a table/object"], str(path))
    return config_from_dict(data, source=str(path))


def config_from_dict(data: dict[str, Any], source: str = "config") -> FleetConfig:
    """Build and validate a config, raising :class:`SitlConfigError` with every problem."""
    config, problems = validate_file(FleetConfig, data)
    if problems:
        raise SitlConfigError(problems, source)
    return config


def config_to_dict(config: Any) -> dict[str, Any]:
    """The inverse of :func:`config_from_dict` (angles back in degrees, None left out)."""
    out: dict[str, Any] = {}
    for name, info in type(config).__pydantic_fields__.items():
        value = getattr(config, name)
        if value is None:
            continue
        if rules(info).get("angle"):
            value = math.degrees(value)
        if dataclasses.is_dataclass(value):
            value = config_to_dict(value)
        elif isinstance(value, list):
            value = [config_to_dict(v) for v in value]
        elif isinstance(value, tuple):
            value = list(value)
        out[file_key(name, info)] = value
    return out


def reference_rows() -> list[tuple[str, str, str]]:
    """(key, default, doc) of every key, for the documentation and its test."""
    rows = []
    for key, _tp, default, doc in describe(FleetConfig):
        if key == "vehicles":
            rows.extend((f"vehicles[].{k}", json.dumps(_plain(d)), dd)
                        for k, _t, d, dd in describe(VehicleConfig))
            continue
        rows.append((key, json.dumps(_plain(default)), doc))
    return rows


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value
