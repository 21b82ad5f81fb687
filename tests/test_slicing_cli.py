"""``groundstation slice``: every chunk of a plan to G-code, UAV path files, pictures, summary."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
from test_slicing_support import PAPER, box

from groundstation.cli import main
from groundstation.planning.plan_file import Plan, PlanChunk, write_plan
from groundstation.slicing.gcode_interpreter import read_gcode_file
from groundstation.slicing.timed_path import TimedPath


def _plan(tmp_path: Path) -> Path:
    plan_dir = tmp_path / "plan"
    (plan_dir / "chunks").mkdir(parents=True)
    meshes = [box((-1.0, -1.0, 0.0), (1.0, -0.9, 0.2)), box((-1.0, -1.0, 0.2), (1.0, -0.9, 0.3))]
    chunks = []
    for i, mesh in enumerate(meshes):
        path = plan_dir / "chunks" / f"chunk_{i:03d}.stl"
        mesh.export(path)
        lo, hi = mesh.bounds
        chunks.append(PlanChunk(i, path, float(mesh.volume), i == 0, 1, i,
                                (0,) if i else (), (tuple(lo), tuple(hi))))
    plan = Plan("paper_rectangle", (), tuple(chunks), (0, 1), {"parts": [{"chunk": 0},
                                                                         {"chunk": 1}]})
    write_plan(plan, plan_dir)
    return plan_dir


def test_slice_command_writes_every_chunk(tmp_path, capsys):
    plan_dir = _plan(tmp_path)
    out = tmp_path / "slices"
    assert main(["slice", str(PAPER), "--plan", str(plan_dir), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "total: 2 chunks" in printed
    rows = list(csv.DictReader((out / "slicing_summary.csv").open()))
    assert [r["chunk"] for r in rows] == ["0", "1"]
    assert [int(r["first_layer"]) for r in rows] == [0, 10]
    for r in rows:
        # One 0.1 m bead on a 0.1 m wall: the material is the chunk volume.
        assert abs(float(r["material_ratio"]) - 1.0) < 0.01
    for i in (0, 1):
        tp = read_gcode_file(out / f"chunk_{i:03d}.gcode")
        assert tp.warnings == []
        path = TimedPath.load(out / f"chunk_{i:03d}_path.npz")
        csv_path = TimedPath.load(out / f"chunk_{i:03d}_path.csv")
        np.testing.assert_allclose(csv_path.p, path.p, atol=1e-5)
        assert (out / f"chunk_{i:03d}_toolpath.png").stat().st_size > 10_000
    assert TimedPath.load(out / "chunk_001_path.npz").layers() == list(range(10, 15))


def test_slice_command_reports_bad_input(tmp_path, capsys):
    assert main(["slice", str(PAPER), "--plan", str(tmp_path / "nowhere")]) == 4
    assert "plan file not found" in capsys.readouterr().err
    plan_dir = _plan(tmp_path)
    code = main(["slice", str(PAPER), "--plan", str(plan_dir), "--out", str(tmp_path / "o"),
                 "--backend", "prusa", "--no-pictures"])
    if shutil.which("prusa-slicer") is None:
        assert code == 5
        assert "install Debian's package 'prusa-slicer'" in capsys.readouterr().err
    else:
        assert code == 0
