"""Flight modes and PX4's encoding of them in HEARTBEAT.custom_mode.

PX4 packs its mode into custom_mode as ``main_mode << 16 | sub_mode << 24``; MAVSDK and
MAVProxy decode it that way, so the emulator must use the same numbers.
"""

from __future__ import annotations

from enum import Enum

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD = 1, 2, 3, 4, 5, 6
MAIN_STABILIZED, MAIN_RATTITUDE = 7, 8
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6


class FlightMode(Enum):
    """The modes the emulated autopilot can be in, with their PX4 (main, sub) numbers."""

    HOLD = (MAIN_AUTO, SUB_LOITER)
    TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
    LAND = (MAIN_AUTO, SUB_LAND)
    RETURN = (MAIN_AUTO, SUB_RTL)
    POSCTL = (MAIN_POSCTL, 0)
    OFFBOARD = (MAIN_OFFBOARD, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)


def mode_from_px4(main: int, sub: int) -> FlightMode | None:
    """The mode a DO_SET_MODE (main, sub) asks for, or None if the emulator cannot fly it."""
    if main == MAIN_AUTO:
        return {SUB_LOITER: FlightMode.HOLD, SUB_TAKEOFF: FlightMode.TAKEOFF,
                SUB_LAND: FlightMode.LAND, SUB_RTL: FlightMode.RETURN}.get(sub)
    if main == MAIN_POSCTL:
        return FlightMode.POSCTL
    if main == MAIN_OFFBOARD:
        return FlightMode.OFFBOARD
    return None


def px4_mode_name(main: int, sub: int) -> str:
    names = {MAIN_MANUAL: "MANUAL", MAIN_ALTCTL: "ALTCTL", MAIN_POSCTL: "POSCTL",
             MAIN_ACRO: "ACRO", MAIN_OFFBOARD: "OFFBOARD", MAIN_STABILIZED: "STABILIZED",
             MAIN_RATTITUDE: "RATTITUDE"}
    if main == MAIN_AUTO:
        return {SUB_READY: "AUTO.READY", SUB_MISSION: "MISSION", SUB_LOITER: "HOLD",
                SUB_TAKEOFF: "TAKEOFF", SUB_LAND: "LAND", SUB_RTL: "RETURN"}.get(sub, "AUTO")
    return names.get(main, f"mode {main}.{sub}")
