"""Telemetry streams: which messages a vehicle sends, how often, and how each is built.

Rates are in simulation time and can be changed with MAV_CMD_SET_MESSAGE_INTERVAL. Every
builder reads the emulator's ENU/FLU state and converts through :mod:`frames`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from . import frames
from .autopilot import BatteryLevel, LandedState
from .modes import FlightMode
from .quat import Quat, rotate_inverse

if TYPE_CHECKING:
    from .mocap import MocapSample
    from .vehicle import EmulatedVehicle

UINT16_MAX = 65535
NAN = float("nan")
_UNKNOWN_COVARIANCE = [NAN] + [0.0] * 20

# default rates (Hz, simulation time); ODOMETRY follows the mocap system's rate
DEFAULT_RATES: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 30.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 30.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 5.0,
}

# ACTUATOR_OUTPUT_STATUS slots that carry the extruder back to the ground station
EXTRUDER_ON_SLOT, MATERIAL_LEFT_SLOT, MATERIAL_FRACTION_SLOT, EXTRUDER_FLOW_SLOT = 0, 1, 2, 3

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
            | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION)
PX4_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255  # 1.14.0 release


def heartbeat(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    ap = v.autopilot
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if ap.mode in (FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RETURN):
        base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    elif ap.mode in (FlightMode.OFFBOARD, FlightMode.POSCTL):
        base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if ap.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if ap.battery_level >= BatteryLevel.CRITICAL or ap.failsafe_since is not None:
        status = mavlink.MAV_STATE_CRITICAL
    else:
        status = mavlink.MAV_STATE_ACTIVE if ap.armed else mavlink.MAV_STATE_STANDBY
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, ap.mode.custom_mode,
        status, 3)


def _ms(v: EmulatedVehicle) -> int:
    """``time_boot_ms``: from the last (re)boot, so a reboot shows as the clock going back."""
    return round(v.uptime * 1000.0) & 0xFFFFFFFF


def _us(t: float) -> int:
    return round(t * 1e6)


def sys_status(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    b = v.battery
    return mavlink.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, _SENSORS, 250, int(b.voltage * 1000), int(b.current * 100),
        int(round(b.soc * 100)), 0, 0, 0, 0, 0, 0)


def battery_status(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    b = v.battery
    cells = [min(UINT16_MAX - 1, int(b.cell_voltage * 1000))] * min(b.cells, 10)
    cells += [UINT16_MAX] * (10 - len(cells))
    ext = [0, 0, 0, 0]
    if b.cells > 10:
        ext = [int(b.cell_voltage * 1000)] * min(4, b.cells - 10) + [0] * max(0, 14 - b.cells)
    charge = {BatteryLevel.OK: mavlink.MAV_BATTERY_CHARGE_STATE_OK,
              BatteryLevel.LOW: mavlink.MAV_BATTERY_CHARGE_STATE_LOW,
              BatteryLevel.CRITICAL: mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL,
              BatteryLevel.EMERGENCY: mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY}[
        v.autopilot.battery_level]
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 2500, cells,
        int(b.current * 100), int(b.consumed_ah * 1000), int(b.consumed_j / 100),
        int(round(b.soc * 100)), int(b.time_remaining()), charge, ext, 0, 0)


def extended_sys_state(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    ap = v.autopilot
    if ap.landed:
        state = LandedState.ON_GROUND
    elif ap.mode is FlightMode.TAKEOFF:
        state = LandedState.TAKEOFF
    elif ap.mode is FlightMode.LAND:
        state = LandedState.LANDING
    else:
        state = LandedState.IN_AIR
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                                      int(state))


def local_position_ned(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    p = v.plant
    x, y, z = frames.enu_to_ned(p.position)
    vx, vy, vz = frames.enu_to_ned(p.velocity)
    return mavlink.MAVLink_local_position_ned_message(_ms(v), x, y, z, vx, vy, vz)


def attitude(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    p = v.plant
    roll, pitch, yaw = frames.euler_ned_frd(p.attitude)
    r = frames.flu_to_frd(p.rates)
    return mavlink.MAVLink_attitude_message(_ms(v), roll, pitch, yaw, r[0], r[1], r[2])


def attitude_quaternion(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    p = v.plant
    q = frames.attitude_enu_flu_to_ned_frd(p.attitude)
    r = frames.flu_to_frd(p.rates)
    return mavlink.MAVLink_attitude_quaternion_message(_ms(v), q[0], q[1], q[2], q[3], r[0],
                                                       r[1], r[2], [0.0, 0.0, 0.0, 0.0])


def global_position_int(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    p = v.plant
    lat, lon, alt = frames.enu_to_geodetic(p.position)
    vn = frames.enu_to_ned(p.velocity)
    yaw = frames.euler_ned_frd(p.attitude)[2]
    relative = p.position[2] - v.autopilot.home[2]
    return mavlink.MAVLink_global_position_int_message(
        _ms(v), int(lat * 1e7), int(lon * 1e7), int(alt * 1000), int(relative * 1000),
        int(vn[0] * 100), int(vn[1] * 100), int(vn[2] * 100),
        int(math.degrees(yaw) % 360.0 * 100))


def home_position(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    home = v.autopilot.home
    lat, lon, alt = frames.enu_to_geodetic(home)
    x, y, z = frames.enu_to_ned(home)
    return mavlink.MAVLink_home_position_message(
        int(lat * 1e7), int(lon * 1e7), int(alt * 1000), x, y, z, [1.0, 0.0, 0.0, 0.0],
        0.0, 0.0, 0.0, _us(v.uptime))


def actuator_output_status(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    e = v.extruder
    values = [0.0] * 32
    values[EXTRUDER_ON_SLOT] = 1.0 if e.on else 0.0
    values[MATERIAL_LEFT_SLOT] = e.remaining_m3
    values[MATERIAL_FRACTION_SLOT] = e.remaining_m3 / e.load_m3 if e.load_m3 > 0 else 0.0
    values[EXTRUDER_FLOW_SLOT] = e.flow if e.on else 0.0
    return mavlink.MAVLink_actuator_output_status_message(_us(v.uptime), 0b1111, values)


def autopilot_version(v: EmulatedVehicle) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x5117 + v.sysid,
        [0] * 18)


def odometry(sample: MocapSample) -> mavlink.MAVLink_message:
    """One mocap sample as ODOMETRY: LOCAL_NED pose, body FRD velocity and rates."""
    x, y, z = frames.enu_to_ned(sample.position)
    q: Quat = frames.attitude_enu_flu_to_ned_frd(sample.attitude)
    vb = frames.flu_to_frd(rotate_inverse(sample.attitude, sample.velocity))
    r = frames.flu_to_frd(sample.rates)
    return mavlink.MAVLink_odometry_message(
        _us(sample.capture_time), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
        x, y, z, list(q), vb[0], vb[1], vb[2], r[0], r[1], r[2], _UNKNOWN_COVARIANCE,
        _UNKNOWN_COVARIANCE, 0, mavlink.MAV_ESTIMATOR_TYPE_MOCAP, 100)


BUILDERS: dict[int, Callable[[EmulatedVehicle], mavlink.MAVLink_message]] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: actuator_output_status,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}
