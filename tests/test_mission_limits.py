"""Mission values that pass the type check but make nonsense paths are refused, clearly.

``print_speed = 1000`` and ``travel_speed = 3000`` used to pass ``check`` and gave 430 m paths
spanning -35 to 51 m for a ring of one metre.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "missions" / "quick_demo.toml"


def _mission(tmp_path: Path, slicer: str) -> Path:
    text = DEMO.read_text().replace("meshes/small_ring.stl",
                                    str(DEMO.parent / "meshes" / "small_ring.stl"))
    keys = {line.split("=")[0].strip() for line in slicer.splitlines()}
    text = "\n".join(line for line in text.splitlines()
                     if line.split("=")[0].strip() not in keys) + "\n"
    path = tmp_path / "mission.toml"
    path.write_text(text.replace("[slicer]\n", "[slicer]\n" + slicer))
    return path


@pytest.mark.parametrize("key, value", [("print_speed", 1000), ("travel_speed", 3000),
                                        ("max_acceleration", 50), ("layer_height", 1.0),
                                        ("bead_width", 2.0), ("safe_height", 100)])
def test_speeds_accelerations_and_sizes_out_of_limits_are_clear_errors(
        tmp_path: Path, capsys, key: str, value: float) -> None:
    code = main(["check", str(_mission(tmp_path, f"{key} = {value}\n"))])
    err = capsys.readouterr()
    assert code == 2
    text = err.out + err.err
    assert f"slicer.{key}" in text and "Traceback" not in text


def test_values_within_the_limits_pass(tmp_path: Path, capsys) -> None:
    path = _mission(tmp_path, "print_speed = 0.5\ntravel_speed = 2.0\nmax_acceleration = 2.0\n")
    assert main(["check", str(path)]) == 0
