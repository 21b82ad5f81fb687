"""MAVLink 2 signing in the emulator: all signed out, only signed commands in, no key leaks."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_faults_support import GCS_SYSID, Gcs, start, stop

from sitl_emulator import FleetConfig, SitlConfigError
from sitl_emulator.config import config_from_dict
from sitl_emulator.ports import free_udp_port_block

KEY = bytes(range(100, 132))
OTHER_KEY = bytes(range(32))
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
VENV_BIN = Path(sys.executable).parent


@pytest.fixture
def signed_fleet():
    fleet, (g,) = start(key=KEY, speed=2.0)
    yield fleet, g
    stop(fleet, [g])


def _intruder(port_owner: Gcs, key: bytes | None) -> Gcs:
    """A second sender on the vehicle's link: same socket address as the real ground station
    (an attacker on the network spoofs it), its own encoder."""
    intruder = Gcs.__new__(Gcs)
    intruder.__dict__.update(port_owner.__dict__)
    intruder.encoder = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
    if key is not None:
        intruder.encoder.signing.secret_key = key
        intruder.encoder.signing.sign_outgoing = True
        intruder.encoder.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return intruder


def test_everything_the_vehicle_sends_is_signed_with_the_key(signed_fleet):
    fleet, g = signed_fleet
    g.read(0.5)
    assert len(g.heard) > 20 and g.bad == 0  # the parser holds the key: all verified
    assert all(h.msg._signed for h in g.heard)
    wrong = mavlink.MAVLink(None)
    wrong.robust_parsing = True
    wrong.signing.secret_key = OTHER_KEY
    frame = bytes(g.heard[-1].msg.get_msgbuf())
    assert [m.get_type() for m in wrong.parse_buffer(frame)] == ["BAD_DATA"]


def test_unsigned_and_wrongly_signed_commands_and_setpoints_are_rejected(signed_fleet):
    fleet, g = signed_fleet
    g.wait("HEARTBEAT")
    for key in (None, OTHER_KEY):
        bad = _intruder(g, key)
        for _ in range(5):
            bad.setpoint(0.6)
        assert bad.command(ARM, 1, timeout=0.6) is None
        assert bad.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0, timeout=0.6) is None
        bad.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 5.0,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))
    g.read(0.3)
    truth = fleet.truth(0)
    assert not truth.armed and truth.mode == "HOLD"
    assert fleet.vehicles[0].params["COM_OF_LOSS_T"] == pytest.approx(0.5)
    assert fleet.vehicles[0].autopilot.offboard is None
    ep = fleet.endpoints[0]
    assert ep.signing_rejections == 2 * (5 + 2 + 1)
    rejected = ep.signature_check.rejected
    assert sum(rejected.values()) == ep.signing_rejections
    warnings = [m.text for m in g.of("STATUSTEXT") if "Signing" in m.text]
    assert len(warnings) == 1  # said once, however many are rejected
    # the real ground station, signing with the key, still commands the vehicle
    g.setpoint(0.5)
    assert g.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == 0
    g.setpoint(0.5)
    assert g.command(ARM, 1).result == 0
    assert fleet.truth(0).armed


def test_replayed_and_forged_future_frames_do_not_lock_out_the_ground_station(signed_fleet):
    fleet, g = signed_fleet
    g.wait("HEARTBEAT")
    request = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 30, 0, 0, 0, 0, 0, 0).pack(g.encoder)
    g.send_raw(request)
    assert g.wait("COMMAND_ACK") is not None
    mark = len(g.heard)
    g.send_raw(request)  # a captured frame sent again: its timestamp is old
    g.read(0.4)
    assert not [h for h in g.heard[mark:] if h.msg.get_type() == "COMMAND_ACK"]
    # a forged frame claiming a far-future timestamp with a wrong signature
    future = _intruder(g, OTHER_KEY)
    future.encoder.signing.timestamp = g.encoder.signing.timestamp + 10**9
    future.command(ARM, 1, timeout=0.3)
    assert g.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 30).result == 0
    assert fleet.endpoints[0].signature_check.rejected


def test_a_bad_key_is_a_config_error_that_never_shows_the_value():
    secret = "ab" * 31 + "zz"
    for value in (secret, "abcd" * 8, 1234):
        with pytest.raises(SitlConfigError) as err:
            config_from_dict({"signing_key": value})
        assert "signing_key" in err.value.message
        assert str(value) not in err.value.message
    config = FleetConfig(signing_key=KEY.hex())
    assert KEY.hex() not in repr(config) and config.signing_secret == KEY


def test_the_key_never_appears_in_the_emulator_output(tmp_path):
    base = free_udp_port_block(1)
    path = tmp_path / "signed.json"
    path.write_text(json.dumps({"signing_key": KEY.hex(), "base_port": base, "speed": 2.0}))
    g = Gcs(base)
    proc = subprocess.Popen([str(VENV_BIN / "sitl-emulator"), "--config", str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        g.wait("HEARTBEAT", timeout=10)
        unsigned = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
        g.send_raw(mavlink.MAVLink_command_long_message(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0,
                                                        0).pack(unsigned))
        g.read(0.5)
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        g.close()
    assert proc.returncode == 0
    texts = [m.text for m in g.of("STATUSTEXT")]
    assert any("Signing" in t for t in texts)  # it did reject the unsigned arm
    for blob in (out, err, *texts):
        assert KEY.hex() not in blob.lower() and KEY.hex().upper() not in blob
    assert KEY not in b"".join(bytes(h.msg.get_msgbuf()) for h in g.heard)


def test_the_key_can_come_from_a_file_given_on_the_command_line(tmp_path):
    base = free_udp_port_block(1)
    key_file = tmp_path / "mission.key"
    key_file.write_text(KEY.hex() + "\n")
    g = Gcs(base, check_key=KEY)
    proc = subprocess.Popen([str(VENV_BIN / "sitl-emulator"), "--base-port", str(base),
                             "--signing-key-file", str(key_file), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        heartbeat = g.wait("HEARTBEAT", timeout=10)  # the parser holds the key: verified
        assert heartbeat is not None and heartbeat._signed
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        g.close()
    assert proc.returncode == 0 and KEY.hex() not in out + err
    key_file.write_text("12" * 20)
    for path in (key_file, tmp_path / "missing.key"):
        bad = subprocess.run([str(VENV_BIN / "sitl-emulator"), "--signing-key-file", str(path)],
                             capture_output=True, text=True, timeout=20)
        assert bad.returncode == 2 and "Traceback" not in bad.stderr
        assert "signing" in bad.stderr and "12" * 20 not in bad.stderr
