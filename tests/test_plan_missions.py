"""``groundstation plan`` with its expected schedule succeeds for every bundled mission, and for
other meshes planned with the paper's (sequential) and the parallel mission's settings
(``--mesh``): the forecast never ends in an error for a mission the fleet can print.

Each plan is checked, not only its exit code: every chunk of plan.json is scheduled, and no
chunk starts before the chunks it rests on have ended.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import trimesh

from groundstation.cli import main

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


def _planned(out: Path) -> None:
    """plan.json's chunks are all in schedule.csv, each after its supports."""
    chunks = json.loads((out / "plan.json").read_text())["chunks"]
    with (out / "schedule.csv").open() as f:
        rows = list(csv.DictReader(f))
    starts: dict[int, float] = {}
    ends: dict[int, float] = {}
    for r in rows:
        c = int(r["chunk"])
        starts[c] = min(starts.get(c, float("inf")), float(r["start_s"]))
        ends[c] = max(ends.get(c, float("-inf")), float(r["end_s"]))
    assert set(starts) == {int(c["id"]) for c in chunks}
    for c in chunks:
        for support in c.get("depends_on", ()):
            assert starts[int(c["id"])] >= ends[int(support)] - 1e-6, (c["id"], support)


def _plan(args: list[str]) -> None:
    assert main(["plan", *args, "--quiet"]) == 0


# the paper mission itself: tests/test_schedule.py (it once ended in a deadlock)
@pytest.mark.slow
@pytest.mark.parametrize("mission", ["quick_demo.toml", "fleet_parallel.toml"])
def test_every_bundled_mission_is_planned_with_its_schedule(tmp_path: Path, mission: str) -> None:
    out = tmp_path / mission
    _plan([str(MISSIONS / mission), "--out", str(out)])
    _planned(out)


@pytest.fixture(scope="module")
def tower(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A mesh no mission was made for: a hollow cylinder 1.2 m across and 0.35 m tall."""
    mesh = trimesh.creation.annulus(r_min=0.52, r_max=0.6, height=0.35, sections=48)
    mesh.apply_translation((0.0, 0.0, 0.175))
    path = tmp_path_factory.mktemp("meshes") / "tower.stl"
    mesh.export(path)
    return path


@pytest.mark.parametrize("mission", ["paper_rectangle.toml", "fleet_parallel.toml"])
@pytest.mark.parametrize("mesh", ["tower", "small_ring"])
def test_other_meshes_are_planned_with_the_paper_and_parallel_settings(
        tmp_path: Path, tower: Path, mission: str, mesh: str) -> None:
    path = tower if mesh == "tower" else MISSIONS / "meshes" / "small_ring.stl"
    out = tmp_path / f"{mission}-{mesh}"
    _plan([str(MISSIONS / mission), "--mesh", str(path), "--out", str(out)])
    _planned(out)
