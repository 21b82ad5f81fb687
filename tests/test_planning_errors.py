"""Broken meshes, missions and plan files give the documented errors, never a traceback."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from groundstation.cli import main
from groundstation.errors import MeshError, PlanningError
from groundstation.planning import load_mesh, read_plan

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "missions/quick_demo.toml"


def box(extents=(0.5, 0.5, 0.5), lift=True) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=list(extents))
    if lift:
        mesh.apply_translation([0, 0, extents[2] / 2])
    return mesh


def save(mesh: trimesh.Trimesh, path: Path) -> Path:
    mesh.export(path)
    return path


def test_good_mesh_loads_in_metres(tmp_path) -> None:
    mesh = load_mesh(save(box(), tmp_path / "b.obj"))
    assert mesh.volume == pytest.approx(0.125)
    assert load_mesh(save(box(), tmp_path / "b.ply")).volume == pytest.approx(0.125)


def test_units_scale_the_mesh(tmp_path) -> None:
    path = save(box((500, 500, 500)), tmp_path / "mm.stl")
    assert load_mesh(path, "mm").volume == pytest.approx(0.125)
    cm = save(box((50, 50, 50)), tmp_path / "cm.stl")
    assert load_mesh(cm, "cm").volume == pytest.approx(0.125)


@pytest.mark.parametrize("make, message", [
    (lambda p: p, "mesh file not found"),
    (lambda p: (p.write_bytes(b"\x00garbage\xff" * 10), p)[1], "cannot read|no triangles"),
    (lambda p: (p.write_text(""), p)[1], "cannot read|no triangles"),
])
def test_unreadable_files(tmp_path, make, message) -> None:
    path = make(tmp_path / "m.stl")
    with pytest.raises(MeshError, match=message):
        load_mesh(path)


def test_unsupported_format(tmp_path) -> None:
    path = tmp_path / "m.step"
    path.write_text("ISO-10303-21;")
    with pytest.raises(MeshError, match="unsupported mesh format"):
        load_mesh(path)


def test_open_mesh(tmp_path) -> None:
    mesh = box()
    mesh.update_faces(np.arange(len(mesh.faces) - 2))  # drop one side of the box
    with pytest.raises(MeshError, match="not watertight"):
        load_mesh(save(mesh, tmp_path / "open.ply"))


def test_inside_out_mesh(tmp_path) -> None:
    mesh = box()
    flipped = trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)
    with pytest.raises(MeshError, match="inside out"):
        load_mesh(save(flipped, tmp_path / "inv.ply"))


def test_inconsistent_winding(tmp_path) -> None:
    mesh = box()
    faces = mesh.faces.copy()
    faces[0] = faces[0][::-1]
    with pytest.raises(MeshError, match="winding"):
        load_mesh(save(trimesh.Trimesh(mesh.vertices, faces, process=False), tmp_path / "w.ply"))


def test_flat_mesh(tmp_path) -> None:
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],
                           [[0, 1, 2], [1, 3, 2], [0, 2, 1], [1, 2, 3]], process=False)
    with pytest.raises(MeshError, match="degenerate|no volume|not watertight"):
        load_mesh(save(flat, tmp_path / "flat.ply"))


def test_millimetre_file_read_as_metres_gets_a_hint(tmp_path) -> None:
    with pytest.raises(MeshError, match="--units mm"):
        load_mesh(save(box((2000, 2000, 500)), tmp_path / "mm.stl"))


def test_tiny_mesh(tmp_path) -> None:
    with pytest.raises(MeshError, match="only .* m across"):
        load_mesh(save(box((0.002, 0.002, 0.002)), tmp_path / "tiny.stl"))


def test_mesh_below_the_floor(tmp_path) -> None:
    path = save(box(lift=False), tmp_path / "centred.stl")
    with pytest.raises(MeshError, match="below the floor"):
        load_mesh(path)
    assert load_mesh(path, on_floor=True).bounds[0][2] == pytest.approx(0.0)


def test_several_bodies_become_separate_chunks(tmp_path) -> None:
    two = trimesh.util.concatenate([box((0.2, 0.2, 0.2)),
                                    box((0.2, 0.2, 0.2)).apply_translation([1.0, 0, 0])])
    path = save(two, tmp_path / "two.stl")
    out = tmp_path / "o"
    assert main(["plan", str(DEMO), "--mesh", str(path), "--out", str(out), "--quiet"]) == 0
    plan = read_plan(out)
    assert len(plan.chunks) >= 2
    assert sum(c.volume_m3 for c in plan.chunks) == pytest.approx(0.016, rel=1e-6)


def test_cli_reports_a_broken_mesh_without_traceback(tmp_path, capsys) -> None:
    mesh = box()
    mesh.update_faces(np.arange(len(mesh.faces) - 1))
    path = save(mesh, tmp_path / "open.ply")
    code = main(["plan", str(DEMO), "--mesh", str(path), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == MeshError.exit_code == 3
    assert "not watertight" in err and "Traceback" not in err
    assert not (tmp_path / "o" / "plan.json").exists()


def test_cli_reports_a_broken_mission_with_key_paths(tmp_path, capsys) -> None:
    mission = tmp_path / "bad.toml"
    mission.write_text(DEMO.read_text().replace("material_m3 = 0.02", "material_m3 = -1", 1)
                       .replace("normals = 32", "normals = 0")
                       .replace('path = "meshes/small_ring.stl"',
                                f'path = "{ROOT / "missions/meshes/small_ring.stl"}"'))
    code = main(["plan", str(mission), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert "fleet.uavs[0].material_m3: must be > 0" in err
    assert "search.normals" in err
    assert "Traceback" not in err


def test_fleet_that_cannot_carry_any_decomposition(tmp_path, capsys) -> None:
    mission = tmp_path / "weak.toml"
    mission.write_text(DEMO.read_text().replace("material_m3 = 0.02", "material_m3 = 0.00001")
                       .replace('path = "meshes/small_ring.stl"',
                                f'path = "{ROOT / "missions/meshes/small_ring.stl"}"')
                       .replace("normals = 32", "normals = 4\nmax_cuts = 2"))
    code = main(["plan", str(mission), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert code == PlanningError.exit_code
    assert "every chunk fits a UAV" in err and "material load" in err


# -- plan.json ----------------------------------------------------------------------------------

def test_read_plan_missing_and_not_json(tmp_path) -> None:
    with pytest.raises(PlanningError, match="plan file not found"):
        read_plan(tmp_path)
    (tmp_path / "plan.json").write_text("{not json")
    with pytest.raises(PlanningError, match="not a readable JSON plan"):
        read_plan(tmp_path)


def test_read_plan_reports_every_problem_with_its_key(tmp_path) -> None:
    (tmp_path / "chunks").mkdir()
    (tmp_path / "chunks" / "a.stl").write_text("solid")
    doc = {
        "version": 1, "mission": "m", "settings_hash": "",
        "planes": [{"id": 0, "normal": [0, 0, 2], "origin": [0, 0]}],
        "chunks": [
            {"id": 0, "mesh": "chunks/a.stl", "volume_m3": 0.1, "seed": True,
             "positive_faces": 1, "order": 0, "depends_on": [7],
             "bounds": [[0, 0, 0], [1, 1, 1]]},
            {"id": 1, "mesh": "chunks/missing.stl", "volume_m3": -1, "seed": "yes",
             "positive_faces": 0, "order": 1, "depends_on": [0], "bounds": [[0, 0, 0]]},
        ],
        "order": [0, 1],
        "tree": {"plane": 0, "left": {"chunk": 0}, "right": {"chunk": 5}},
    }
    (tmp_path / "plan.json").write_text(json.dumps(doc))
    with pytest.raises(PlanningError) as info:
        read_plan(tmp_path)
    text = info.value.message
    for expected in ("planes[0].normal: must be a unit vector", "planes[0].origin",
                     "chunks[0].depends_on: unknown chunk id 7", "chunks[1].mesh: chunk mesh "
                     "not found", "chunks[1].volume_m3: must be > 0", "chunks[1].seed",
                     "chunks[1].bounds", "tree.right.chunk: unknown chunk id 5"):
        assert expected in text


def test_read_plan_rejects_other_versions(tmp_path) -> None:
    (tmp_path / "plan.json").write_text(json.dumps({"version": 99}))
    with pytest.raises(PlanningError, match="version 99 is not supported"):
        read_plan(tmp_path / "plan.json")
