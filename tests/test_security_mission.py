"""Signing from the mission: the key's sources and checks, signed links to the real emulator
(in-process and as the run's subprocess), and the key kept out of every file and log."""

from __future__ import annotations

import asyncio
import os
import time
from pathlib import Path

import pytest
from test_security_support import (
    KEY,
    OTHER_KEY,
    mission_text,
    signed_mission,
    write_key,
    write_mission,
)

from groundstation.errors import FleetError, MissionError
from groundstation.fleet.link.emulator_process import EmulatorProcess, emulator_config
from groundstation.fleet.link.estop_marker import write_live
from groundstation.fleet.link.vehicle_link import VehicleLink
from groundstation.mission.schema import SIGNING_KEY_ENV
from sitl_emulator import EmulatedFleet
from sitl_emulator.config import config_from_dict

SECURITY = '\n[security]\nsigning_key_file = "mission.key"\n'


@pytest.fixture(autouse=True)
def _no_key_in_the_environment(monkeypatch):
    monkeypatch.delenv(SIGNING_KEY_ENV, raising=False)


def _problems(tmp_path: Path, extra: str) -> str:
    with pytest.raises(MissionError) as err:
        write_mission(tmp_path, mission_text(extra=extra))
    return err.value.message


# -- where the key comes from ------------------------------------------------------------------
def test_the_key_comes_from_its_file_or_the_environment(tmp_path, monkeypatch):
    mission = signed_mission(tmp_path)
    assert mission.security.signing_key() == KEY
    assert KEY.hex() not in repr(mission)
    plain = write_mission(tmp_path, mission_text(), name="plain.toml")
    assert plain.security.signing_key() is None  # signing off
    monkeypatch.setenv(SIGNING_KEY_ENV, OTHER_KEY.hex())
    assert plain.security.signing_key() == OTHER_KEY
    monkeypatch.setenv(SIGNING_KEY_ENV, KEY.hex().upper())
    assert signed_mission(tmp_path).security.signing_key() == KEY  # both, the same key


def test_bad_keys_are_mission_errors_that_never_show_the_value(tmp_path, monkeypatch):
    key_file = tmp_path / "mission.key"
    for text in ("ab" * 31 + "zz", "ab" * 16):
        key_file.write_text(text)
        os.chmod(key_file, 0o600)
        message = _problems(tmp_path, SECURITY)
        assert "security.signing_key_file: must be" in message and text not in message
    write_key(tmp_path)
    os.chmod(key_file, 0o644)
    message = _problems(tmp_path, SECURITY)
    assert "can be read by other users (mode 644); chmod 600" in message
    key_file.unlink()
    assert "security.signing_key_file: file not found" in _problems(tmp_path, SECURITY)
    message = _problems(tmp_path, "\n[security]\nrequire_signing = true\n")
    assert "security.require_signing: no signing key given" in message
    write_key(tmp_path)
    monkeypatch.setenv(SIGNING_KEY_ENV, OTHER_KEY.hex())
    message = _problems(tmp_path, SECURITY)
    assert "hold different keys" in message
    assert KEY.hex() not in message and OTHER_KEY.hex() not in message
    monkeypatch.setenv(SIGNING_KEY_ENV, "123")
    plain = write_mission(tmp_path, mission_text(), name="plain.toml")
    with pytest.raises(MissionError, match=f"{SIGNING_KEY_ENV}: must be 64 hex digits"):
        plain.security.signing_key()


def test_the_key_is_never_inline_in_the_mission(tmp_path):
    message = _problems(tmp_path, f'\n[security]\nsigning_key = "{KEY.hex()}"\n')
    assert "security.signing_key: unknown key" in message


# -- signed links to the real emulator ---------------------------------------------------------
def _in_process_fleet(mission, key: bytes | None) -> EmulatedFleet:
    return EmulatedFleet(config_from_dict(emulator_config(mission, signing_key=key))).start()


async def _wait_odometry(link: VehicleLink, count: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while link.status.odometry_count < count:
        assert time.monotonic() < deadline, "no odometry"
        await asyncio.sleep(0.05)


def test_a_signed_link_flies_a_vehicle_that_has_the_mission_key(tmp_path):
    mission = signed_mission(tmp_path)
    fleet = _in_process_fleet(mission, KEY)

    async def scenario() -> None:
        link = VehicleLink.for_mission(mission, 0, f"udpin://127.0.0.1:{fleet.ports()[0]}")
        assert link.signing and KEY.hex() not in repr(link)
        try:
            await link.connect(timeout=15.0)
            await _wait_odometry(link, 20, 10.0)
            assert await link.read_hover_thrust() == pytest.approx(0.5)
            await link.arm()  # a signed command, acknowledged
            assert fleet.truth(0).armed
            assert fleet.endpoints[0].signing_rejections == 0
            assert link.bridge.counters.rejected == 0 and link.bridge.counters.signed_out > 0
        finally:
            await link.close()

    try:
        asyncio.run(asyncio.wait_for(scenario(), 60.0))
    finally:
        fleet.stop()


@pytest.mark.parametrize("vehicle_key", [None, OTHER_KEY], ids=["unsigned", "other-key"])
def test_a_vehicle_without_the_mission_key_is_rejected(tmp_path, vehicle_key):
    mission = signed_mission(tmp_path)
    fleet = _in_process_fleet(mission, vehicle_key)

    async def scenario() -> None:
        link = VehicleLink.for_mission(mission, 0, f"udpin://127.0.0.1:{fleet.ports()[0]}")
        delivered = []
        link.on_odometry = lambda sample, _latest: delivered.append(sample)
        try:
            with pytest.raises(FleetError) as err:
                await link.connect(timeout=2.0)
            assert "signing may mismatch" in err.value.message
            assert "uav1: no autopilot heard" in err.value.message
            assert KEY.hex() not in err.value.message
            assert not delivered and link.latest is None
            c = link.bridge.counters
            assert c.accepted == 0 and (c.unsigned if vehicle_key is None else c.bad_signature)
        finally:
            await link.close()

    try:
        asyncio.run(asyncio.wait_for(scenario(), 60.0))
    finally:
        fleet.stop()


def test_the_run_emulator_gets_the_key_and_no_file_or_log_holds_it(tmp_path, monkeypatch):
    """The key from the environment only: the emulator subprocess signs with it, yet it is in
    neither the run folder, the emulator's command line and environment, nor its log."""
    monkeypatch.setenv(SIGNING_KEY_ENV, KEY.hex())
    mission = write_mission(tmp_path, mission_text(extra="\n[security]\nrequire_signing = true\n"))
    run_dir = tmp_path / "run"

    async def scenario(emulator: EmulatorProcess) -> None:
        link = VehicleLink.for_mission(mission, 0, emulator.addresses()[0])
        try:
            await link.connect(timeout=20.0)
            await _wait_odometry(link, 20, 15.0)
            await link.arm()
            await link.disarm()
            assert link.bridge.counters.rejected == 0
        finally:
            await link.close()

    with EmulatorProcess(mission, run_dir) as emulator:
        assert emulator.signing
        asyncio.run(asyncio.wait_for(scenario(emulator), 60.0))
        pid = emulator.proc.pid
        process = b"".join(Path(f"/proc/{pid}/{part}").read_bytes()
                           for part in ("cmdline", "environ"))
        write_live(run_dir, mission, emulator.addresses())
    blobs = {"emulator process": process}
    blobs.update({str(p): p.read_bytes() for p in run_dir.rglob("*") if p.is_file()})
    assert {"sitl_config.json", "sitl.log", "live.json"} <= {Path(n).name for n in blobs}
    for where, blob in blobs.items():
        assert KEY.hex().encode() not in blob.lower(), where
        assert KEY not in blob, where
