"""The planner end to end on the paper mission, its outputs, the BSP order and the sampling."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from groundstation.cli import main
from groundstation.mission import load_mission
from groundstation.planning import (
    load_cached_plan,
    plan_mission,
    plan_settings_hash,
    read_plan,
    write_plan_outputs,
)
from groundstation.planning.bsp import OrderedPlane, build_bsp, in_order_chunks
from groundstation.planning.dependencies import respecting_order, violations
from groundstation.planning.sampling import plane_families, sample_normals

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "missions/paper_rectangle.toml"


@pytest.fixture(scope="module")
def paper():
    mission = load_mission(PAPER)
    return mission, plan_mission(mission)


@pytest.fixture(scope="module")
def written(paper, tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    return out, write_plan_outputs(paper[1], out)


def test_chunk_volumes_sum_to_the_mesh_volume(paper) -> None:
    _, result = paper
    total = sum(c.volume_m3 for c in result.plan.chunks)
    assert abs(total - result.mesh.volume) / result.mesh.volume < 1e-6
    meshes = sum(m.volume for m in result.chunk_meshes.values())
    assert abs(meshes - result.mesh.volume) / result.mesh.volume < 1e-6


def test_every_chunk_is_watertight_and_fits_a_uav(paper) -> None:
    mission, result = paper
    largest_load = max(u.material_m3 for u in mission.fleet.uavs)
    for chunk in result.plan.chunks:
        mesh = result.chunk_meshes[chunk.id]
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume == pytest.approx(chunk.volume_m3, rel=1e-9)
        assert chunk.volume_m3 < largest_load
        assert chunk.volume_m3 >= mission.search.min_chunk_volume


def test_every_plane_respects_phi_max(paper) -> None:
    mission, result = paper
    for plane in result.plan.planes:
        n = np.asarray(plane.normal)
        assert np.linalg.norm(n) == pytest.approx(1.0)
        assert math.acos(n[2]) <= mission.phi_max + 1e-12


def test_print_order_respects_the_dependency_graph(paper) -> None:
    _, result = paper
    plan = result.plan
    deps = {c.id: c.depends_on for c in plan.chunks}
    assert violations(plan.order, deps) == []
    assert sorted(plan.order) == [c.id for c in plan.chunks]
    assert any(deps.values()), "a stacked decomposition must have chunks resting on others"
    for chunk in plan.chunks:
        assert plan.order[chunk.order] == chunk.id
        for support in chunk.depends_on:
            below = plan.chunk(support)
            # a support lies lower: its centre is below the chunk's
            assert below.bounds[0][2] < chunk.bounds[1][2]
    # chunks with nothing below them stand on the floor
    for chunk in plan.chunks:
        if not chunk.depends_on:
            assert chunk.bounds[0][2] == pytest.approx(0.0, abs=1e-9)


def test_paper_mission_is_comparable_to_the_paper(paper) -> None:
    _, result = paper
    plan = result.plan
    # paper: 5 planes, 18 chunks
    assert 4 <= len(plan.planes) <= 7
    assert 12 <= len(plan.chunks) <= 26
    assert sum(c.seed for c in plan.chunks) >= 2


def test_seed_flags_follow_the_cut_faces(paper) -> None:
    _, result = paper
    for chunk in result.plan.chunks:
        if chunk.seed:
            assert not chunk.depends_on  # a seed has no cut face below it
            assert chunk.positive_faces >= 1


def test_tree_in_order_is_the_chunk_numbering(paper) -> None:
    _, result = paper
    assert in_order_chunks(result.plan.tree) == list(range(len(result.plan.chunks)))
    planes_in_tree: set[int] = set()

    def walk(node):
        if "plane" in node:
            planes_in_tree.add(node["plane"])
            walk(node["left"])
            walk(node["right"])
        elif "parts" in node:
            for p in node["parts"]:
                walk(p)

    walk(result.plan.tree)
    assert planes_in_tree == {p.id for p in result.plan.planes}
    zs = [p.origin[2] for p in result.plan.planes]
    assert zs == sorted(zs)  # plane ids follow the paper's reordering by origin z


def test_search_is_deterministic_for_a_seed(paper) -> None:
    mission, result = paper
    again = plan_mission(mission)
    assert again.plan.planes == result.plan.planes
    assert [c.volume_m3 for c in again.plan.chunks] == [c.volume_m3 for c in result.plan.chunks]
    other = plan_mission(mission, seed=mission.search.seed + 1)
    assert other.plan.planes != result.plan.planes


def test_written_plan_round_trips(written, paper) -> None:
    out, plan = written
    _, result = paper
    assert plan.order == result.plan.order
    assert plan.tree == result.plan.tree
    assert plan.settings_hash == result.plan.settings_hash
    for name in ("plan.json", "chunks.png", "bsp_tree.png"):
        assert (out / name).stat().st_size > 1000
    doc = json.loads((out / "plan.json").read_text())
    assert doc["version"] == 1 and doc["mission"] == "paper_rectangle"
    assert {"id", "normal", "origin"} <= doc["planes"][0].keys()
    assert {"id", "mesh", "volume_m3", "seed", "positive_faces", "order", "depends_on",
            "bounds"} <= doc["chunks"][0].keys()
    for chunk in plan.chunks:
        assert chunk.mesh_path.is_absolute() and chunk.mesh_path.parent == out / "chunks"
        stl = trimesh.load(chunk.mesh_path, force="mesh")
        assert stl.is_watertight
        assert stl.volume == pytest.approx(chunk.volume_m3, rel=1e-4)  # STL stores float32


def test_cached_plan_is_reused_only_for_the_same_settings(written, paper) -> None:
    out, _ = written
    mission, _ = paper
    same = plan_settings_hash(mission)
    assert load_cached_plan(out, same) is not None
    changed = dataclasses.replace(mission, search=dataclasses.replace(mission.search,
                                                                      g_disp=100.0))
    assert load_cached_plan(out, plan_settings_hash(changed)) is None
    assert load_cached_plan(out, plan_settings_hash(mission, seed=99)) is None


def test_plan_command_with_another_mesh(tmp_path, capsys) -> None:
    box = trimesh.creation.box(extents=[0.4, 0.4, 0.4])
    box.apply_translation([0, 0, 0.2])
    mesh = tmp_path / "box.stl"
    box.export(mesh)
    out = tmp_path / "out"
    code = main(["plan", str(ROOT / "missions/quick_demo.toml"), "--mesh", str(mesh),
                 "--out", str(out), "--seed", "4", "--quiet"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "chunks" in printed and "P_ord" in printed
    plan = read_plan(out)
    load = max(u.material_m3 for u in load_mission(ROOT / "missions/quick_demo.toml").fleet.uavs)
    assert sum(c.volume_m3 for c in plan.chunks) == pytest.approx(0.064, rel=1e-6)
    assert all(c.volume_m3 < load for c in plan.chunks)


def test_plan_command_in_millimetres(tmp_path, capsys) -> None:
    box = trimesh.creation.box(extents=[300.0, 300.0, 300.0])
    box.apply_translation([0, 0, 150.0])
    mesh = tmp_path / "box_mm.stl"
    box.export(mesh)
    args = ["plan", str(ROOT / "missions/quick_demo.toml"), "--mesh", str(mesh), "--out",
            str(tmp_path / "o"), "--quiet"]
    assert main(args) == 3
    assert "--units mm" in capsys.readouterr().err
    assert main(args + ["--units", "mm"]) == 0
    plan = read_plan(tmp_path / "o")
    assert sum(c.volume_m3 for c in plan.chunks) == pytest.approx(0.027, rel=1e-6)


# -- order and tree, on hand-made cases ------------------------------------------------------------

def test_respecting_order_repairs_a_broken_order() -> None:
    deps = {0: (), 1: (0,), 2: (0,), 3: (1, 2)}
    assert violations([0, 1, 2, 3], deps) == []
    assert respecting_order([0, 1, 2, 3], deps) == [0, 1, 2, 3]
    broken = [3, 0, 2, 1]
    assert set(violations(broken, deps)) == {(3, 1), (3, 2)}
    assert respecting_order(broken, deps) == [0, 2, 1, 3]
    with pytest.raises(ValueError, match="cycle"):
        respecting_order([0, 1], {0: (1,), 1: (0,)})


def test_bsp_puts_negative_children_left_and_orders_planes_by_z() -> None:
    up = np.array([0.0, 0.0, 1.0])
    low = OrderedPlane(up, 0.2, np.array([0, 0, 0.2]))
    high = OrderedPlane(up, 0.6, np.array([0, 0, 0.6]))
    centroids = [np.array([0, 0, 0.9]), np.array([0, 0, 0.1]), np.array([0, 0, 0.4])]
    tree = build_bsp(centroids, [high, low], [1, 0])
    assert tree["plane"] == 1  # the lower plane is the root whatever the input order
    assert in_order_chunks(tree) == [1, 2, 0]
    two_bodies = build_bsp([np.array([0, 0, 0.3]), np.array([0, 0, 0.1])], [], [])
    assert two_bodies == {"parts": [{"chunk": 1}, {"chunk": 0}]}


def test_normals_are_uniform_on_the_cap_and_seeded() -> None:
    phi_max = math.radians(45)
    n = sample_normals(4000, phi_max, seed=7)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.all(np.arccos(n[:, 2]) <= phi_max + 1e-12)
    # uniform in area: cos(phi) is uniform on [cos(phi_max), 1]
    assert np.mean(n[:, 2]) == pytest.approx((1 + math.cos(phi_max)) / 2, abs=0.01)
    theta = np.arctan2(n[:, 1], n[:, 0])
    assert np.histogram(theta, bins=4)[0].min() > 850
    assert np.array_equal(sample_normals(8, phi_max, 3), sample_normals(8, phi_max, 3))
    assert not np.array_equal(sample_normals(8, phi_max, 3), sample_normals(8, phi_max, 4))


def test_plane_families_are_spaced_and_inside_the_mesh() -> None:
    vertices = trimesh.creation.box(extents=[1, 1, 0.5]).vertices + [0, 0, 0.25]
    planes = plane_families(vertices, np.array([[0.0, 0.0, 1.0]]), 0.05)
    assert np.allclose(np.diff(planes.offsets), 0.05)
    assert planes.offsets.min() > 0 and planes.offsets.max() < 0.5
    assert len(planes) == 9
    assert np.allclose(planes.origins[:, :2], 0.0) and np.allclose(planes.origins[:, 2],
                                                                   planes.offsets)
