"""The signing clock follows the wall clock (MAVLink spec: 10 us units since 2015-01-01).

pymavlink adds 10 us per signed frame and never reads the clock again, so the emulator's
stamps fell behind real time (232 s behind after 234 s) and a verifier that started later
(``groundstation estop`` on a run ten minutes old) took the vehicle's stream for a replay.
Ten minutes are emulated by moving the wall clock (``time.time``) ten minutes ahead while the
emulated vehicle streams; the fleet paces itself on the monotonic clock, so only the signing
clocks see the jump.
"""

from __future__ import annotations

import secrets
import struct
import time

import pytest

from groundstation.fleet.link.estop_marker import LiveVehicle
from groundstation.fleet.link.mavlink_estop import stop_vehicles
from sitl_emulator import EmulatedFleet, FleetConfig, VehicleConfig
from sitl_emulator.ports import free_udp_port_block
from sitl_emulator.signing import EPOCH_2015, signing_timestamp

pytestmark = pytest.mark.timeout(60)


def _stamp(frame: bytes) -> int:
    low, high = struct.unpack("<IH", frame[-12:-6])
    return low | high << 32


def test_the_emulator_signs_with_the_wall_clock_strictly_increasing(monkeypatch) -> None:
    from pymavlink.dialects.v20 import common as mavlink

    from sitl_emulator.signing import advance_outgoing, enable_outgoing

    key = secrets.token_bytes(32)
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    enable_outgoing(enc, key)
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    stamps = []
    for _ in range(50):  # many frames within one 10 us tick: still strictly increasing
        advance_outgoing(enc)
        stamps.append(_stamp(hb.pack(enc)))
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    later = time.time() + 600.0
    monkeypatch.setattr(time, "time", lambda: later)
    advance_outgoing(enc)
    stamp = _stamp(hb.pack(enc))
    assert stamp > stamps[-1]
    assert abs(stamp / 1e5 + EPOCH_2015 - later) < 0.01  # on the wall clock, to 10 ms


def test_estop_is_answered_by_a_signing_vehicle_after_a_ten_minute_stream(monkeypatch) -> None:
    key = secrets.token_bytes(32)
    base = free_udp_port_block(1)
    fleet = EmulatedFleet(FleetConfig(vehicles=[VehicleConfig()], base_port=base, speed=5.0,
                                      signing_key=key.hex()))
    real = time.time
    fleet.start()
    try:
        time.sleep(1.0)  # the vehicle streams, signed, to the (absent) ground station's port
        first = signing_timestamp()
        monkeypatch.setattr(time, "time", lambda: real() + 600.0)  # ten minutes later
        assert signing_timestamp() - first >= 600 * 100_000
        time.sleep(0.3)  # the stream goes on into the eleventh minute
        results = stop_vehicles([LiveVehicle("uav1", f"udpin://127.0.0.1:{base}")], key=key,
                                timeout=5.0)
    finally:
        fleet.stop()
    (r,) = results
    assert r.acked, r.line()
    assert r.line() == "uav1: extruder off acked, land acked"
