"""Forged MAVLink for the attack tests (no tests here): a hostile or glitching sender.

Built with pymavlink's own MAVLink 2 packer and sent from a socket of its own, exactly as a
second program on the machine would; nothing of the ground station is patched.
"""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import common as mavlink2

UNKNOWN_COVARIANCE = [float("nan")] + [0.0] * 20


def odometry_datagram(time_usec: int, north: float, east: float, down: float,
                      sysid: int = 1, compid: int = 1) -> bytes:
    """One unsigned ODOMETRY message posing as vehicle ``sysid`` (LOCAL_NED, level, at rest)."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    msg = mavlink2.MAVLink_odometry_message(
        time_usec, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD, north, east, down,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, UNKNOWN_COVARIANCE,
        UNKNOWN_COVARIANCE, 0, mavlink2.MAV_ESTIMATOR_TYPE_MOCAP, 100)
    return msg.pack(mav)


def heartbeat_datagram(sysid: int, compid: int = 1) -> bytes:
    """An unsigned autopilot HEARTBEAT from ``sysid`` (a quadrotor running PX4)."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    msg = mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0,
        mavlink2.MAV_STATE_STANDBY, 3)
    return msg.pack(mav)


def send_udp(port: int, data: bytes, host: str = "127.0.0.1") -> None:
    """One datagram from a fresh socket (a new source port, as another program would use)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(data, (host, port))
