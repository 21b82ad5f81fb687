"""What the ground station knows about one vehicle, in our frames (ENU/FLU, SI, vehicle clock)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Odometry:
    """One mocap/odometry sample, already converted to ENU/FLU."""

    t: float  # vehicle clock (s)
    position: np.ndarray  # (3,) ENU m
    velocity: np.ndarray  # (3,) ENU m/s
    q_enu_flu: np.ndarray  # (4,) w, x, y, z
    roll: float  # the paper's model angles (see frames.py)
    pitch: float
    yaw: float  # ENU heading (rad)

    def model_state(self) -> np.ndarray:
        """The NMPC state x = [p, v, roll, pitch]."""
        return np.concatenate([self.position, self.velocity, [self.roll, self.pitch]])


@dataclass
class VehicleStatus:
    """Slow telemetry: mode, arming, battery, extruder, messages."""

    connected: bool = False
    armed: bool = False
    in_air: bool = False
    flight_mode: str = "UNKNOWN"
    landed_state: str = "UNKNOWN"
    battery_fraction: float = float("nan")
    battery_voltage: float = float("nan")
    extruder_on: bool | None = None  # None: unknown (no report yet, or link lost)
    material_fraction: float = float("nan")
    material_m3: float = float("nan")
    last_odometry_wall: float = 0.0  # wall clock (monotonic) of the last odometry sample
    odometry_count: int = 0
    status_texts: list[tuple[str, str]] = field(default_factory=list)  # (severity, text)
