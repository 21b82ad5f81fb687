"""Two UAVs print at the same time in a parallel mission (slow test: a flight of the emulator).

Two small rings 6 m apart, each one chunk on the ground, and a pad beyond each ring: the
forecast gives each UAV the ring next to it at once, and the flight must do the same: the two
print legs overlap in time, the clearance flown never drops below the separation, and the
flight follows the forecast (assignment, order, makespan within 10 %).
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
import trimesh
from demo_mission import demo_text

from groundstation.mission import load_mission
from groundstation.session import RunSession

pytestmark = pytest.mark.slow


def _mission(tmp_path: Path) -> Path:
    ring = trimesh.creation.annulus(r_min=0.12, r_max=0.2, height=0.1, sections=32)
    left, right = ring.copy(), ring.copy()
    left.apply_translation((-3.0, 0.0, 0.05))
    right.apply_translation((3.0, 0.0, 0.05))
    mesh = tmp_path / "two_rings.stl"
    trimesh.util.concatenate([left, right]).export(mesh)
    text = (demo_text(mesh=mesh)
            .replace("base = [-1.5, -1.5, 0.0]", "base = [-4.5, 0.0, 0.0]")
            .replace("base = [1.5, -1.5, 0.0]", "base = [4.5, 0.0, 0.0]"))
    path = tmp_path / "two_rings.toml"
    path.write_text(text + '\n[run]\nallocation = "parallel"\nseparation = 0.8\n')
    return path


def test_two_uavs_print_at_the_same_time(tmp_path: Path) -> None:
    session = RunSession(load_mission(_mission(tmp_path)), out_root=tmp_path / "runs")
    s = asyncio.run(session.run())
    assert s["completed"], s["errors"]
    sorties = [(so["uav"], so["start"], so["end"]) for c in s["chunks"] for so in c["sorties"]]
    assert {u for u, _, _ in sorties} == {"uav1", "uav2"}
    (u1, a0, a1), (u2, b0, b1) = sorted(sorties)
    overlap = min(a1, b1) - max(a0, b0)
    assert u1 != u2 and overlap > 10.0, sorties  # seconds of vehicle time printing together
    assert s["min_separation_m"] is not None and s["min_separation_m"] >= 0.8
    from forecast_agreement import forecast_agreement

    flown, expected, makespan, forecast = forecast_agreement(session)
    assert flown == expected
    assert abs(makespan - forecast) <= 0.1 * forecast, (makespan, forecast)
