"""The bad-input corpus through the real CLI in subprocesses: every broken mesh, mission and
G-code file gives its own clear message and exit code on stderr, never a traceback."""

from __future__ import annotations

import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import trimesh

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "missions/quick_demo.toml"
RING = ROOT / "missions/meshes/small_ring.stl"
GROUNDSTATION = str(Path(sys.executable).parent / "groundstation")
MESH, MISSION, PLANNING, GCODE = 3, 2, 4, 6  # the exit codes of groundstation.errors
# the fixture starts 33 CLI processes; on the shared 2 cores at load 40 each takes 10-20 s
pytestmark = pytest.mark.timeout(900)


def _box(extents=(0.5, 0.5, 0.5)) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=list(extents))
    mesh.apply_translation([0, 0, extents[2] / 2])
    return mesh


def _meshes(d: Path) -> dict[str, Path]:
    out = {}

    def save(name: str, mesh: trimesh.Trimesh, suffix: str = ".stl") -> None:
        out[name] = d / f"{name}{suffix}"
        mesh.export(out[name])

    m = _box()
    m.faces = m.faces[:-1]
    save("open", m)
    m = _box()
    m.invert()
    save("inverted", m)
    m = _box()
    m.vertices[:, 2] = 0.0
    save("flat", m)
    save("degenerate", trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [2, 0, 0]],
                                       faces=[[0, 1, 2]], process=False))
    save("huge", _box((150.0, 150.0, 150.0)))
    save("millimetres", _box((500.0, 500.0, 500.0)))
    save("tiny", _box((0.002, 0.002, 0.002)))
    m = _box()
    m.apply_translation([0, 0, -1.0])
    save("below_floor", m)
    m = _box()
    faces = np.asarray(m.faces).copy()
    faces[0] = faces[0][::-1]
    save("mixed_winding", trimesh.Trimesh(vertices=m.vertices, faces=faces, process=False))
    for name, value in (("nan_vertex", np.nan), ("inf_vertex", np.inf)):
        m = _box()
        vertices = np.asarray(m.vertices).copy()
        vertices[3, 1] = value
        save(name, trimesh.Trimesh(vertices=vertices, faces=m.faces, process=False))
    out["empty"] = d / "empty.stl"
    out["empty"].write_bytes(b"")
    out["garbage"] = d / "garbage.stl"
    out["garbage"].write_bytes(b"\x00\xffnot a mesh" * 50)
    out["wrong_format"] = d / "part.step"
    out["wrong_format"].write_text("ISO-10303-21;\n")
    out["missing"] = d / "nowhere.stl"
    return out


def _mission(d: Path, name: str, edit) -> Path:
    text = DEMO.read_text().replace('path = "meshes/small_ring.stl"', f'path = "{RING}"')
    path = d / f"{name}.toml"
    path.write_text(edit(text))
    return path


def _missions(d: Path) -> dict[str, Path]:
    return {
        "unknown_key": _mission(d, "unknown_key", lambda t: t.replace(
            "normals = 32", "normals = 32\nnormal = 4")),
        "wrong_type": _mission(d, "wrong_type", lambda t: t.replace(
            "speed = 5.0", 'speed = "fast"')),
        "out_of_range": _mission(d, "out_of_range", lambda t: t.replace(
            "layer_height = 0.05", "layer_height = -0.05")),
        "missing_mesh": _mission(d, "missing_mesh", lambda t: t.replace(
            str(RING), "/nonexistent/part.stl")),
        "not_toml": _mission(d, "not_toml", lambda t: t.replace("[mesh]", "[mesh")),
        "empty": _mission(d, "empty", lambda t: ""),
        "duplicate_uav": _mission(d, "duplicate_uav", lambda t: t.replace(
            'name = "uav2"', 'name = "uav1"')),
        "impossible_fleet": _mission(d, "impossible_fleet", lambda t: t.replace(
            "material_m3 = 0.02", "material_m3 = 0.00001").replace(
            "normals = 32", "normals = 4\nmax_cuts = 2")),
    }


def _gcode(d: Path) -> dict[str, Path]:
    files = {
        "bad_word": "G21\nG90\nG1 X10 Y\n",
        "arc_without_centre": "G21\nG90\nG1 X1 Y1 E1\nG2 X10 Y10\n",
        "letters_for_numbers": "G21\nM82\nG1 Xabc E1\n",
        "not_text": "\xff\xfe\x00",
    }
    out = {}
    for name, text in files.items():
        out[name] = d / f"{name}.gcode"
        out[name].write_text(text, encoding="latin-1")
    out["missing"] = d / "absent.gcode"
    return out


# case: (command line builder, exit code, a pattern the message must contain)
MESH_CASES = {
    "open": (MESH, r"not watertight \(\d+ open"),
    "inverted": (MESH, r"inside out"),
    "flat": (MESH, r"encloses no volume"),
    "degenerate": (MESH, r"degenerate \(fewer than 4"),
    "huge": (MESH, r"150 m across, larger than 100 m"),
    "millimetres": (MESH, r"500 m across.*--units mm"),
    "tiny": (MESH, r"only 0\.002 m across"),
    "below_floor": (MESH, r"below the floor"),
    "mixed_winding": (MESH, r"winding|not watertight"),
    "empty": (MESH, r"holds no triangles|cannot read"),
    "nan_vertex": (MESH, r"\d+ vertices have NaN or infinite coordinates \(\d+ of them used"),
    "inf_vertex": (MESH, r"vertices have NaN or infinite coordinates.*re-export or repair"),
    "garbage": (MESH, r"cannot read the mesh \(neither a binary nor a text mesh"),
    "wrong_format": (MESH, r"unsupported mesh format '\.step'"),
    "missing": (MESH, r"mesh file not found"),
}
MISSION_CASES = {
    "unknown_key": ("check", MISSION, r"search\.normal: unknown key \(known keys: .*normals"),
    "wrong_type": ("check", MISSION, r"sitl\.speed: must be a number, got 'fast'"),
    "out_of_range": ("check", MISSION, r"slicer\.layer_height: must be > 0, got -0\.05"),
    "missing_mesh": ("check", MISSION, r"mesh\.path: file not found: /nonexistent/part\.stl"),
    "not_toml": ("check", MISSION, r"not valid TOML: .*line \d+"),
    "empty": ("check", MISSION, r"name: is required[\s\S]*fleet: is required"),
    "duplicate_uav": ("check", MISSION, r"fleet\.uavs\[1\]\.name: 'uav1' is used twice"),
    "missing_file": ("check", MISSION, r"file not found: .*no_such_mission\.toml"),
    "impossible_fleet": ("plan", PLANNING,
                         r"every chunk fits a UAV.*largest material load is 1e-05 m\^3"),
}
GCODE_CASES = {
    "bad_word": (GCODE, r"bad_word\.gcode:3: cannot read 'Y'"),
    "arc_without_centre": (GCODE, r"arc_without_centre\.gcode:4: arc needs I/J/K"),
    "letters_for_numbers": (GCODE, r"letters_for_numbers\.gcode:3: cannot read 'Xabc"),
    "not_text": (GCODE, r"not_text\.gcode:1:"),
    "missing": (GCODE, r"absent\.gcode: cannot read G-code file"),
}


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict[str, subprocess.CompletedProcess]:
    """Every case run once, a few at a time (each CLI start costs a second of imports)."""
    d = tmp_path_factory.mktemp("corpus")
    out = d / "out"
    meshes, missions, gcode = _meshes(d), _missions(d), _gcode(d)
    commands = {}
    for name in MESH_CASES:
        commands[f"mesh:{name}"] = ["plan", str(DEMO), "--mesh", str(meshes[name]),
                                    "--out", str(out), "--quiet", "--no-schedule"]
    for name, (verb, _code, _pattern) in MISSION_CASES.items():
        path = missions.get(name, d / "no_such_mission.toml")
        extra = ["--out", str(out), "--quiet", "--no-schedule"] if verb == "plan" else []
        commands[f"mission:{name}"] = [verb, str(path), *extra]
    for name in GCODE_CASES:
        commands[f"gcode:{name}"] = ["gcode", str(gcode[name])]

    def run(args):
        return subprocess.run([GROUNDSTATION, *args], capture_output=True, text=True,
                              timeout=300, cwd=d)

    with ThreadPoolExecutor(max_workers=3) as pool:
        done = dict(zip(commands, pool.map(run, commands.values())))
    return done


def _assert_clear(result: subprocess.CompletedProcess, code: int, pattern: str) -> None:
    err = result.stderr
    assert "Traceback" not in err and "Warning" not in err, err
    assert result.returncode == code, (result.returncode, err)
    assert err.startswith("error: "), err
    assert re.search(pattern, err), err
    assert result.stdout == "", result.stdout  # nothing that looks like a result


@pytest.mark.parametrize("name", MESH_CASES)
def test_broken_meshes_through_plan(results, name):
    _assert_clear(results[f"mesh:{name}"], *MESH_CASES[name])


@pytest.mark.parametrize("name", MISSION_CASES)
def test_broken_missions_through_check_and_plan(results, name):
    _verb, code, pattern = MISSION_CASES[name]
    _assert_clear(results[f"mission:{name}"], code, pattern)


@pytest.mark.parametrize("name", GCODE_CASES)
def test_malformed_gcode_gives_line_numbered_errors(results, name):
    _assert_clear(results[f"gcode:{name}"], *GCODE_CASES[name])


def test_every_case_has_its_own_message(results):
    first_lines = [r.stderr.splitlines()[-1] for r in results.values()]
    assert len(set(first_lines)) == len(first_lines)
