"""How one emulated vehicle and a scripted ground station recover from the issue-9 fault mix.

A raw pymavlink client flies vehicle 1 in Offboard (attitude + thrust setpoints from a small
position PD loop, an integral on height) to a 1.5 m hover over its pad, through 5 % packet loss
both ways, 50 ms of jitter, one 3 s link drop and a battery that starts to sag mid-flight
(drains 3x faster, 3x the internal resistance). When the link comes back the client does what
the mission runner will do: it streams setpoints again and re-enters Offboard.

Prints one JSON line: messages lost each way, the failsafe and recovery times (simulation
seconds), the height error while the link was up / down / after, and the battery sag. The
mission-level figures of issue 9 (chunks completed, markers lost) need the mission runner and
are not measured here.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import time

from pymavlink.dialects.v20 import common as mavlink

from sitl_emulator import EmulatedFleet, FleetConfig, VehicleConfig
from sitl_emulator.config import FaultConfig
from sitl_emulator.ports import free_udp_port_block

G = 9.81
HOVER_Z = 1.5  # m above the pad
DROP_AT, DROP_FOR = 15.0, 3.0  # s (simulation)
SAG_AT = 10.0  # s
SETTLED_AT = 5.0  # s: the climb to the hover point is over
CONTROL_PERIOD = 0.02  # s of wall time between setpoints
MAX_TILT = 0.25  # rad
OFFBOARD_MODE = 6 << 16


def quaternion_ned(roll: float, pitch: float, yaw: float) -> list[float]:
    """FRD->NED quaternion (w, x, y, z) from ZYX Euler angles."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


class HoverClient:
    """A minimal ground station: hears everything, flies a PD hover, re-enters Offboard."""

    def __init__(self, port: int, fleet: EmulatedFleet) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.fleet = fleet
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.encoder = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.address = None
        self.position = None  # NED
        self.velocity = (0.0, 0.0, 0.0)
        self.mode = None
        self.armed = False
        self.heard = 0
        self.heard_at: list[float] = []  # simulation time of each datagram
        self.acks: dict[int, int] = {}
        self.voltage: list[tuple[float, float]] = []
        self.integral = 0.0
        self.setpoints = 0
        self.thrust = 0.5

    def read(self) -> None:
        while True:
            try:
                data, self.address = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            now = self.fleet.time
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                self.heard += 1
                self.heard_at.append(now)
                self._use(msg, now)

    def _use(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.position = (msg.x, msg.y, msg.z)
            self.velocity = (msg.vx, msg.vy, msg.vz)
        elif kind == "HEARTBEAT":
            self.mode = msg.custom_mode
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
        elif kind == "SYS_STATUS":
            self.voltage.append((now, msg.voltage_battery / 1000.0))

    def send(self, msg) -> None:
        if self.address is not None:
            self.sock.sendto(msg.pack(self.encoder), self.address)

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(command, None)
        self.send(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p))

    def control(self, dt: float) -> None:
        """One PD step towards the hover point; setpoints go out even without a fix."""
        thrust, roll, pitch = 0.55, 0.0, 0.0
        if self.position is not None:
            x, y, z = self.position
            vx, vy, vz = self.velocity
            a_n = -1.0 * x - 1.6 * vx
            a_e = -1.0 * y - 1.6 * vy
            err_up = HOVER_Z + z  # NED z is down
            if self.armed and self.mode == OFFBOARD_MODE:
                self.integral = min(0.4, max(-0.4, self.integral + 0.3 * err_up * dt))
            a_up = 2.5 * err_up - 2.2 * (-vz)
            # facing east (NED yaw 90 deg): body x is east, body y is south
            pitch = max(-MAX_TILT, min(MAX_TILT, -a_e / G))
            roll = max(-MAX_TILT, min(MAX_TILT, -a_n / G))
            thrust = 0.5 * (1.0 + a_up / G + self.integral) / (math.cos(roll) * math.cos(pitch))
        self.thrust = max(0.0, min(1.0, thrust))
        self.send(mavlink.MAVLink_set_attitude_target_message(
            0, 1, 1, 0b111, quaternion_ned(roll, pitch, math.pi / 2), 0, 0, 0, self.thrust))
        self.setpoints += 1


def fly(speed: float, duration: float, seed: int) -> dict:
    base = free_udp_port_block(1)
    config = FleetConfig(
        vehicles=[VehicleConfig(battery_wh=20.0, link_drop_at=DROP_AT, link_drop_duration=DROP_FOR,
                                battery_fault_at=SAG_AT, battery_drain_factor=3.0,
                                battery_resistance_factor=3.0)],
        base_port=base, speed=speed, seed=seed,
        faults=FaultConfig(loss_to_vehicle_percent=5.0, loss_from_vehicle_percent=5.0,
                           jitter=0.05))
    fleet = EmulatedFleet(config)
    client = HoverClient(base, fleet)
    fleet.start()
    errors = {"before": [], "drop": [], "after": []}
    offboard_back_at = None
    thrust_before_sag = None
    try:
        last = time.monotonic()
        while fleet.time < duration:
            time.sleep(max(0.0, CONTROL_PERIOD - (time.monotonic() - last)))
            now_wall = time.monotonic()
            dt = (now_wall - last) * speed
            last = now_wall
            client.read()
            client.control(dt)
            t = fleet.time
            if t >= SETTLED_AT:  # the true height, also while the client is blind
                phase = "before" if t < DROP_AT else "drop" if t < DROP_AT + DROP_FOR else "after"
                errors[phase].append(abs(HOVER_Z - fleet.truth(0).position[2]))
            if thrust_before_sag is None and t >= SAG_AT:
                thrust_before_sag = client.thrust
            if client.address is None:
                continue
            if client.mode != OFFBOARD_MODE and client.setpoints > 3:
                client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0)  # (re-)enter Offboard
                if t > DROP_AT + DROP_FOR and offboard_back_at is None:
                    offboard_back_at = -1.0  # asked; the heartbeat will tell
            elif client.mode == OFFBOARD_MODE and not client.armed:
                client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if offboard_back_at == -1.0 and client.mode == OFFBOARD_MODE:
                offboard_back_at = t
        ep = fleet.endpoints[0]
        counters = ep.link.counters
        log = fleet.vehicles[0].autopilot.log
    finally:
        fleet.stop()
        client.sock.close()
    hold_at = next((t for t, _s, text in log if "offboard lost, holding" in text and t >= DROP_AT),
                   None)
    landed_by_failsafe = any("offboard lost, landing" in text for _t, _s, text in log)
    first_back = next((t for t in client.heard_at if t >= DROP_AT + DROP_FOR), None)
    gaps = [b - a for a, b in zip(client.heard_at, client.heard_at[1:])]
    v = client.voltage
    offered = counters.passed[1] + counters.lost_random[1] + counters.lost_dropped[1]
    v_before = next((u for t, u in reversed(v) if t < SAG_AT), None)

    def stats(values: list[float]) -> dict:
        if not values:
            return {"rms_m": None, "max_m": None}
        return {"rms_m": round(math.sqrt(sum(e * e for e in values) / len(values)), 4),
                "max_m": round(max(values), 4)}

    return {
        "benchmark": "faults",
        "sim_seconds": round(duration, 1), "speed": speed,
        "faults": {"loss_percent_each_way": 5.0, "jitter_s": 0.05,
                   "link_drop": [DROP_AT, DROP_FOR], "battery_sag_at_s": SAG_AT},
        "downlink_messages_offered": offered,
        "downlink_messages_heard": client.heard,
        "downlink_messages_lost": offered - client.heard,
        "downlink_loss_fraction": round(1 - client.heard / max(1, offered), 4),
        "uplink_setpoints_sent": client.setpoints,
        "uplink_lost_random": counters.lost_random[0],
        "uplink_lost_in_drop": counters.lost_dropped[0],
        "downlink_lost_in_drop": counters.lost_dropped[1],
        "longest_silence_s": round(max(gaps), 3) if gaps else None,
        "failsafe_hold_after_drop_s": None if hold_at is None else round(hold_at - DROP_AT, 3),
        "failsafe_landed": landed_by_failsafe,
        "first_message_after_restore_s": None if first_back is None
        else round(first_back - DROP_AT - DROP_FOR, 3),
        "offboard_resumed_after_restore_s": None if offboard_back_at in (None, -1.0)
        else round(offboard_back_at - DROP_AT - DROP_FOR, 3),
        "height_error_from_5s_to_drop": stats(errors["before"]),
        "height_error_during_drop": stats(errors["drop"]),
        "height_error_after_drop": stats(errors["after"]),
        "battery_voltage_before_sag_v": v_before,
        "battery_voltage_end_v": v[-1][1] if v else None,
        "throttle_before_sag": None if thrust_before_sag is None else round(thrust_before_sag, 3),
        "throttle_end": round(client.thrust, 3),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speed", type=float, default=2.0, help="emulator speed factor")
    p.add_argument("--duration", type=float, default=40.0, help="simulation seconds")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    print(json.dumps(fly(args.speed, args.duration, args.seed)))


if __name__ == "__main__":
    main()
