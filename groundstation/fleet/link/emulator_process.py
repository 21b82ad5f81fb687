"""Start and stop the bundled ``sitl-emulator`` as a separate process for a mission's fleet.

A separate process on purpose: the ground station talks to it over real MAVLink/UDP exactly as
it would to real PX4 vehicles, and the emulator's physics does not compete with the ground
station's event loop for the GIL. The emulator never imports the ground station; this module
writes its configuration file (see docs/sitl.md) from the mission.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import BinaryIO

from sitl_emulator.errors import SitlNetworkError
from sitl_emulator.ports import free_udp_port_block

from ...errors import FleetError
from ...mission import Mission
from ...mission.schema import SIGNING_KEY_ENV, VehicleFaultSettings


def free_port_block(preferred: int, count: int) -> int:
    """``preferred`` if its ``count`` UDP ports are free on loopback, else another free block
    (the emulator's own finder: one implementation for both sides).

    Another emulator (a second run, a test) on the same ports would mix its vehicles into ours.
    """
    try:
        return free_udp_port_block(count, preferred=preferred)
    except SitlNetworkError as exc:
        raise FleetError(f"no block of {count} free UDP ports found for the emulator") from exc


PORT_LOCKS = Path(tempfile.gettempdir()) / "aerial-print-ports"


class PortReservation:
    """A block of UDP ports this ground station holds for its emulator's vehicles, from before
    the emulator starts until it stops.

    A free-port check alone races: two runs started together both find 14540 free (their
    MAVSDK servers bind only seconds later), both emulators stream into it and the vehicles of
    one run appear in the other. Each port of the block has a lock file (``flock``, released by
    the kernel if the process dies); a block whose lock another run holds is skipped.
    """

    def __init__(self, preferred: int, count: int, attempts: int = 50) -> None:
        PORT_LOCKS.mkdir(parents=True, exist_ok=True)
        self._files: list[BinaryIO] = []
        candidate = preferred
        for _ in range(attempts):
            base = free_port_block(candidate, count)
            if self._lock(base, count):
                self.base = base
                return
            candidate = base + count  # held by another run: look further on
        raise FleetError(f"no block of {count} UDP ports free of other runs found")

    def _lock(self, base: int, count: int) -> bool:
        files: list[BinaryIO] = []
        for port in range(base, base + count):
            f = open(PORT_LOCKS / f"{port}.lock", "ab")  # noqa: SIM115 - held, closed in release
            files.append(f)
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                for g in files:
                    g.close()
                return False
        self._files = files
        return True

    def release(self) -> None:
        """Let other runs have the block (closing the files drops the locks). Idempotent."""
        for f in self._files:
            f.close()
        self._files = []


def emulator_config(mission: Mission, base_port: int | None = None,
                    signing_key: bytes | None = None) -> dict:
    """The emulator's config (docs/sitl.md) for this mission's fleet, disturbances and faults.

    ``signing_key`` is left out unless given: this dict is written to the run folder, so
    :class:`EmulatorProcess` hands the key over its own channel instead.
    """
    s = mission.sitl
    sl = mission.slicer
    f = mission.faults
    flow = sl.bead_width * sl.layer_height * sl.print_speed  # m^3/s while extruding
    density = mission.fleet.material_density
    vehicles = [{
        "start": list(u.base),
        # the emulator adds the material's mass to the dry mass it is given
        "mass_kg": u.mass_kg - u.material_m3 * density,
        "hover_mass_kg": u.mass_kg,  # MPC_THR_HOVER is calibrated with a full load
        "hover_thrust": u.hover_thrust,
        "battery_wh": u.battery_wh,
        "material_m3": u.material_m3,
        "material_density": density,
        "extruder_flow": flow,
        **_vehicle_faults(f.for_uav(u.name)),
    } for u in mission.fleet.uavs]
    config = {
        "vehicles": vehicles,
        "speed": s.speed,
        "seed": s.seed,
        "base_port": s.base_port if base_port is None else base_port,
        "service_time": mission.run.service_time,
        # strict lockstep, or paced by the wall clock alone as real vehicles are (docs/sitl.md)
        "lockstep": s.lockstep,
        "lockstep_latency": s.lockstep_latency,
        "lockstep_timeout": s.lockstep_timeout,
        "lockstep_lead": 0.12 if s.lockstep else 0.0,
        "mocap": {
            "rate": s.odometry_rate,
            "position_noise": s.mocap_position_noise,
            "attitude_noise_deg": math.degrees(s.mocap_attitude_noise),
            "latency": s.mocap_latency,
            "dropout_rate": s.mocap_dropout_rate,
            "dropout_duration": f.mocap_dropout_duration,
        },
        "disturbances": {
            "mass_factor": s.mass_factor,
            "drag_factor": s.drag_factor,
            "motor_factor": f.motor_factor,
            "wind_mean": list(s.wind_mean),
            "wind_gust_std": s.wind_gust_std,
        },
        "faults": {
            "loss_to_vehicle_percent": f.loss_to_vehicle_percent,
            "loss_from_vehicle_percent": f.loss_from_vehicle_percent,
            "latency": f.latency,
            "jitter": f.jitter,
            "wind_factor": f.wind_factor,
        },
    }
    if signing_key is not None:
        config["signing_key"] = signing_key.hex()
    return config


_VEHICLE_FAULT_KEYS = ("link_drop_at", "link_drop_duration", "battery_fault_at",
                       "battery_drain_factor", "battery_resistance_factor", "motor_factor",
                       "reboot_at", "reboot_duration")


def _vehicle_faults(faults: VehicleFaultSettings | None) -> dict:
    """The emulator's per-vehicle fault keys (same names as the mission's)."""
    if faults is None:
        return {}
    return {key: getattr(faults, key) for key in _VEHICLE_FAULT_KEYS}


class EmulatorProcess:
    """The emulator subprocess; use as a context manager so it always stops."""

    def __init__(self, mission: Mission, run_dir: Path) -> None:
        self.mission = mission
        self.run_dir = Path(run_dir)
        self.config_path = self.run_dir / "sitl_config.json"
        self.log_path = self.run_dir / "sitl.log"
        self.proc: subprocess.Popen | None = None
        self.base_port = mission.sitl.base_port
        self.signing = False
        self._ports: PortReservation | None = None

    def addresses(self) -> list[str]:
        """MAVSDK connection URLs, one per UAV (the ground station listens, udpin)."""
        base = self.base_port
        return [f"udpin://127.0.0.1:{base + i}" for i in range(len(self.mission.fleet.uavs))]

    def start(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self._ports is None:
            self._ports = PortReservation(self.mission.sitl.base_port,
                                          len(self.mission.fleet.uavs))
        self.base_port = self._ports.base
        self.config_path.write_text(json.dumps(emulator_config(self.mission, self.base_port),
                                               indent=2))
        cmd = [sys.executable, "-m", "sitl_emulator.cli", "--config", str(self.config_path),
               "--vehicles", str(len(self.mission.fleet.uavs)), "--exit-with-parent"]
        key = self.mission.security.signing_key()
        if key is not None:
            # through a pipe: never in the run folder, the command line or the environment
            cmd += ["--signing-key-file", "/dev/stdin"]
        self.signing = key is not None
        self._log: BinaryIO | None = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        env = {k: v for k, v in os.environ.items() if k != SIGNING_KEY_ENV}
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.PIPE if key else subprocess.DEVNULL,
                                     start_new_session=True,
                                     env={**env, "PYTHONUNBUFFERED": "1"})
        stdin = self.proc.stdin
        if key is not None and stdin is not None:
            with contextlib.suppress(OSError):  # an emulator that died at once: reported below
                stdin.write(key.hex().encode("ascii") + b"\n")
            with contextlib.suppress(OSError):
                stdin.close()
        time.sleep(0.3)
        if self.proc.poll() is not None:
            raise FleetError(f"the emulator exited at once (code {self.proc.returncode}); "
                             f"see {self.log_path}:\n{self.log_tail()}")

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_tail(self, lines: int = 20) -> str:
        with contextlib.suppress(OSError):
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        return ""

    def stop(self, timeout: float = 5.0) -> None:
        """SIGTERM, then SIGKILL if it does not stop in time. Idempotent."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        log = getattr(self, "_log", None)
        if log is not None:
            log.close()
            self._log = None
        if self._ports is not None:
            self._ports.release()
            self._ports = None

    def __enter__(self) -> EmulatorProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
