"""MAVLink fuzzing: 100k random and mutated packets at the emulator and at the ground station's
link (MAVSDK), then a real client on each side must still get correct answers."""

from __future__ import annotations

import asyncio
import math
import random
import socket
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_faults_support import Gcs

from groundstation.fleet.link.vehicle_link import VehicleLink
from sitl_emulator import EmulatedFleet, FleetConfig
from sitl_emulator.ports import free_udp_port_block

PACKETS = 100_000
KEY = bytes(range(1, 33))
IN_FLIGHT = 400  # datagrams sent ahead of what the emulator has read (its buffer holds more)


def _seed_messages(sysid: int) -> list:
    """Valid messages of the kinds a ground station sends, addressed to ``sysid``."""
    q = [1.0, 0.0, 0.0, 0.0]
    M = mavlink
    return [
        M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
        M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                       1, 0, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_NAV_TAKEOFF, 0,
                                       0, 0, 0, 0, 0, 0, math.nan),
        M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                       30, 1e5, 0, 0, 0, 0, 0),
        M.MAVLink_command_int_message(sysid, 1, 6, M.MAV_CMD_DO_SET_MODE, 0, 0,
                                      1, 6, 0, 0, 0, 0, 0),
        M.MAVLink_set_attitude_target_message(0, sysid, 1, 0b111, q, 0, 0, 0, 0.6),
        M.MAVLink_param_request_read_message(sysid, 1, b"MPC_THR_HOVER", -1),
        M.MAVLink_param_set_message(sysid, 1, b"COM_OF_LOSS_T", 0.7, M.MAV_PARAM_TYPE_REAL32),
        M.MAVLink_param_request_list_message(sysid, 1),
        M.MAVLink_timesync_message(0, 5),
        M.MAVLink_ping_message(1, 2, 0, 0),
        M.MAVLink_mission_request_list_message(sysid, 1, 0),
        M.MAVLink_file_transfer_protocol_message(0, sysid, 1, list(range(251))),
        M.MAVLink_odometry_message(1, 1, 8, 1, 2, 3, q, 0, 0, 0, 0, 0, 0, [math.nan] * 21,
                                   [math.nan] * 21, 0, 6, 50),
    ]


def _reframe(frame: bytes, payload: bytes) -> bytes:
    """A MAVLink 2 frame with ``payload`` and a correct CRC (so the parser decodes it)."""
    msgid = frame[7] | frame[8] << 8 | frame[9] << 16
    header = bytearray(frame[:10])
    header[1] = len(payload)
    crc = mavlink.x25crc(bytes(header[1:]) + payload)
    crc.accumulate(bytes([mavlink.mavlink_map[msgid].crc_extra]))
    return bytes(header) + payload + struct.pack("<H", crc.crc)


def fuzz_packets(count: int, seed: int, sysids: list[int]) -> list[bytes]:
    """``count`` hostile datagrams: random bytes, bit flips, truncations, wrong CRCs, unknown
    ids, other system ids, and well-formed frames whose payload is random."""
    rng = random.Random(seed)
    senders = [mavlink.MAVLink(None, srcSystem=s, srcComponent=rng.randrange(256))
               for s in (255, 1, 2, 77, 0)]
    valid = [m.pack(rng.choice(senders)) for s in sysids for m in _seed_messages(s)]
    out = []
    for _ in range(count):
        kind = rng.randrange(7)
        base = bytearray(rng.choice(valid))
        if kind == 0:  # noise
            out.append(rng.randbytes(rng.randrange(1, 300)))
        elif kind == 1:  # flipped bits, CRC left as it was
            for _ in range(rng.randrange(1, 6)):
                base[rng.randrange(len(base))] ^= 1 << rng.randrange(8)
            out.append(bytes(base))
        elif kind == 2:  # truncated
            out.append(bytes(base[:rng.randrange(1, len(base))]))
        elif kind == 3:  # wrong CRC
            base[-2:] = rng.randbytes(2)
            out.append(bytes(base))
        elif kind == 4:  # an unknown message id
            base[7:10] = rng.choice([b"\x39\x30\x00", b"\xff\xff\xff", b"\x00\x00\x01"])
            out.append(bytes(base))
        elif kind == 5:  # header lies about the length, or a signed flag without signature
            base[1] = rng.randrange(256)
            base[2] = rng.randrange(256)
            out.append(bytes(base))
        else:  # well formed, random payload (NaNs, huge values, odd ids, other targets)
            length = rng.randrange(1, 256)
            out.append(_reframe(bytes(base), rng.randbytes(length)))
    return out


@pytest.mark.parametrize("key", [None, KEY], ids=["open", "signed"])
def test_the_emulator_survives_100k_hostile_packets_and_still_answers(key):
    base = free_udp_port_block(1)
    fleet = EmulatedFleet(FleetConfig(base_port=base, speed=1.0,
                                      signing_key=key.hex() if key else "")).start()
    g = Gcs(base, fleet, key=key, check_key=key)
    try:
        assert g.wait("HEARTBEAT") is not None
        ep = fleet.endpoints[0]
        packets = fuzz_packets(PACKETS, seed=9, sysids=[1, 2, 0])
        start_datagrams = ep.datagrams
        deadline = time.monotonic() + 60
        for i, data in enumerate(packets):
            g.send_raw(data)
            if i % 50 == 0:
                g.heard.clear()
                while i - (ep.datagrams - start_datagrams) > IN_FLIGHT:
                    assert time.monotonic() < deadline and fleet.running
                    time.sleep(0.0005)
        while ep.datagrams - start_datagrams < PACKETS and time.monotonic() < deadline:
            time.sleep(0.01)
        assert ep.datagrams - start_datagrams >= PACKETS * 0.99
        assert fleet.running and fleet.error is None
        assert ep.rejected > PACKETS // 10
        if key is not None:  # nothing of the unsigned flood commanded the vehicle
            assert ep.signing_rejections > PACKETS // 10
            assert fleet.vehicles[0].autopilot.offboard is None
            assert not fleet.truth(0).armed and fleet.vehicles[0].reboots == 0
            assert fleet.vehicles[0].params["COM_OF_LOSS_T"] == pytest.approx(0.5)
        # a real client still gets correct answers (after a reboot the fuzz may have caused)
        g.heard.clear()
        hb = g.wait("HEARTBEAT", timeout=8)
        assert hb is not None and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        ack = g.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE,
                        50_000)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        mark = len(g.heard)
        attitude = [g.wait("ATTITUDE", after=mark) for _ in range(3)]
        assert all(a is not None for a in attitude)
        ack = g.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        interval = g.wait("MESSAGE_INTERVAL")
        assert interval.interval_us == 50_000
    finally:
        fleet.stop()
        g.close()


class FakeVehicle:
    """A UDP socket pretending to be PX4 system 1 in front of a ground station's udpin port."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.target = ("127.0.0.1", port)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.target)

    def heartbeat(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 << 16 | 3 << 24, 3, 3))

    def odometry(self, usec: int, ned: tuple[float, float, float], sysid: int = 1) -> None:
        q = [math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)]  # level, nose east
        mav = self.mav if sysid == 1 else mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.sock.sendto(mavlink.MAVLink_odometry_message(
            usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, *ned, q,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [math.nan] * 21, [math.nan] * 21, 0,
            mavlink.MAV_ESTIMATOR_TYPE_MOCAP, 100).pack(mav), self.target)


def test_the_ground_station_link_survives_100k_hostile_packets():
    async def scenario():
        port = free_udp_port_block(1)
        link = VehicleLink("uav1", f"udpin://127.0.0.1:{port}")
        fake = FakeVehicle(port)
        connecting = asyncio.ensure_future(link.connect(timeout=15))
        try:
            while not connecting.done():
                fake.heartbeat()
                await asyncio.sleep(0.05)
            await connecting
            for i, data in enumerate(fuzz_packets(PACKETS, seed=11, sysids=[1, 0, 2])):
                fake.sock.sendto(data, fake.target)
                if i % 200 == 0:
                    fake.heartbeat()
                    await asyncio.sleep(0.001)
            # valid telemetry again: the link delivers it, converted to ENU
            for k in range(50):
                fake.heartbeat()
                fake.odometry(10_000_000 + k, (1.0, 2.0, -3.0))
                await asyncio.sleep(0.01)
                latest = link.latest
                if latest is not None and latest.t == 10.0 + k * 1e-6:
                    break
            latest = link.latest
            assert latest is not None and latest.t >= 10.0
            assert [round(c, 6) for c in latest.position] == [2.0, 1.0, 3.0]  # NED -> ENU
            assert abs(latest.yaw) < 1e-6  # nose east is ENU yaw 0
            # another system's odometry does not reach this vehicle's link
            fake.odometry(20_000_000, (9.0, 9.0, -9.0), sysid=2)
            await asyncio.sleep(0.2)
            assert [round(c, 6) for c in link.latest.position] == [2.0, 1.0, 3.0]
        finally:
            if not connecting.done():
                connecting.cancel()
            await link.close()
            fake.sock.close()

    asyncio.run(asyncio.wait_for(scenario(), 90))
