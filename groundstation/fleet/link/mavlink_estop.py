"""Stop vehicles over MAVLink without the ground station: extruder off, land where you are.

Used by ``groundstation estop`` only when no ground station answers (it is gone, or hung): a
running one is asked through its run folder instead (live_run), so that its ports stay its own.
A PX4-like vehicle (and the emulator) answers on one link only, to the ground station's
``udpin`` address; a second sender's commands are obeyed but their COMMAND_ACKs go to that
address. So this binds the same address with SO_REUSEADDR, as MAVSDK and the signing bridge
do; on Linux the newest socket then receives the port's datagrams, so it hears the vehicle (and
learns where it sends from), commands it and reads the acks, and gives the port back as soon as
the acks are in. Commands are signed when the run signs (link id 1, so the stream does not
collide with the ground station's own), stamped from the wall clock.
"""

from __future__ import annotations

import contextlib
import math
import selectors
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from .estop_marker import LiveVehicle
from .signing import parse_udpin, signing_timestamp
from .vehicle_link import EXTRUDER_ACTUATOR_INDEX

ESTOP_SYSID, ESTOP_COMPID = 255, 190
ESTOP_LINK_ID = 1
AUTOPILOT_COMPID = 1
RESEND_INTERVAL = 0.4  # s between repeats of an unanswered command
NAN = math.nan
STOP_COMMANDS = {
    mavlink.MAV_CMD_DO_SET_ACTUATOR: "extruder off",
    mavlink.MAV_CMD_NAV_LAND: "land",
}
RESULT_NAMES = {value: entry.name.removeprefix("MAV_RESULT_")
                for value, entry in mavlink.enums["MAV_RESULT"].items()}


def stop_command(command: int, target: int, confirmation: int) -> mavlink.MAVLink_message:
    """COMMAND_LONG for one stop command: actuator 1 (the extruder) to 0, or land in place."""
    if command == mavlink.MAV_CMD_DO_SET_ACTUATOR:
        params = [NAN] * 6 + [0.0]  # NaN: leave the other actuators as they are; set 0
        params[EXTRUDER_ACTUATOR_INDEX - 1] = 0.0
    else:  # NAV_LAND: NaN yaw and position = here
        params = [0.0, 0.0, 0.0, NAN, NAN, NAN, NAN]
    return mavlink.MAVLink_command_long_message(target, AUTOPILOT_COMPID, command,
                                                confirmation, *params)


@dataclass
class StopResult:
    """What one vehicle answered to the stop commands."""

    name: str
    address: str
    sysid: int | None = None
    answers: dict[int, str] = field(default_factory=dict)  # command -> "acked" / "DENIED"...
    note: str = ""

    @property
    def acked(self) -> bool:
        return all(self.answers.get(c) == "acked" for c in STOP_COMMANDS)

    def line(self) -> str:
        """One line for the operator."""
        parts = [f"{what} {self.answers.get(c, 'no answer')}" for c, what in STOP_COMMANDS.items()]
        head = f"{self.name}: " + ", ".join(parts)
        return head + (f" ({self.note})" if self.note else "")


class _VehicleStop:
    """The exchange with one vehicle: listen, learn its address, command, collect acks."""

    def __init__(self, vehicle: LiveVehicle, key: bytes | None) -> None:
        self.result = StopResult(vehicle.name, vehicle.address)
        self.key = key
        self.sock: socket.socket | None = None
        self.peer: tuple[str, int] | None = None
        self.sent: dict[int, float] = {}
        self.confirmation: dict[int, int] = dict.fromkeys(STOP_COMMANDS, 0)
        self.bad_frames = 0
        self.heard = 0
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.encoder = mavlink.MAVLink(None, srcSystem=ESTOP_SYSID, srcComponent=ESTOP_COMPID)
        if key is not None:
            stamp = signing_timestamp()
            self.parser.signing.secret_key = key
            self.parser.signing.timestamp = stamp
            self.encoder.signing.secret_key = key
            self.encoder.signing.sign_outgoing = True
            self.encoder.signing.link_id = ESTOP_LINK_ID
            self.encoder.signing.timestamp = stamp

    @property
    def done(self) -> bool:
        return self.sock is None or all(c in self.result.answers for c in STOP_COMMANDS)

    def open(self) -> bool:
        try:
            host, port = parse_udpin(self.result.address)
        except Exception as exc:  # noqa: BLE001 - FleetError for a non-udpin address
            self.result.note = f"estop reaches udpin:// addresses only: {exc}"
            return False
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            self.result.note = f"cannot listen on {self.result.address}: {exc.strerror or exc}"
            return False
        sock.setblocking(False)
        self.sock = sock
        return True

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def receive(self) -> None:
        """Read what is waiting: the vehicle's address and sysid, then acks."""
        while self.sock is not None:
            try:
                data, address = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            try:
                messages = self.parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - hostile bytes must not stop the e-stop
                messages = []
            self.parser.buf = bytearray()  # one datagram, whole frames: no carry-over
            self.parser.buf_index = 0
            for msg in messages:
                self._handle(msg, address)

    def _handle(self, msg: Any, address: tuple[str, int]) -> None:  # a pymavlink message
        if msg.get_type() == "BAD_DATA":
            self.bad_frames += 1
            return
        if msg.get_srcComponent() != AUTOPILOT_COMPID:
            return
        if self.peer is None:
            self.peer, self.result.sysid = address, msg.get_srcSystem()
        if msg.get_srcSystem() != self.result.sysid:
            return
        self.heard += 1
        if msg.get_type() == "COMMAND_ACK" and msg.command in STOP_COMMANDS:
            if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                return
            accepted = msg.result == mavlink.MAV_RESULT_ACCEPTED
            self.result.answers[msg.command] = (
                "acked" if accepted else f"refused ({RESULT_NAMES.get(msg.result, msg.result)})")

    def send_due(self, now: float) -> None:
        if self.sock is None or self.peer is None or self.result.sysid is None:
            return
        for command in STOP_COMMANDS:
            if command in self.result.answers:
                continue
            if now - self.sent.get(command, -math.inf) < RESEND_INTERVAL:
                continue
            msg = stop_command(command, self.result.sysid, self.confirmation[command])
            self.confirmation[command] = min(255, self.confirmation[command] + 1)
            if self.key is not None:  # the spec's clock: wall time, strictly increasing
                self.encoder.signing.timestamp = max(self.encoder.signing.timestamp,
                                                     signing_timestamp())
            with contextlib.suppress(OSError):
                self.sock.sendto(msg.pack(self.encoder), self.peer)
            self.sent[command] = now

    def finish(self, timeout: float) -> StopResult:
        if not self.result.note and self.peer is None:
            if self.bad_frames:
                self.result.note = (f"heard only {self.bad_frames} frames that fail the "
                                    "signature check: signing may mismatch")
            else:
                self.result.note = f"nothing heard on {self.result.address} in {timeout:g} s"
        elif not self.result.note and not self.result.acked and self.key is None:
            self.result.note = "if the vehicle signs MAVLink, estop needs the mission's key"
        self.close()
        return self.result


def stop_vehicles(vehicles: Sequence[LiveVehicle], key: bytes | None = None,
                  timeout: float = 3.0) -> list[StopResult]:
    """Send every vehicle extruder-off and land, repeating until acked or ``timeout`` (s).

    All vehicles at once; each port is given back as soon as its vehicle has answered both.
    """
    stops = [_VehicleStop(v, key) for v in vehicles]
    selector = selectors.DefaultSelector()
    for s in stops:
        if s.open() and s.sock is not None:
            selector.register(s.sock, selectors.EVENT_READ, s)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline and not all(s.done for s in stops):
            for s in stops:
                s.send_due(time.monotonic())
            for key_, _events in selector.select(timeout=0.02):
                key_.data.receive()
            for s in stops:
                if s.sock is not None and s.done:
                    selector.unregister(s.sock)
                    s.close()
    finally:
        selector.close()
    return [s.finish(timeout) for s in stops]
