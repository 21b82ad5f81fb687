"""Small mission files for the security, estop and mission-fault tests (no tests here)."""

from __future__ import annotations

import os
from pathlib import Path

from groundstation.mission import Mission, load_mission
from sitl_emulator.ports import free_udp_port_block

ROOT = Path(__file__).resolve().parents[1]
RING = ROOT / "missions" / "meshes" / "small_ring.stl"
KEY = bytes(range(40, 72))
OTHER_KEY = bytes(range(200, 232))


def mission_text(uavs: tuple[str, ...] = ("uav1",), extra: str = "", speed: float = 4.0,
                 base_port: int | None = None) -> str:
    """A valid mission for ``uavs`` with ``extra`` TOML appended (sections of one's own).

    Paced by the wall clock (``sitl.lockstep = false``): these tests talk to the vehicles with
    scripted clients and no pilot, so nothing would answer strict lockstep's control steps."""
    port = free_udp_port_block(len(uavs)) if base_port is None else base_port
    fleet = "".join(
        f'[[fleet.uavs]]\nname = "{name}"\nmaterial_m3 = 0.02\nbase = [{2.0 * i}, 0.0, 0.0]\n'
        for i, name in enumerate(uavs))
    return (f'name = "security_test"\n[mesh]\npath = "{RING}"\n[fleet]\n{fleet}'
            f"[sitl]\nspeed = {speed}\nbase_port = {port}\nwind_gust_std = 0.0\nlockstep = false\n"
            f"{extra}")


def write_key(folder: Path, key: bytes = KEY, name: str = "mission.key") -> Path:
    """A key file only its owner can read, as docs/security.md asks."""
    path = folder / name
    path.write_text(key.hex() + "\n")
    os.chmod(path, 0o600)
    return path


def write_mission(folder: Path, text: str, name: str = "mission.toml") -> Mission:
    path = folder / name
    path.write_text(text)
    return load_mission(path)


def signed_mission(folder: Path, key: bytes = KEY, **kwargs: object) -> Mission:
    write_key(folder, key)
    extra = str(kwargs.pop("extra", ""))
    return write_mission(folder, mission_text(
        extra=extra + '\n[security]\nsigning_key_file = "mission.key"\n', **kwargs))
