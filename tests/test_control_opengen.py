"""opengen generates OpEn's Rust project for the same problem; the Rust backend fails clearly."""

from __future__ import annotations

import dataclasses

import pytest

from groundstation.control import NmpcController, SolverUnavailableError
from groundstation.control.open_rust import OPTIMIZER_NAME, build_open_solver
from groundstation.mission.schema import NmpcSettings


def test_opengen_generates_the_rust_project(tmp_path):
    folder = build_open_solver(NmpcSettings(), tmp_path, generate_only=True)
    assert (folder / "Cargo.toml").is_file()
    lib = (folder / "src" / "lib.rs").read_text()
    assert "NUM_DECISION_VARIABLES: usize = 120" in lib
    assert "N1: usize = 80" in lib
    cost_c = folder / f"icasadi_{OPTIMIZER_NAME}" / "extern" / "auto_casadi_cost.c"
    assert cost_c.stat().st_size > 1000


def test_open_rust_backend_without_a_built_solver_says_why(tmp_path):
    settings = dataclasses.replace(NmpcSettings(), backend="open-rust",
                                   open_rust_dir=str(tmp_path))
    with pytest.raises(SolverUnavailableError, match="not built"):
        NmpcController(settings)
