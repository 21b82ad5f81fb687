"""A raw pymavlink ground station for the fault, security and fuzz tests (no tests here).

It listens on a vehicle's port like ``udpin://`` and keeps every message it hears with the
wall and simulation time it arrived, so that tests measure the emulator from the outside.
"""

from __future__ import annotations

import math
import socket
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl_emulator import EmulatedFleet, FleetConfig, VehicleConfig
from sitl_emulator.ports import free_udp_port_block

GCS_SYSID = 255
LEVEL_NOSE_EAST = [math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)]  # NED quaternion, ENU yaw 0
HOLD = (4 << 16) | (3 << 24)
OFFBOARD = 6 << 16


@dataclass
class Heard:
    msg: object
    sim_time: float  # the emulator's clock when the datagram was read


class Gcs:
    """One vehicle's raw ground station; ``key`` signs what it sends and checks what it hears."""

    def __init__(self, port: int, fleet: EmulatedFleet | None = None,
                 key: bytes | None = None, check_key: bytes | None = None,
                 sysid: int = 1) -> None:
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.settimeout(0.02)
        self.fleet = fleet
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        if check_key is not None:
            self.parser.signing.secret_key = check_key
        self.encoder = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
        if key is not None:
            self.encoder.signing.secret_key = key
            self.encoder.signing.sign_outgoing = True
            self.encoder.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.vehicle_address = None
        self.heard: list[Heard] = []
        self.bad = 0

    def close(self) -> None:
        self.sock.close()

    def read(self, duration: float) -> None:
        """Read for ``duration`` wall seconds."""
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self._read_once()

    def _read_once(self) -> bool:
        try:
            data, address = self.sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            return False
        now = self.fleet.time if self.fleet is not None else 0.0
        self.vehicle_address = address
        for msg in self.parser.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                self.bad += 1
            else:
                self.heard.append(Heard(msg, now))
        return True

    def of(self, kind: str) -> list:
        return [h.msg for h in self.heard if h.msg.get_type() == kind]

    def wait(self, kind: str, timeout: float = 5.0, where=lambda _m: True, after: int = 0):
        """The first ``kind`` message heard at index >= ``after`` satisfying ``where``."""
        deadline = time.monotonic() + timeout
        i = after
        while True:
            while i < len(self.heard):
                m = self.heard[i].msg
                i += 1
                if m.get_type() == kind and where(m):
                    return m
            if time.monotonic() >= deadline:
                return None
            self._read_once()

    def send_raw(self, data: bytes) -> None:
        if self.vehicle_address is None:
            assert self.wait("HEARTBEAT") is not None
        self.sock.sendto(data, self.vehicle_address)

    def send(self, msg) -> None:
        self.send_raw(msg.pack(self.encoder))

    def command(self, command: int, *params: float, sysid: int | None = None,
                timeout: float = 3.0):
        """Send COMMAND_LONG and wait for its ack (None when none comes)."""
        p = list(params) + [0.0] * (7 - len(params))
        mark = len(self.heard)
        target = self.sysid if sysid is None else sysid
        self.send(mavlink.MAVLink_command_long_message(target, 1, command, 0, *p))
        return self.wait("COMMAND_ACK", timeout=timeout, after=mark,
                         where=lambda m: m.command == command)

    def setpoint(self, thrust: float) -> None:
        self.send(mavlink.MAVLink_set_attitude_target_message(
            0, self.sysid, 1, 0b111, LEVEL_NOSE_EAST, 0, 0, 0, thrust))

    def fly_offboard(self, thrust: float, sim_seconds: float, timeout: float = 30.0) -> bool:
        """Stream level setpoints, switch to Offboard, arm, and keep streaming; True if armed."""
        self.setpoint(thrust)
        self.read(0.05)
        self.setpoint(thrust)
        ok = self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0)
        ok = ok is not None and ok.result == 0
        self.setpoint(thrust)
        ack = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        ok = ok and ack is not None and ack.result == 0
        self.stream(thrust, sim_seconds, timeout)
        return ok

    def stream(self, thrust: float, sim_seconds: float, timeout: float = 30.0) -> None:
        assert self.fleet is not None
        end = self.fleet.time + sim_seconds
        deadline = time.monotonic() + timeout
        while self.fleet.time < end and time.monotonic() < deadline:
            self.setpoint(thrust)
            for _ in range(3):
                self._read_once()


def start(vehicles: list[VehicleConfig] | None = None, key: bytes | None = None,
          **config) -> tuple[EmulatedFleet, list[Gcs]]:
    """A fleet on free ports with one (optionally signing) Gcs per vehicle, started."""
    vehicles = vehicles or [VehicleConfig()]
    base = free_udp_port_block(len(vehicles))
    if key is not None:
        config["signing_key"] = key.hex()
    fleet = EmulatedFleet(FleetConfig(vehicles=vehicles, base_port=base, **config))
    gcs = [Gcs(base + i, fleet, key=key, check_key=key, sysid=i + 1)
           for i in range(len(vehicles))]
    fleet.start()
    return fleet, gcs


def stop(fleet: EmulatedFleet, gcs: list[Gcs]) -> None:
    fleet.stop()
    for g in gcs:
        g.close()
