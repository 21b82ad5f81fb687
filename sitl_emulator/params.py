"""The autopilot's parameters, with PX4's names, served over the MAVLink parameter protocol.

Only the ones the emulator actually uses are here: each one changes behaviour when set.
Integers travel "bytewise" (the int32's bytes inside the float field), as PX4 does.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

REAL32, INT32 = 9, 6  # MAV_PARAM_TYPE


@dataclass(frozen=True)
class ParamSpec:
    name: str
    kind: int
    default: float
    low: float
    high: float
    doc: str


def _specs(hover_thrust: float, sysid: int) -> list[ParamSpec]:
    return [
        ParamSpec("MPC_THR_HOVER", REAL32, hover_thrust, 0.1, 0.8,
                  "hover thrust the autopilot's position controller assumes"),
        ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, 0.1, 5.0, "take-off climb speed (m/s)"),
        ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, 0.1, 3.0, "landing descent speed (m/s)"),
        ParamSpec("MPC_XY_VEL_MAX", REAL32, 3.0, 0.5, 20.0, "horizontal speed limit (m/s)"),
        ParamSpec("MPC_TILTMAX_AIR", REAL32, 45.0, 10.0, 80.0, "tilt limit in auto modes (deg)"),
        ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.2, 100.0, "default take-off height (m)"),
        ParamSpec("RTL_RETURN_ALT", REAL32, 2.0, 0.5, 100.0, "return height above home (m)"),
        ParamSpec("COM_OF_LOSS_T", REAL32, 0.5, 0.1, 60.0,
                  "offboard setpoints older than this: offboard lost (s)"),
        ParamSpec("COM_FAIL_ACT_T", REAL32, 5.0, 0.0, 60.0,
                  "hold this long before the offboard-loss action (s)"),
        ParamSpec("COM_OBL_RC_ACT", INT32, 4, 4, 5, "offboard-loss action: 4 land, 5 hold"),
        ParamSpec("COM_DISARM_LAND", REAL32, 2.0, 0.0, 20.0, "disarm this long after landing (s)"),
        ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 60.0,
                  "disarm if armed this long without taking off (s); 0 or less: never"),
        ParamSpec("BAT_LOW_THR", REAL32, 0.15, 0.12, 0.5, "low battery: warn, no arming"),
        ParamSpec("BAT_CRIT_THR", REAL32, 0.07, 0.05, 0.25, "critical battery: land"),
        ParamSpec("BAT_EMERGEN_THR", REAL32, 0.05, 0.03, 0.1, "emergency battery: land now"),
        ParamSpec("MAV_SYS_ID", INT32, sysid, sysid, sysid, "MAVLink system id (read only)"),
    ]


class Parameters:
    """Current values by name, in a fixed order (the protocol addresses them by index too)."""

    def __init__(self, hover_thrust: float, sysid: int) -> None:
        self.specs = _specs(hover_thrust, sysid)
        self.index = {s.name: i for i, s in enumerate(self.specs)}
        self.values = {s.name: float(s.default) for s in self.specs}

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __len__(self) -> int:
        return len(self.specs)

    def set(self, name: str, value: float) -> bool:
        """Set a value within its bounds; False (value unchanged) if out of range or read-only."""
        spec = self.specs[self.index[name]]
        if spec.kind == INT32:
            value = float(round(value))
        if not (spec.low <= value <= spec.high) or value != value:
            return False
        self.values[name] = value
        return True

    def encode(self, name: str) -> float:
        """The float that carries the value on the wire."""
        spec = self.specs[self.index[name]]
        if spec.kind == INT32:
            return struct.unpack("<f", struct.pack("<i", int(self.values[name])))[0]
        return self.values[name]

    def decode(self, name: str, wire: float) -> float:
        spec = self.specs[self.index[name]]
        if spec.kind == INT32:
            return float(struct.unpack("<i", struct.pack("<f", wire))[0])
        return float(wire)
