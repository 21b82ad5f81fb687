"""The search on shells and its stability: the tank plans with the paper's loads, a multi-start
gives the same plan for the mesh shifted by 1 mm, and a fleet too small gets actionable advice."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.errors import PlanningError
from groundstation.mission import load_mission
from groundstation.planning import plan_mission, planner
from groundstation.planning.beam_search import BeamSearch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "missions" / "meshes"))
from generate import tank  # noqa: E402


def _with_search(mission, **changes):
    return dataclasses.replace(mission, search=dataclasses.replace(mission.search, **changes))


def test_the_tank_plans_with_the_papers_loads_and_default_search(tmp_path) -> None:
    """A 1.5 m radius, 1 m high tank with 0.1 m walls (1.5 m^3) and loads of 0.06 m^3, with
    the paper mission's search as it is (max_cuts left to auto): the paper's heuristic keeps
    rewarding seed slivers, the fit-first fallback finishes."""
    mesh = tank(1.5, 1.0, 0.1, 32)
    path = tmp_path / "tank.stl"
    mesh.export(path)
    mission = load_mission(ROOT / "missions/paper_rectangle.toml")
    assert mission.search.max_cuts == 0  # the default: auto
    result = plan_mission(mission, mesh_path=path)
    volumes = [c.volume_m3 for c in result.plan.chunks]
    assert max(volumes) < 0.06
    assert min(volumes) >= mission.search.min_chunk_volume
    assert sum(volumes) == pytest.approx(mesh.volume, rel=1e-6)
    assert all(m.is_watertight for m in result.chunk_meshes.values())
    assert any("fit-first" in n for n in result.notes), result.notes
    assert len(result.plan.planes) <= planner.cut_limit(0, mesh.volume, 0.06)


def test_auto_cut_limit_follows_the_chunks_the_fleet_needs() -> None:
    assert planner.cut_limit(0, 0.38, 0.06) == 12        # the paper's rectangle: the minimum
    assert planner.cut_limit(0, 1.517, 0.06) == 26       # the tank: one per chunk needed
    assert planner.cut_limit(0, 100.0, 0.06) == 64       # never more than a chunk can track
    assert planner.cut_limit(5, 1.517, 0.06) == 5        # an explicit limit is kept


def test_a_dead_end_retries_fit_first_over_the_next_seeds(monkeypatch) -> None:
    """Seed 0's searches are made to dead-end (both rankings); the plan comes from seed 1's
    candidates, is a real plan of the mesh, and the notes say so."""
    real_run = BeamSearch.run
    calls: list[bool] = []

    def run(self, fit_first: bool = False):
        calls.append(fit_first)
        if len(calls) <= 2:
            raise PlanningError("no decomposition found (made to fail by the test)")
        return real_run(self, fit_first=fit_first)

    monkeypatch.setattr(BeamSearch, "run", run)
    mission = load_mission(ROOT / "missions/quick_demo.toml")
    result = plan_mission(mission, seed=0)
    assert calls == [False, True, True]
    assert any("planned over the candidates of seed 1" in n for n in result.notes), result.notes
    volumes = [c.volume_m3 for c in result.plan.chunks]
    assert sum(volumes) == pytest.approx(result.mesh.volume, rel=1e-6)
    assert max(volumes) < max(u.material_m3 for u in mission.fleet.uavs)


def test_a_dead_end_on_every_seed_says_so(monkeypatch) -> None:
    def run(self, fit_first: bool = False):
        raise PlanningError("no decomposition found (made to fail by the test)")

    monkeypatch.setattr(BeamSearch, "run", run)
    with pytest.raises(PlanningError, match=r"also ranked fit-first over the candidates of "
                                            r"seeds 0\.\.3"):
        plan_mission(load_mission(ROOT / "missions/quick_demo.toml"), seed=0)


def test_multi_start_is_stable_under_a_1_mm_shift(tmp_path) -> None:
    mission = _with_search(load_mission(ROOT / "missions/quick_demo.toml"), restarts=2)
    base = plan_mission(mission)
    shifted_mission = dataclasses.replace(
        mission, mesh=dataclasses.replace(mission.mesh, offset=(0.001, 0.0, 0.0)))
    shifted = plan_mission(shifted_mission)
    assert any("restarts" in n for n in base.notes)
    assert len(shifted.plan.planes) == len(base.plan.planes)
    assert sorted(c.volume_m3 for c in shifted.plan.chunks) == pytest.approx(
        sorted(c.volume_m3 for c in base.plan.chunks), rel=1e-5)
    assert [n for n in base.notes if "restarts" in n] == [
        n for n in shifted.notes if "restarts" in n]   # the same seed won
    # planes at the same height are ordered by offset, which the shift changes: compare sets
    np.testing.assert_allclose(sorted(p.normal for p in shifted.plan.planes),
                               sorted(p.normal for p in base.plan.planes), atol=1e-9)


def test_no_plan_says_what_to_change() -> None:
    mission = load_mission(ROOT / "missions/quick_demo.toml")
    fleet = dataclasses.replace(mission.fleet, uavs=[
        dataclasses.replace(u, material_m3=1e-4) for u in mission.fleet.uavs])
    mission = _with_search(dataclasses.replace(mission, fleet=fleet), max_cuts=3, normals=8)
    with pytest.raises(PlanningError) as err:
        plan_mission(mission)
    text = err.value.message
    assert "needs at least" in text and "chunks" in text
    assert "material_m3" in text and "max_cuts" in text


def test_a_large_mesh_is_scored_on_a_proxy_and_cut_exactly(tmp_path, monkeypatch) -> None:
    """The proxy path on a small mesh (the threshold lowered): the plan's chunks are cuts of
    the full mesh, so their volumes add up to it exactly, and they fit the loads."""
    from generate import ring

    from groundstation.planning import planner

    mesh = ring(0.5, 0.1, 0.2, 192)
    path = tmp_path / "fine_ring.stl"
    mesh.export(path)
    monkeypatch.setattr(planner, "PROXY_TRIANGLES", len(mesh.faces) // 2)
    mission = load_mission(ROOT / "missions/quick_demo.toml")
    result = plan_mission(mission, mesh_path=path)
    assert any("simplified copy" in n for n in result.notes), result.notes
    volumes = [c.volume_m3 for c in result.plan.chunks]
    assert sum(volumes) == pytest.approx(mesh.volume, rel=1e-6)
    assert max(volumes) < max(u.material_m3 for u in mission.fleet.uavs)
    triangles = sum(len(m.faces) for m in result.chunk_meshes.values())
    assert triangles > len(mesh.faces)  # the full mesh was cut, not the proxy


def test_a_proxy_plan_that_does_not_fit_is_redone_with_a_wider_margin(tmp_path,
                                                                     monkeypatch) -> None:
    """The first margin loosens the proxy's loads by half, so its plan cannot fit the real
    loads once cut exactly; the next margin's plan does, without a search of the full mesh."""
    from generate import ring

    mesh = ring(0.5, 0.1, 0.2, 192)
    path = tmp_path / "fine_ring.stl"
    mesh.export(path)
    monkeypatch.setattr(planner, "PROXY_TRIANGLES", len(mesh.faces) // 2)
    monkeypatch.setattr(planner, "PROXY_MARGINS", (-0.5, 0.02))
    mission = load_mission(ROOT / "missions/quick_demo.toml")
    result = plan_mission(mission, mesh_path=path)
    assert any("-50 % margin did not fit" in n and "2 % tighter" in n for n in result.notes), \
        result.notes
    assert not any("searched the full mesh" in n for n in result.notes)
    volumes = [c.volume_m3 for c in result.plan.chunks]
    assert sum(volumes) == pytest.approx(mesh.volume, rel=1e-6)
    assert max(volumes) < max(u.material_m3 for u in mission.fleet.uavs)


def test_loads_under_the_sliver_limit_are_refused_at_once() -> None:
    mission = load_mission(ROOT / "missions/quick_demo.toml")
    fleet = dataclasses.replace(mission.fleet, uavs=[
        dataclasses.replace(u, material_m3=1e-4) for u in mission.fleet.uavs])
    mission = _with_search(dataclasses.replace(mission, fleet=fleet), min_chunk_volume=2e-4)
    with pytest.raises(PlanningError, match="no chunk can both fit a UAV") as err:
        plan_mission(mission)
    assert "min_chunk_volume" in err.value.message and "material_m3" in err.value.message
