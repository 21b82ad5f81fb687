"""The mission: one typed object holding everything a print needs.

Each section is a frozen pydantic dataclass; its fields carry their bounds and docs, declared
with ``setting()`` in one line (``sitl_emulator/settings.py`` says how a file is read).
Lengths are metres, times seconds, masses kilograms, volumes cubic metres, angles radians
(written in TOML as ``*_deg`` in degrees). Defaults are the paper's values (ICRA 2024, "On
Experimental Emulation of Printability and Fleet Aware Generic Mesh Decomposition for Enabling
Aerial 3D Printing") wherever the paper gives one.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from sitl_emulator.settings import Problem, Section, section, setting

from ..errors import MissionError

Vec3 = tuple[float, float, float]


@section
class MeshSettings(Section):
    """The structure to print."""

    path: Path = setting(doc="STL, OBJ, PLY or 3MF file, relative to the mission file")
    units: Literal["m", "cm", "mm"] = setting("m", doc="length unit of the mesh file")
    offset: Vec3 = setting((0.0, 0.0, 0.0), length=3, doc="where the mesh origin goes, ENU (m)")
    on_floor: bool = setting(False, doc="first drop the mesh so its lowest point is at z = 0, "
                                        "then apply offset")

    def cross_check(self) -> list[Problem]:
        if not self.path.is_file():
            return [("path", f"file not found: {self.path}")]
        return []


@section
class ExtruderSettings(Section):
    """The extruder arm below each UAV and the emulated deposition."""

    length: float = setting(0.5, gt=0, le=5, doc="l_ex: tip straight below the body (m)")
    bbox_height: float = setting(0.5, gt=0, doc="h of the extruder's bounding rectangle (m)")
    bbox_length: float = setting(0.5, gt=0, doc="l of the extruder's bounding rectangle (m)")
    marker_radius: float = setting(0.003, gt=0, doc="radius of an emulated deposition marker (m)")
    spray_offset: float = setting(0.1, ge=0, doc="markers sit this far below the tip (m)")


@section
class UavSettings(Section):
    """One vehicle of the fleet."""

    name: str = setting(doc="unique name shown in logs and the console")
    material_m3: float = setting(gt=0, doc="material load carried per sortie (m^3)")
    base: Vec3 = setting(length=3, doc="home pad position, ENU (m)")
    battery_wh: float = setting(100.0, gt=0, doc="usable battery energy per sortie (Wh)")
    mass_kg: float = setting(3.0, gt=0, doc="take-off mass with a full material load (kg): "
                             "what the hover thrust is calibrated for")
    hover_thrust: float = setting(0.5, gt=0, lt=1, doc="normalised throttle that hovers")
    address: str = setting("", doc="MAVLink address of a real vehicle, e.g. udpin://0.0.0.0:14540; "
                                    "empty: the bundled emulator provides it")
    system_id: int = setting(0, ge=0, le=255, doc="the vehicle's MAVLink system id; heartbeats "
                             "of other ids on its address are ignored (0: its place in the "
                             "fleet, 1 for the first UAV, as the emulator numbers them)")


@section
class FleetSettings(Section):
    """The UAVs that share the print."""

    uavs: list[UavSettings] = setting(default_factory=list, doc="array of [[fleet.uavs]] tables")
    material_density: float = setting(30.0, gt=0, doc="deposited material density (kg/m^3)")

    def cross_check(self) -> list[Problem]:
        problems = []
        if not self.uavs:
            problems.append(("uavs", "the fleet needs at least one UAV"))
        for i, u in enumerate(self.uavs):
            load = u.material_m3 * self.material_density
            if load >= 0.8 * u.mass_kg:
                problems.append((f"uavs[{i}].mass_kg", f"{u.mass_kg} kg cannot carry "
                                 f"{load:.2f} kg of material (material_m3 x material_density)"))
        ids = [u.system_id or i + 1 for i, u in enumerate(self.uavs)]
        addresses = [u.address for u in self.uavs]
        for i, (sid, addr) in enumerate(zip(ids, addresses)):
            if any(ids[j] == sid and addresses[j] == addr for j in range(i)):
                problems.append((f"uavs[{i}].system_id", f"{sid} on the same address as an "
                                 "earlier UAV: two UAVs would be the same vehicle"))
        names = [u.name for u in self.uavs]
        for i, name in enumerate(names):
            if names.index(name) != i:
                problems.append((f"uavs[{i}].name", f"{name!r} is used twice"))
        return problems


@section
class SearchSettings(Section):
    """Beam search for the planar cuts (paper Sec. 'Chunks Generation')."""

    normals: int = setting(64, ge=1, le=4096, doc="normals sampled on the sphere cap")
    plane_spacing: float = setting(0.05, gt=0, doc="delta: offset between parallel planes (m)")
    w_inner: int = setting(4, ge=1, doc="best children kept per expanded tree")
    w_outer: int = setting(4, ge=1, doc="best trees kept per iteration")
    phi_conn_max: float = setting(math.radians(45.0), angle=True, gt=0, le=math.pi / 2,
                                  doc="phi_conn_max: cut slope limit for chunk connectivity")
    g_disp: float = setting(200.0, ge=0, doc="G_disp: weight of the volume dispersion")
    g_part: float = setting(10.0, ge=0, doc="G_part: reward per seed chunk")
    g_faces: float = setting(20.0, ge=0, doc="G_faces: reward per positive face of a seed")
    g_fleet: float = setting(0.0, ge=0, doc="fleet-aware term: weight of the tree's bound on the "
                             "parallel makespan (share of the sequential time); 0: the paper's")
    max_cuts: int = setting(0, ge=0, le=64, doc="give up after this many cuts; 0 = auto: "
                                                "at least 12, more for a mesh that needs many "
                                                "chunks (its volume over the largest load)")
    min_chunk_volume: float = setting(1e-6, ge=0, doc="ignore slivers smaller than this (m^3)")
    seed: int = setting(0, ge=0, doc="random seed of the normal sampling")
    restarts: int = setting(1, ge=1, le=64, doc="searches from seeds seed..seed+restarts-1 "
                                                "(two at a time), the best plan wins")
    workers: int = setting(0, ge=0, doc="parallel workers for candidate evaluation, 0 = auto")


@section
class SlicerSettings(Section):
    """Chunks to G-code to timed paths (paper Sec. 'UAV Execution')."""

    backend: Literal["builtin", "cura", "prusa"] = setting("builtin", doc="which slicer")
    layer_height: float = setting(0.02, gt=0, le=0.2, doc="layer height (m), one world-z grid")
    bead_width: float = setting(0.025, gt=0, le=0.3, doc="extruded bead width (m)")
    perimeters: int = setting(1, ge=1, le=20, doc="closed perimeters per layer")
    infill_density: float = setting(0.0, ge=0, le=1, doc="infill density 0..1")
    infill_angle: float = setting(math.radians(45.0), angle=True, doc="infill direction")
    # the upper limits are what a print UAV can track while extruding; beyond them the paths
    # overshoot their corners by metres and nothing useful is printed
    print_speed: float = setting(0.1, gt=0, le=1.0,
                                 doc="constant tip speed while extruding (m/s)")
    travel_speed: float = setting(0.3, gt=0, le=3.0, doc="speed of non-extruding moves (m/s)")
    max_acceleration: float = setting(0.5, gt=0, le=5.0,
                                      doc="acceleration limit of the path (m/s^2)")
    travel_lift: float = setting(0.05, ge=0, le=1.0,
                                 doc="lift above printed material on travel (m)")
    safe_height: float = setting(1.0, gt=0, le=10.0,
                                 doc="approach/departure height above the chunk (m)")
    layer_hover: float = setting(1.0, ge=0, le=60.0, doc="hover time at each layer change (s)")
    infill_alternate: bool = setting(True, doc="turn the infill direction 90 deg every layer")
    infill_overlap: float = setting(0.15, ge=0, le=1,
                                    doc="infill overlap with the innermost perimeter (beads)")
    filament_diameter: float = setting(0.00175, gt=0,
                                       doc="virtual filament diameter that scales G-code E (m)")
    chord_tolerance: float = setting(0.002, gt=0, doc="max error of linearised G2/G3 arcs (m)")
    corner_tolerance: float = setting(0.01, ge=0, doc="how far the path may round a printing "
                                                      "corner to keep its speed constant (m)")
    path_dt: float = setting(0.02, gt=0, le=1, doc="time step of the sampled UAV path (s)")
    cura_engine: str = setting("CuraEngine", doc="CuraEngine executable (name or path)")
    cura_definitions: str = setting("", doc="folder holding fdmprinter.def.json; empty: "
                                            "search the usual install places")
    prusa_slicer: str = setting("prusa-slicer", doc="PrusaSlicer executable (name or path)")
    external_timeout: float = setting(300.0, gt=0, doc="time limit of an external slicer run (s)")


@section
class NmpcSettings(Section):
    """The NMPC of the paper (Sec. 'UAV Motion Planning Framework'); radians, SI."""

    dt: float = setting(0.05, gt=0, doc="sampling time (s)")
    horizon: int = setting(40, ge=2, le=400, doc="prediction steps N")
    q_x: list[float] = setting(default_factory=lambda: [15, 15, 25, 4, 4, 4, 8, 8], length=8,
                               ge=0, doc="Q_x diagonal: p(3), v(3), roll, pitch")
    q_u: list[float] = setting(default_factory=lambda: [3, 15, 15], length=3, ge=0,
                               doc="Q_u diagonal: T, roll_ref, pitch_ref")
    q_du: list[float] = setting(default_factory=lambda: [3, 15, 15], length=3, ge=0,
                                doc="Q_du diagonal")
    u_min: list[float] = setting(default_factory=lambda: [3.0, -0.2, -0.2], length=3,
                                 doc="lower input bounds: T (m/s^2), roll_ref, pitch_ref (rad)")
    u_max: list[float] = setting(default_factory=lambda: [15.5, 0.2, 0.2], length=3,
                                 doc="upper input bounds")
    rate_max: float = setting(0.04, gt=0, doc="|delta roll_ref|, |delta pitch_ref| per step (rad)")
    drag: list[float] = setting(default_factory=lambda: [0.1, 0.1, 0.2], length=3, ge=0,
                                doc="A_x, A_y, A_z linear damping (1/s)")
    tau_roll: float = setting(0.4, gt=0, doc="roll time constant (s)")
    tau_pitch: float = setting(0.47, gt=0, doc="pitch time constant (s)")
    k_roll: float = setting(1.0, gt=0, doc="roll gain")
    k_pitch: float = setting(1.0, gt=0, doc="pitch gain")
    gravity: float = setting(9.81, gt=0, doc="g (m/s^2)")
    backend: Literal["embedded", "open"] = setting(
        "embedded", doc="NMPC solver: embedded (numba PANOC) or open (OpEn's Rust, built by "
                        "make setup; see docs/nmpc.md)")
    max_iterations: int = setting(500, ge=1, doc="inner PANOC iterations per solve")
    tolerance: float = setting(1e-5, gt=0, doc="PANOC fixed-point residual tolerance")
    time_budget: float = setting(0.02, gt=0, doc="wall-time budget per solve (s)")
    disturbance_bandwidth: float = setting(1.0, ge=0, le=20, doc="offset-free tracking: observer "
                                      "bandwidth (1/s, independent of the control rate; 1.0 "
                                      "is 0.05 per step at 20 Hz), 0 = the paper's plain NMPC")
    disturbance_limit: float = setting(6.0, ge=0, doc="largest estimated disturbance (m/s^2)")
    preset: Literal["none", "paper"] = setting("none", doc="\"paper\": the paper's controller "
                                               "exactly, whatever the other [nmpc] settings say")
    estimator: Literal["integrator", "kalman"] = setting(
        "integrator", doc="disturbance estimate: the integrating observer "
                          "(disturbance_bandwidth) or the Kalman filter with a gust model "
                          "(gust_*, bias_rate...)")
    gust_std: float = setting(0.3, gt=0, doc="kalman: stationary std of the gust acceleration "
                                             "(m/s^2)")
    gust_time: float = setting(1.5, gt=0, doc="kalman: correlation time of the gusts (s)")
    bias_rate: float = setting(0.05, ge=0, doc="kalman: random walk of the slow disturbance "
                                               "(m/s^2 per sqrt(s))")
    accel_noise: float = setting(0.01, gt=0, doc="kalman: unmodelled acceleration noise "
                                                "(m/s^2 per sqrt(Hz))")
    velocity_noise: float = setting(0.01, gt=0, doc="kalman: std of a measured velocity (m/s)")
    feedforward: bool = setting(False, doc="attitude and thrust references from the reference "
                                           "acceleration and the disturbance (not level hover)")
    tip_length: float = setting(0.0, ge=0, le=5, doc="tip compensation: the tracked point "
                                                     "hangs this far along the thrust axis (m; "
                                                     "the extruder length), 0: the body")
    delay: float = setting(0.0, ge=0, le=0.5, doc="delay compensation: the state is predicted "
                                                  "this far forward, measurement to input "
                                                  "acting (s)")
    max_outer_iterations: int = setting(10, ge=1, le=100, doc="ALM outer iterations per solve")
    initial_tolerance: float = setting(1e-4, gt=0,
                                       doc="PANOC tolerance of the first ALM inner problem")
    inner_tolerance_update_factor: float = setting(0.1, gt=0, le=1,
                                                   doc="inner tolerance shrink per ALM iteration")
    constraints_tolerance: float = setting(1e-4, gt=0,
                                           doc="ALM delta: rate-limit violation accepted (rad)")
    initial_penalty: float = setting(10.0, ge=1, doc="ALM penalty c of a cold start")
    penalty_update_factor: float = setting(5.0, gt=1, doc="ALM penalty growth factor")
    sufficient_decrease_coefficient: float = setting(
        0.1, gt=0, lt=1, doc="keep the penalty when ||y+ - y|| shrank below this fraction")
    max_penalty: float = setting(1e8, ge=1, doc="cap of the ALM penalty")
    lbfgs_memory: int = setting(10, ge=1, le=100, doc="L-BFGS memory of PANOC")
    open_rust_dir: str = setting("", doc="cache folder of OpEn's built solvers (backend open); "
                                         "empty: .cache/open of the checkout")

    def cross_check(self) -> list[Problem]:
        return [
            (f"u_min[{i}]", f"must be < u_max[{i}] ({lo} >= {hi})")
            for i, (lo, hi) in enumerate(zip(self.u_min, self.u_max))
            if lo >= hi
        ]


@section
class SitlSettings(Section):
    """The bundled emulator and the disturbances it applies (ignored for real vehicles)."""

    enabled: bool = setting(True, doc="start the bundled sitl_emulator for the fleet")
    speed: float = setting(10.0, gt=0, le=1000, doc="simulation speed factor")
    seed: int = setting(0, ge=0, doc="random seed of noise, wind and dropouts")
    base_port: int = setting(14540, ge=1024, le=65000, doc="UDP port of vehicle 0")
    odometry_rate: float = setting(100.0, gt=0, le=1000, doc="mocap odometry rate (Hz)")
    mocap_position_noise: float = setting(0.001, ge=0, doc="std of mocap position noise (m)")
    mocap_attitude_noise: float = setting(math.radians(0.2), angle=True, ge=0,
                                          doc="std of mocap attitude noise")
    mocap_latency: float = setting(0.01, ge=0, doc="mocap latency (s)")
    mocap_dropout_rate: float = setting(0.0, ge=0, le=1, doc="probability a sample is lost")
    mass_factor: float = setting(1.1, gt=0, doc="true mass / controller's nominal")
    drag_factor: float = setting(1.2, gt=0, doc="true drag / controller's nominal")
    wind_mean: Vec3 = setting((0.0, 0.0, 0.0), length=3, doc="mean wind, ENU (m/s)")
    wind_gust_std: float = setting(0.5, ge=0, doc="std of wind gusts (m/s)")
    lockstep: bool = setting(True, doc="strict lockstep: the emulator's clock waits for every "
                                       "control step, so load changes the speed, never the "
                                       "flight (docs/sitl.md); false: paced by the wall clock "
                                       "as a real vehicle is")
    lockstep_latency: float = setting(0.02, ge=0, le=1, doc="strict lockstep: modelled "
                                      "controller latency, odometry capture to the setpoint "
                                      "taking effect (s)")
    lockstep_timeout: float = setting(3.0, gt=0, le=600, doc="strict lockstep: wall time "
                                      "without a control step before the emulator reports it "
                                      "and the vehicle's failsafe may act (s)")


@section
class RunSettings(Section):
    """How the fleet prints: allocation, safety margins, timing."""

    allocation: Literal["sequential", "parallel"] = setting("sequential",
                                                            doc="paper's rule or parallel")
    schedule: Literal["reactive", "optimised", "best"] = setting(
        "reactive", doc="parallel: \"optimised\" follows the CP-SAT schedule as plan of "
        "record; \"best\" only when its forecast ends no later than the reactive policy's")
    optimiser_time: float = setting(20.0, gt=0, le=600, doc="solver time for the optimised "
                                    "schedule (s)")
    separation: float = setting(1.0, gt=0, doc="minimum distance between UAVs, bodies and "
                                                "extruders included (m)")
    body_radius: float = setting(0.3, gt=0, le=5, doc="UAV body radius, propellers included "
                                                      "(m), for the separation")
    control_rate: float = setting(20.0, gt=0, le=200, doc="NMPC rate (Hz)")
    takeoff_height: float = setting(1.0, gt=0, doc="take-off height above the base (m)")
    battery_reserve: float = setting(0.25, ge=0, lt=1, doc="go home below this battery fraction")
    service_time: float = setting(30.0, ge=0, doc="battery swap and material refill on the pad "
                                                  "(s); the emulator's ground crew takes this long")
    link_timeout: float = setting(1.0, gt=0, doc="no telemetry for this long: link lost (s)")
    extrude_error_max: float = setting(0.05, gt=0, le=1, doc="safety monitor: extruder off at "
                                       "once while the tip is further than this from its path "
                                       "(m)")
    hold_error_max: float = setting(0.3, gt=0, le=10, doc="safety monitor: position hold while "
                                    "the body is further than this from its reference (m)")
    nmpc_failures_max: int = setting(5, ge=1, le=1000, doc="safety monitor: position hold after "
                                     "this many NMPC steps in a row failed or out of time")
    recover_time: float = setting(3.0, gt=0, le=600, doc="safety monitor: held this long "
                                  "without recovering, the sortie ends at its layer and the "
                                  "chunk is handed over (s of vehicle time)")
    handover_after: float = setting(30.0, ge=0, doc="a UAV whose link is lost keeps its chunk "
                                                    "this long (s); then another UAV resumes it")
    geofence_min: Vec3 | None = setting(None, length=3, doc="low corner of the geofence box, ENU "
                                                            "(m); default: the work area (bases, "
                                                            "structure, transit altitudes) plus "
                                                            "geofence_margin")
    geofence_max: Vec3 | None = setting(None, length=3, doc="high corner of the geofence box, "
                                                            "ENU (m)")
    geofence_margin: float = setting(1.5, ge=0, doc="margin around the work area of the "
                                                    "default geofence (m)")
    out_dir: Path = setting(Path("runs"), doc="where run folders go (relative to the cwd "
                                              "when left at the default)")

    def cross_check(self) -> list[Problem]:
        lo, hi = self.geofence_min, self.geofence_max
        if (lo is None) != (hi is None):
            return [("geofence_min/geofence_max", "give both corners or neither")]
        if lo is not None and hi is not None and not all(a < b for a, b in zip(lo, hi,
                                                                          strict=True)):
            return [("geofence_max", "every coordinate must be above geofence_min's")]
        return []


@section
class LoggingSettings(Section):
    """The MCAP recorder."""

    flush_interval: float = setting(1.0, gt=0, le=10, doc="flush the log at least this often (s)")
    chunk_size: int = setting(262144, ge=4096, doc="MCAP chunk size (bytes)")
    compression: Literal["zstd", "lz4", "none"] = setting("zstd", doc="MCAP chunk compression")
    snapshot_interval: float = setting(10.0, gt=0, doc="cumulative deposition snapshot period "
                                                       "(s of vehicle time)")


SIGNING_KEY_ENV = "AERIAL_PRINT_SIGNING_KEY"
SIGNING_KEY_BYTES = 32


@section
class VehicleFaultSettings(Section):
    """Faults of one emulated UAV, chosen by name; times are the emulator's clock (s)."""

    uav: str = setting(doc="name of the UAV, as in [[fleet.uavs]]")
    link_drop_at: float = setting(0.0, ge=0, doc="the UAV's link drops at this time (s)")
    link_drop_duration: float = setting(0.0, ge=0, le=86400,
                                        doc="length of the drop, both directions (s); 0: none")
    battery_fault_at: float = setting(0.0, ge=0, doc="the battery starts to sag at this time (s)")
    battery_drain_factor: float = setting(1.0, ge=1, le=100,
                                          doc="energy drawn / modelled from then on (above 1: "
                                              "the pack empties faster)")
    battery_resistance_factor: float = setting(1.0, ge=1, le=100,
                                               doc="internal resistance / modelled from then "
                                                   "on (above 1: the voltage sags more)")
    motor_factor: float = setting(1.0, gt=0.2, le=2, doc="thrust / nominal of this UAV's motors "
                                                         "(below 1: a weak motor set)")
    reboot_at: float = setting(0.0, ge=0, doc="the autopilot reboots at this time (s); 0: never")
    reboot_duration: float = setting(2.0, gt=0, le=600,
                                     doc="silence while rebooting (s): no MAVLink, motors off")


@section
class FaultSettings(Section):
    """Faults the emulator injects, all off by default (docs/sitl.md); see [sitl] for wind."""

    loss_to_vehicle_percent: float = setting(0.0, ge=0, le=100,
                                             doc="datagrams to the UAVs lost at random (%)")
    loss_from_vehicle_percent: float = setting(0.0, ge=0, le=100,
                                               doc="datagrams from the UAVs lost at random (%)")
    latency: float = setting(0.0, ge=0, le=5, doc="extra one-way delay of every datagram (s)")
    jitter: float = setting(0.0, ge=0, le=5, doc="random extra delay per datagram, uniform in "
                                                 "[0, jitter] (s); datagrams may overtake")
    wind_factor: float = setting(1.0, ge=0, le=20, doc="[sitl] wind (mean and gusts) scaled "
                                                       "by this (above 1: stronger)")
    motor_factor: float = setting(1.0, gt=0.2, le=2, doc="thrust / nominal of every UAV's "
                                                         "motors (below 1: weak motors)")
    mocap_dropout_duration: float = setting(0.05, gt=0, le=10,
                                            doc="mean length of one mocap dropout burst (s); "
                                                "how often: sitl.mocap_dropout_rate")
    vehicle: list[VehicleFaultSettings] = setting(
        default_factory=list,
        doc="array of [[faults.vehicle]] tables, at most one per UAV, with the keys `uav` (the "
            "UAV's name), `link_drop_at`, `link_drop_duration`, `battery_fault_at`, "
            "`battery_drain_factor`, `battery_resistance_factor`, `motor_factor`, `reboot_at` "
            "and `reboot_duration` (times on the emulator's clock, s; meanings in docs/sitl.md, "
            "'Faults from the mission')")

    def cross_check(self) -> list[Problem]:
        names = [v.uav for v in self.vehicle]
        return [(f"vehicle[{i}].uav", f"{name!r} has faults listed twice")
                for i, name in enumerate(names) if names.index(name) != i]

    @property
    def active(self) -> bool:
        """True when anything differs from a fault-free emulator."""
        return self != FaultSettings()

    def for_uav(self, name: str) -> VehicleFaultSettings | None:
        """The faults listed for UAV ``name``, if any."""
        return next((v for v in self.vehicle if v.uav == name), None)

    def unknown_uavs(self, fleet_names: list[str]) -> list[Problem]:
        """Problems for [[faults.vehicle]] tables naming a UAV the fleet does not have."""
        known = ", ".join(fleet_names)
        return [(f"vehicle[{i}].uav", f"no UAV named {v.uav!r} in the fleet (known: {known})")
                for i, v in enumerate(self.vehicle) if v.uav not in fleet_names]


@section
class SecuritySettings(Section):
    """MAVLink 2 message signing (docs/security.md); the key never goes in the mission file."""

    signing_key_file: Path | None = setting(None, doc="file holding the 64-hex-digit signing "
                                                      "key (relative to the mission file), "
                                                      "readable by its owner only; the "
                                                      f"environment variable {SIGNING_KEY_ENV} "
                                                      "may give the key instead")
    require_signing: bool = setting(False, doc="refuse the mission unless a key is given "
                                               "(file or environment)")

    def cross_check(self) -> list[Problem]:
        # "/": the key path is given whole (the environment variable is not under [security])
        problems = self._resolve("security", os.environ)[1]
        return [("/" + key, message) for key, message in (p.split(": ", 1) for p in problems)]

    def signing_key(self, env: Mapping[str, str] | None = None) -> bytes | None:
        """The 32-byte key (file or environment), or None: signing off. MissionError if bad."""
        key, problems = self._resolve("security", os.environ if env is None else env)
        if problems:
            raise MissionError(problems, source="mission security")
        return key

    def _resolve(self, path: str, env: Mapping[str, str]) -> tuple[bytes | None, list[str]]:
        """The key and the problems found; messages never contain the key's value."""
        problems: list[str] = []
        from_file = from_env = None
        if self.signing_key_file is not None:
            from_file = _read_key_file(self.signing_key_file, f"{path}.signing_key_file",
                                       problems)
        text = env.get(SIGNING_KEY_ENV, "").strip()
        if text:
            from_env = _parse_key(text, SIGNING_KEY_ENV, problems)
        if from_file is not None and from_env is not None and from_file != from_env:
            problems.append(f"{path}.signing_key_file and {SIGNING_KEY_ENV} hold different keys "
                            "(values not shown): unset one of them")
        key = from_env if from_env is not None else from_file
        if key is None and self.require_signing and not problems:
            problems.append(f"{path}.require_signing: no signing key given (set "
                            f"{path}.signing_key_file or {SIGNING_KEY_ENV})")
        return (None if problems else key), problems


def _parse_key(text: str, where: str, problems: list[str]) -> bytes | None:
    try:
        key = bytes.fromhex(text)
    except ValueError:
        problems.append(f"{where}: must be 64 hex digits (0-9, a-f); the value is not shown")
        return None
    if len(key) != SIGNING_KEY_BYTES:
        problems.append(f"{where}: must be {SIGNING_KEY_BYTES} bytes (64 hex digits), got "
                        f"{len(key)} bytes; the value is not shown")
        return None
    return key


def _read_key_file(path: Path, where: str, problems: list[str]) -> bytes | None:
    if not path.is_file():
        problems.append(f"{where}: file not found: {path}")
        return None
    if os.name == "posix" and path.stat().st_mode & 0o077:
        mode = path.stat().st_mode & 0o777
        problems.append(f"{where}: {path} can be read by other users (mode {mode:o}); "
                        f"chmod 600 it")
        return None
    try:
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        problems.append(f"{where}: cannot read {path} as text")
        return None
    return _parse_key(text, where, problems)


@section
class Mission(Section):
    """A whole mission file, validated."""

    name: str = setting(doc="short name of the mission")
    mesh: MeshSettings = setting(doc="[mesh] section")
    fleet: FleetSettings = setting(doc="[fleet] section")
    description: str = setting("", doc="free text")
    extruder: ExtruderSettings = setting(default_factory=ExtruderSettings)
    search: SearchSettings = setting(default_factory=SearchSettings)
    slicer: SlicerSettings = setting(default_factory=SlicerSettings)
    nmpc: NmpcSettings = setting(default_factory=NmpcSettings)
    sitl: SitlSettings = setting(default_factory=SitlSettings)
    run: RunSettings = setting(default_factory=RunSettings)
    logging: LoggingSettings = setting(default_factory=LoggingSettings)
    faults: FaultSettings = setting(default_factory=FaultSettings)
    security: SecuritySettings = setting(default_factory=SecuritySettings)
    # set by the loader, never by the file (the alias cannot be written by accident)
    source: Annotated[Path | None, Field(validation_alias="__source__")] = dataclasses.field(
        default=None, compare=False)

    def cross_check(self) -> list[Problem]:
        """Rules across sections: faults name UAVs of the fleet and need the emulator."""
        problems = [(f"faults.{key}", message) for key, message
                    in self.faults.unknown_uavs([u.name for u in self.fleet.uavs])]
        if self.faults.active and not self.sitl.enabled:
            problems.append(("faults", "only the bundled emulator injects faults, and "
                             "sitl.enabled is false"))
        # the NMPC predicts with steps of nmpc.dt and limits the input change per step: run at
        # another rate, each input is held longer (or shorter) than it assumes and its rate
        # limit becomes a different slew rate; at a quarter of the rate the loop is unstable
        rate_dt = 1.0 / self.run.control_rate
        if not math.isclose(rate_dt, self.nmpc.dt, rel_tol=1e-6):
            problems.append((
                "run.control_rate",
                f"{self.run.control_rate:g} Hz does not match nmpc.dt = {self.nmpc.dt:g} s "
                f"(the NMPC's step); set run.control_rate = {1.0 / self.nmpc.dt:g} or "
                f"nmpc.dt = {rate_dt:g}"))
        return problems

    @property
    def phi_extr_max(self) -> float:
        """Slope limit from the extruder's bounding rectangle: atan(h / l) (radians)."""
        return math.atan2(self.extruder.bbox_height, self.extruder.bbox_length)

    @property
    def phi_max(self) -> float:
        """The paper's unified cut-slope bound: max(phi_conn_max, phi_extr_max) (radians)."""
        return max(self.search.phi_conn_max, self.phi_extr_max)
