"""The emulator's MAVLink behaviour seen by a raw pymavlink ground station on UDP."""

from __future__ import annotations

import math
import random
import socket
import statistics
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_emulator import EmulatedFleet, VehicleConfig
from sitl_emulator.config import FleetConfig, MocapConfig
from sitl_emulator.modes import FlightMode
from sitl_emulator.ports import free_udp_port_block

GCS_SYSID = 255


class RawGroundStation:
    """Listens on the vehicle's port like ``udpin://`` and answers to whoever sent to it."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.settimeout(0.05)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.encoder = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
        self.vehicle_address = None
        self.pending: dict[str, list] = {}

    def close(self) -> None:
        self.sock.close()

    def _read(self) -> None:
        try:
            data, address = self.sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            return
        self.vehicle_address = address
        for msg in self.parser.parse_buffer(data) or []:
            queue = self.pending.setdefault(msg.get_type(), [])
            queue.append(msg)
            if len(queue) > 3000:
                del queue[:1000]

    def recv(self, kind: str, timeout: float = 5.0, where=lambda _m: True):
        """The oldest unread ``kind`` message satisfying ``where`` (older ones are dropped)."""
        deadline = time.monotonic() + timeout
        while True:
            queue = self.pending.setdefault(kind, [])
            while queue:
                msg = queue.pop(0)
                if where(msg):
                    return msg
            if time.monotonic() >= deadline:
                return None
            self._read()

    def collect(self, kind: str, count: int, timeout: float = 20.0) -> list:
        out = []
        deadline = time.monotonic() + timeout
        while len(out) < count and time.monotonic() < deadline:
            msg = self.recv(kind, timeout=deadline - time.monotonic())
            if msg is not None:
                out.append(msg)
        return out

    def send_raw(self, data: bytes) -> None:
        if self.vehicle_address is None:
            assert self.recv("HEARTBEAT") is not None
        self.sock.sendto(data, self.vehicle_address)

    def send(self, msg) -> None:
        self.send_raw(msg.pack(self.encoder))

    def command(self, sysid: int, command: int, *params: float, expect_ack: bool = True):
        p = list(params) + [0.0] * (7 - len(params))
        self.pending.pop("COMMAND_ACK", None)
        self.send(mavlink.MAVLink_command_long_message(sysid, 1, command, 0, *p))
        return self.recv("COMMAND_ACK", timeout=5.0 if expect_ack else 0.5,
                         where=lambda m: m.command == command)


@pytest.fixture
def start_fleet():
    """Start a fleet on free ports with a raw GCS per vehicle; everything stops on teardown."""
    started = []

    def start(vehicles=None, **config):
        vehicles = vehicles or [VehicleConfig()]
        base = free_udp_port_block(len(vehicles))
        gcs = [RawGroundStation(base + i) for i in range(len(vehicles))]
        started.extend(gcs)
        fleet = EmulatedFleet(FleetConfig(vehicles=vehicles, base_port=base, **config))
        started.append(fleet.start())
        return fleet, gcs

    yield start
    for thing in reversed(started):
        thing.stop() if isinstance(thing, EmulatedFleet) else thing.close()


def test_heartbeat_identifies_a_px4_quadrotor_per_port(start_fleet):
    fleet, gcs = start_fleet([VehicleConfig(), VehicleConfig()])
    for index, g in enumerate(gcs):
        hb = g.recv("HEARTBEAT")
        assert hb is not None
        assert hb.get_srcSystem() == index + 1 and hb.get_srcComponent() == 1
        assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 framing
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == FlightMode.HOLD.custom_mode == (4 << 16) | (3 << 24)


def test_every_command_is_acknowledged_including_intervals_and_requests(start_fleet):
    fleet, (g,) = start_fleet(speed=4.0)
    ack = g.command(1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    mavlink.MAVLINK_MSG_ID_ATTITUDE, 200_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    stamps = [m.time_boot_ms for m in g.collect("ATTITUDE", 6)[1:]]
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert gaps and all(abs(gap - 200) <= 5 for gap in gaps)  # simulation milliseconds

    ack = g.command(1, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    version = g.recv("AUTOPILOT_VERSION")
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET

    ack = g.command(1, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    home = g.recv("HOME_POSITION")
    assert (home.x, home.y, home.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)

    assert g.command(1, 31999).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert g.command(1, mavlink.MAV_CMD_REQUEST_MESSAGE, 9999).result == \
        mavlink.MAV_RESULT_UNSUPPORTED
    ack = g.command(1, mavlink.MAV_CMD_DO_SET_MODE, 1, 1, 0)  # MANUAL: needs an RC
    assert ack.result == mavlink.MAV_RESULT_DENIED
    ack = g.command(1, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0)  # OFFBOARD without setpoints
    assert ack.result == mavlink.MAV_RESULT_DENIED


def test_parameters_over_the_parameter_protocol(start_fleet):
    fleet, (g,) = start_fleet()
    g.recv("HEARTBEAT")
    g.send(mavlink.MAVLink_param_request_list_message(1, 1))
    values = g.collect("PARAM_VALUE", len(fleet.vehicles[0].params))
    names = {v.param_id for v in values}
    assert {"MPC_THR_HOVER", "COM_OF_LOSS_T", "BAT_LOW_THR", "COM_OBL_RC_ACT"} <= names
    g.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.8,
                                             mavlink.MAV_PARAM_TYPE_REAL32))
    echo = g.recv("PARAM_VALUE", where=lambda m: m.param_id == "COM_OF_LOSS_T")
    assert echo.param_value == pytest.approx(0.8)
    assert fleet.vehicles[0].params["COM_OF_LOSS_T"] == pytest.approx(0.8)
    g.send(mavlink.MAVLink_param_set_message(1, 1, b"BAT_LOW_THR", 5.0,
                                             mavlink.MAV_PARAM_TYPE_REAL32))  # out of range
    echo = g.recv("PARAM_VALUE", where=lambda m: m.param_id == "BAT_LOW_THR")
    assert echo.param_value == pytest.approx(0.15)


def _unknown_message_frame(sysid: int = 255) -> bytes:
    payload = bytes(range(12))
    header = bytes([0xFD, len(payload), 0, 0, 7, sysid, 190, 0x34, 0x12, 0x00])
    return header + payload + b"\x00\x00"  # msg id 0x1234 does not exist; CRC unknowable


def test_garbage_and_foreign_commands_do_not_hurt(start_fleet):
    fleet, (g,) = start_fleet()
    g.recv("HEARTBEAT")
    rng = random.Random(4)
    for _ in range(300):
        g.send_raw(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
    arm = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                               1, 0, 0, 0, 0, 0, 0).pack(g.encoder)
    for cut in (1, 5, 11, len(arm) - 1):
        g.send_raw(arm[:cut])  # truncated: must not arm, must not poison the next datagram
    g.send_raw(_unknown_message_frame())
    g.send_raw(b"\xfd\xff" + bytes(20))  # a header announcing 255 bytes that never come
    # commands and setpoints for another system: no answer, no effect
    assert g.command(99, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, expect_ack=False) is None
    for _ in range(5):
        g.send(mavlink.MAVLink_set_attitude_target_message(
            0, 99, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5))
    ack = g.command(1, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED  # the foreign setpoints did not count
    assert not fleet.truth(0).armed
    # and it still answers correctly
    assert fleet.running
    assert g.command(1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
        mavlink.MAV_RESULT_ACCEPTED
    assert g.recv("HEARTBEAT", where=lambda m: m.base_mode & 128) is not None
    assert fleet.endpoints[0].rejected > 0


def test_offboard_loss_holds_then_lands(start_fleet):
    fleet, (g,) = start_fleet(speed=3.0)
    g.recv("HEARTBEAT")
    g.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_FAIL_ACT_T", 1.5,
                                             mavlink.MAV_PARAM_TYPE_REAL32))
    assert g.recv("PARAM_VALUE", where=lambda m: m.param_id == "COM_FAIL_ACT_T")
    assert g.command(1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    q_ned = [math.sqrt(0.5), 0, 0, math.sqrt(0.5)]  # level, nose east (ENU yaw 0)

    def setpoint(thrust: float) -> None:
        g.send(mavlink.MAVLink_set_attitude_target_message(
            int(fleet.time * 1000), 1, 1, 0b111, q_ned, 0, 0, 0, thrust))

    setpoint(0.5)
    assert g.command(1, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == 0
    # climb to about a metre on the true height, then go silent
    while fleet.truth(0).position[2] < 1.0:
        up = fleet.truth(0)
        setpoint(0.62 if up.velocity[2] < 0.8 else 0.5)
        time.sleep(0.01)
    setpoint(0.5)
    hold = g.recv("HEARTBEAT", timeout=10, where=lambda m: m.custom_mode == (4 << 16 | 3 << 24))
    assert hold is not None
    land = g.recv("HEARTBEAT", timeout=10, where=lambda m: m.custom_mode == (4 << 16 | 6 << 24))
    assert land is not None
    assert g.recv("HEARTBEAT", timeout=20, where=lambda m: not m.base_mode & 128) is not None
    lost_after = fleet.vehicles[0].autopilot.offboard.time  # the last setpoint received
    log = [(t, text) for t, _s, text in fleet.vehicles[0].autopilot.log]
    hold_at = next(t for t, text in log if "offboard lost, holding" in text)
    land_at = next(t for t, text in log if "offboard lost, landing" in text)
    assert hold_at - lost_after == pytest.approx(0.5, abs=0.01)
    assert land_at - hold_at == pytest.approx(1.5, abs=0.01)
    truth = fleet.truth(0)
    assert truth.on_ground and not truth.armed


def test_mocap_odometry_noise_matches_the_configuration(start_fleet):
    mocap = MocapConfig(position_noise=0.01, attitude_noise=math.radians(1.0), latency=0.02)
    fleet, (g,) = start_fleet(speed=25.0, mocap=mocap)
    samples = g.collect("ODOMETRY", 1500, timeout=30)
    assert len(samples) == 1500
    assert {(s.frame_id, s.child_frame_id) for s in samples} == {
        (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD)}
    assert {s.estimator_type for s in samples} == {mavlink.MAV_ESTIMATOR_TYPE_MOCAP}
    for axis in ("x", "y", "z"):
        values = [getattr(s, axis) for s in samples]
        assert statistics.fmean(values) == pytest.approx(0.0, abs=0.002)
        assert statistics.stdev(values) == pytest.approx(0.01, rel=0.12)
    # the vehicle rests level facing east: roll and pitch noise is the attitude noise
    rolls, pitches = [], []
    for s in samples:
        w, x, y, z = s.q
        rolls.append(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
        pitches.append(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
    assert statistics.stdev(rolls) == pytest.approx(math.radians(1.0), rel=0.12)
    assert statistics.stdev(pitches) == pytest.approx(math.radians(1.0), rel=0.12)
    # 100 Hz in simulation time, stamped at capture
    stamps = [s.time_usec for s in samples]
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    # exact multiples of the period (UDP may lose a datagram when this machine is busy)
    assert all(gap % 10000 == 0 and gap > 0 for gap in gaps)
    assert statistics.median(gaps) == 10000
