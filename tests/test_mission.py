"""Mission files: defaults, conversions, and every error reported with its key path."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.errors import MissionError
from groundstation.mission import load_mission, parse_mission
from groundstation.mission.docs import render

ROOT = Path(__file__).resolve().parents[1]

MINIMAL = """
name = "m"
[mesh]
path = "{mesh}"
[fleet]
[[fleet.uavs]]
name = "a"
material_m3 = 0.02
base = [0, 0, 0]
"""


def minimal(tmp_path: Path, extra: str = "") -> str:
    mesh = ROOT / "missions/meshes/small_ring.stl"
    return MINIMAL.format(mesh=mesh) + extra


def test_bundled_missions_load(paper_mission_path: Path, demo_mission_path: Path) -> None:
    paper = load_mission(paper_mission_path)
    assert paper.name == "paper_rectangle"
    assert math.isclose(paper.phi_max, math.radians(45.0))
    assert paper.search.g_disp == 200 and paper.search.g_part == 10 and paper.search.g_faces == 20
    assert paper.extruder.length == 0.5
    assert paper.nmpc.q_x == [15, 15, 25, 4, 4, 4, 8, 8]
    assert paper.mesh.path.is_file()
    assert load_mission(demo_mission_path).fleet.uavs[0].name == "uav1"


def test_defaults_are_the_papers(tmp_path: Path) -> None:
    m = parse_mission(minimal(tmp_path), base_dir=tmp_path)
    assert m.nmpc.dt == 0.05 and m.nmpc.horizon == 40
    assert m.nmpc.u_min == [3.0, -0.2, -0.2] and m.nmpc.u_max == [15.5, 0.2, 0.2]
    assert m.nmpc.rate_max == 0.04
    assert (m.nmpc.tau_roll, m.nmpc.tau_pitch) == (0.4, 0.47)
    assert m.search.normals == 64 and m.search.plane_spacing == 0.05
    assert m.search.w_inner == 4 and m.search.w_outer == 4


def test_degrees_become_radians_in_one_place(tmp_path: Path) -> None:
    m = parse_mission(minimal(tmp_path, "[search]\nphi_conn_max_deg = 30\n"), base_dir=tmp_path)
    assert math.isclose(m.search.phi_conn_max, math.radians(30))


def test_phi_max_is_max_of_connectivity_and_extruder_limit(tmp_path: Path) -> None:
    text = minimal(tmp_path, "[search]\nphi_conn_max_deg = 20\n"
                   "[extruder]\nbbox_height = 0.5\nbbox_length = 1.0\n")
    m = parse_mission(text, base_dir=tmp_path)
    assert math.isclose(m.phi_extr_max, math.atan(0.5))
    assert math.isclose(m.phi_max, max(math.radians(20), math.atan(0.5)))


def test_every_error_is_reported_with_its_key_path(tmp_path: Path) -> None:
    text = """
name = 3
[mesh]
path = "missing.stl"
unitz = "m"
[fleet]
[[fleet.uavs]]
name = "a"
material_m3 = -1
base = [0, 0]
[[fleet.uavs]]
name = "a"
material_m3 = "lots"
base = [0, 0, 0]
[search]
phi_conn_max_deg = 120
normals = 1.5
[slicer]
backend = "simplify3d"
[nmpc]
u_min = [20, 0, 0]
"""
    with pytest.raises(MissionError) as err:
        parse_mission(text, base_dir=tmp_path)
    problems = err.value.problems
    expected = [
        "name: must be a string",
        "mesh.unitz: unknown key",
        "mesh.path: file not found",
        "fleet.uavs[0].material_m3: must be > 0, got -1.0",
        "fleet.uavs[0].base: must have 3 elements, got 2",
        "fleet.uavs[1].material_m3: must be a number",
        "search.phi_conn_max_deg: must be <= 90.0, got 120.0",
        "search.normals: must be an integer",
        "slicer.backend: must be one of",
        "nmpc.u_min[0]: must be < u_max[0]",
    ]
    for want in expected:
        assert any(p.startswith(want) for p in problems), (want, problems)
    assert len(problems) == len(expected), problems


def test_duplicate_names_and_empty_fleet(tmp_path: Path) -> None:
    dup = minimal(tmp_path) + '[[fleet.uavs]]\nname = "a"\nmaterial_m3 = 1\nbase = [1, 1, 0]\n'
    with pytest.raises(MissionError, match=r"fleet.uavs\[1\].name: 'a' is used twice"):
        parse_mission(dup, base_dir=tmp_path)
    empty = f'name = "m"\n[mesh]\npath = "{ROOT / "missions/meshes/small_ring.stl"}"\n[fleet]\n'
    with pytest.raises(MissionError, match="at least one UAV"):
        parse_mission(empty, base_dir=tmp_path)


def test_missing_required_keys(tmp_path: Path) -> None:
    with pytest.raises(MissionError) as err:
        parse_mission("[fleet]\n", base_dir=tmp_path)
    assert "name: is required" in err.value.problems
    assert "mesh: is required" in err.value.problems


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="not valid TOML"):
        parse_mission("name = = 3", base_dir=tmp_path)
    with pytest.raises(MissionError, match="file not found"):
        load_mission(tmp_path / "nope.toml")


def test_cli_reports_errors_without_traceback(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(minimal(tmp_path, "[run]\nallocation = 'chaotic'\n"))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "run.allocation: must be one of" in err
    assert "Traceback" not in err


def test_mission_format_doc_is_up_to_date() -> None:
    assert (ROOT / "docs/mission-format.md").read_text() == render()


def test_control_rate_must_match_the_nmpc_step(tmp_path: Path, capsys) -> None:
    """At another rate each NMPC input is held longer than its model assumes (and its per-step
    rate limit becomes another slew rate): refused at validation, with both keys named."""
    bad = tmp_path / "bad.toml"
    bad.write_text(minimal(tmp_path, "[nmpc]\ndt = 0.05\n[run]\ncontrol_rate = 5.0\n"))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "run.control_rate: 5 Hz does not match nmpc.dt = 0.05 s" in err
    assert "Traceback" not in err
    ok = tmp_path / "ok.toml"
    ok.write_text(minimal(tmp_path, "[nmpc]\ndt = 0.1\n[run]\ncontrol_rate = 10.0\n"))
    assert load_mission(ok).run.control_rate == 10.0
