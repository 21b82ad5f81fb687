"""The ground station's signing bridge: MAVSDK talks signed MAVLink through it, unsigned or
wrongly signed telemetry never reaches MAVSDK."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry.telemetry import TelemetryAsync
from mavsdk.component_type import ComponentType
from pymavlink.dialects.v20 import common as mavlink

from groundstation.errors import FleetError
from groundstation.fleet.link.signing import FrameSigner, connect_signed, parse_key, split_frames
from sitl_emulator import EmulatedFleet, FleetConfig
from sitl_emulator.ports import free_udp_port_block

KEY = bytes(range(7, 39))
OTHER_KEY = bytes(32)


def _encoder() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def test_signed_frames_verify_with_pymavlink_and_tampering_is_caught():
    signer = FrameSigner(KEY)
    frame = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(_encoder())
    signed = signer.sign(frame)
    checker = mavlink.MAVLink(None)
    checker.robust_parsing = True
    checker.signing.secret_key = KEY
    (msg,) = checker.parse_buffer(signed)
    assert msg.get_type() == "COMMAND_LONG" and msg._signed and msg.param1 == 1
    receiver = FrameSigner(KEY)
    assert receiver.check(signed)
    assert not receiver.check(signed)  # the same frame again: replayed
    tampered = bytearray(signer.sign(frame))
    tampered[14] ^= 0x01
    assert not receiver.check(bytes(tampered))
    assert not receiver.check(frame)  # unsigned
    assert not FrameSigner(OTHER_KEY).check(signer.sign(frame))
    c = receiver.counters
    assert (c.accepted, c.replayed, c.bad_signature, c.unsigned) == (1, 1, 1, 1)
    assert KEY.hex() not in repr(receiver)


def test_frames_are_split_out_of_datagrams_with_junk():
    a = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(_encoder())
    b = FrameSigner(KEY).sign(a)
    frames, junk = split_frames(b"\x00\x01" + a + b + a[:5])
    assert frames == [a, b] and junk == 2 + 5


def test_bad_keys_are_refused_without_showing_them():
    secret = "c0ffee" * 10 + "zz"
    for text in (secret, "ab" * 16):
        with pytest.raises(FleetError) as err:
            parse_key(text)
        assert text not in str(err.value)
    assert parse_key(KEY.hex()) == KEY


async def _mavsdk_on(port: int, key: bytes):
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    bridge = connect_signed(mavsdk, f"udpin://127.0.0.1:{port}", key)
    return mavsdk, bridge


def _fleet(key: bytes | None) -> EmulatedFleet:
    base = free_udp_port_block(1)
    return EmulatedFleet(FleetConfig(base_port=base, speed=1.0,
                                     signing_key=key.hex() if key else "")).start()


def test_mavsdk_through_the_bridge_flies_a_signing_vehicle():
    async def scenario():
        fleet = _fleet(KEY)
        mavsdk, bridge = await _mavsdk_on(fleet.ports()[0], KEY)
        try:
            system = await mavsdk.first_autopilot(timeout_s=10)
            assert system is not None
            telemetry = TelemetryAsync(system)
            async for odometry in telemetry.subscribe_odometry():
                assert abs(odometry.position_body.z_m) < 0.05
                break
            await ActionAsync(system).arm()  # a signed command the vehicle accepts
            assert fleet.truth(0).armed
            assert fleet.endpoints[0].signing_rejections == 0
            assert bridge.counters.accepted > 10 and bridge.counters.signed_out > 0
            assert bridge.counters.rejected == 0
        finally:
            bridge.close()  # first: its reader thread feeds MAVSDK
            mavsdk.destroy()
            fleet.stop()

    asyncio.run(asyncio.wait_for(scenario(), 40))


@pytest.mark.parametrize("vehicle_key", [None, OTHER_KEY], ids=["unsigned", "wrong-key"])
def test_unsigned_or_wrongly_signed_telemetry_never_reaches_mavsdk(vehicle_key):
    async def scenario():
        fleet = _fleet(vehicle_key)
        mavsdk, bridge = await _mavsdk_on(fleet.ports()[0], KEY)
        try:
            assert await mavsdk.first_autopilot(timeout_s=2.5) is None
            c = bridge.counters
            assert c.accepted == 0
            assert (c.unsigned if vehicle_key is None else c.bad_signature) > 20
        finally:
            bridge.close()  # first: its reader thread feeds MAVSDK
            mavsdk.destroy()
            fleet.stop()

    asyncio.run(asyncio.wait_for(scenario(), 40))
