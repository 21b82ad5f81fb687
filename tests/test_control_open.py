"""OpEn's Rust solver: built once by opengen + cargo, solves like the embedded solver and IPOPT.

The tests that solve need the built solver; ``make setup`` builds it (CI does), and where cargo
is on PATH but the cache is empty ``ensure_built`` builds it here (minutes, once). Only where
cargo is missing are they skipped, and that path has tests of its own.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.control import ExitStatus, NmpcController, NmpcProblem, SolverUnavailableError
from groundstation.control.embedded import EmbeddedPanocSolver
from groundstation.control.ipopt_reference import IpoptReferenceSolver
from groundstation.control.kernels import rate_violation
from groundstation.control.open_build import (
    NO_CARGO,
    OPTIMIZER_NAME,
    cargo_available,
    ensure_built,
    generate_project,
    problem_key,
)
from groundstation.control.reference import SquareWaypoints
from groundstation.control.simulation import simulate_closed_loop
from groundstation.mission.schema import NmpcSettings

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = NmpcSettings()
# cold solves from hover need more than a flight's warm-started budget; tolerances stay default
COLD = dataclasses.replace(SETTINGS, time_budget=1.0)
PROBLEM = NmpcProblem.from_settings(SETTINGS)
N = PROBLEM.horizon

needs_cargo = pytest.mark.skipif(not cargo_available(),
                                 reason="cargo is not installed: OpEn's solver cannot be built")


def path_without_cargo() -> str:
    """PATH with every folder that holds a cargo executable left out."""
    keep = [d for d in os.environ.get("PATH", "").split(os.pathsep)
            if d and not (Path(d) / "cargo").exists()]
    return os.pathsep.join(keep)


@pytest.fixture(scope="module")
def open_solver():
    from groundstation.control.open_rust import OpenRustSolver

    solver = OpenRustSolver(COLD, log=print)
    solver.warm_up()
    return solver


def random_case(rng: np.random.Generator):
    x0 = np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3),
                         rng.uniform(-0.1, 0.1, 2)])
    u_prev = np.array([rng.uniform(8.5, 11), *rng.uniform(-0.15, 0.15, 2)])
    x_ref = np.zeros((N, 8))
    x_ref[:, :3] = rng.uniform(-2, 2, 3)
    return x0, u_prev, x_ref, PROBLEM.hover_input


def assert_feasible(u: np.ndarray, u_prev: np.ndarray) -> None:
    v = u.reshape(N, 3)
    assert np.all(v >= PROBLEM.u_min - 1e-12) and np.all(v <= PROBLEM.u_max + 1e-12)
    assert rate_violation(u.reshape(-1), u_prev, PROBLEM.rate_max) <= 1e-12


def test_generated_project_takes_the_budget_per_call_and_uses_crates_io_only(tmp_path):
    project = generate_project(SETTINGS, tmp_path)
    lib = (project / "src" / "lib.rs").read_text()
    assert "NUM_DECISION_VARIABLES: usize = 120" in lib
    assert "NUM_PARAMETERS: usize = 337" in lib  # x0, u_prev, 40 x_ref, u_ref, disturbance
    assert "MAX_DURATION_MICROS.load(" in lib
    bindings = project / f"python_bindings_{OPTIMIZER_NAME}"
    assert "max_duration_micros: Option<u64>" in (bindings / "src" / "lib.rs").read_text()
    for manifest in (project / "Cargo.toml", bindings / "Cargo.toml"):
        text = manifest.read_text()
        lines = [ln for ln in text.splitlines() if not ln.lstrip().startswith("#")]
        assert not any("git" in ln for ln in lines)  # no git dependency in any manifest
        assert 'optimization_engine = "0.12.0"' in text


def test_the_key_covers_the_problem_but_not_the_budget():
    key = problem_key(SETTINGS)
    assert problem_key(dataclasses.replace(SETTINGS, time_budget=0.005)) == key
    assert problem_key(dataclasses.replace(SETTINGS, rate_max=0.05)) != key
    assert problem_key(dataclasses.replace(SETTINGS, horizon=30)) != key
    assert problem_key(dataclasses.replace(SETTINGS, tolerance=1e-6)) != key


def test_without_cargo_setup_says_so_in_one_line_and_the_backend_refuses(tmp_path, monkeypatch):
    env = dict(os.environ, PATH=path_without_cargo(), CARGO_HOME=str(tmp_path / "no-cargo"))
    proc = subprocess.run([sys.executable, "-m", "groundstation.control.open_build",
                           str(ROOT / "missions" / "quick_demo.toml"), "--cache", str(tmp_path)],
                          env=env, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == NO_CARGO
    monkeypatch.setenv("PATH", env["PATH"])
    monkeypatch.setenv("CARGO_HOME", env["CARGO_HOME"])
    empty = dataclasses.replace(SETTINGS, backend="open", open_rust_dir=str(tmp_path))
    with pytest.raises(SolverUnavailableError, match="cargo is not on PATH nor in"):
        NmpcController(empty)
    # the embedded solver still flies, on the same PATH
    controller = NmpcController(dataclasses.replace(SETTINGS, backend="embedded"))
    controller.warm_up()
    outs = []

    def step(t, x, ref):
        outs.append(controller.step(t, x, ref))
        return outs[-1].u

    reference = SquareWaypoints(side=1.0, height=1.0, hover_time=0.0, leg_time=2.0)
    result = simulate_closed_loop(step, controller.problem, reference,
                                  np.array([0.0, 0, 0.5, 0, 0, 0, 0, 0]), 40)
    assert not any(o.fallback for o in outs)
    assert result.max_rate_violation <= 1e-12 and result.max_bound_violation <= 1e-12
    assert result.states[-1][2] > 0.8  # climbing to the 1 m reference
    with pytest.raises(SolverUnavailableError, match="cargo is not on PATH nor in"):
        ensure_built(empty)


@needs_cargo
def test_open_matches_embedded_and_ipopt_on_50_random_states(open_solver):
    embedded = EmbeddedPanocSolver(COLD)
    embedded.warm_up()
    ipopt = IpoptReferenceSolver(SETTINGS)
    rng = np.random.default_rng(16)
    worst = 0.0
    statuses: dict[str, int] = {}
    for _ in range(50):
        x0, u_prev, x_ref, u_ref = random_case(rng)
        ours = open_solver.solve(x0, u_prev, x_ref, u_ref)
        emb = embedded.solve(x0, u_prev, x_ref, u_ref)
        ref = ipopt.solve(x0, u_prev, x_ref, u_ref)
        assert ref.stats.converged
        statuses[ours.stats.exit_status] = statuses.get(ours.stats.exit_status, 0) + 1
        assert_feasible(ours.inputs, u_prev)
        assert ours.stats.cost == pytest.approx(ref.stats.cost, rel=1e-3)
        assert ours.stats.cost == pytest.approx(emb.stats.cost, rel=1e-3)
        worst = max(worst, abs(ours.stats.cost - ref.stats.cost) / ref.stats.cost)
        assert 0.0 < ours.stats.cpu_time <= ours.stats.solve_time + 1e-3
    print(f"largest relative cost difference OpEn vs IPOPT over 50 states: {worst:.2e}, "
          f"OpEn exits {statuses}")
    assert statuses.get(ExitStatus.CONVERGED, 0) >= 25  # mostly by its own exit rule


@needs_cargo
def test_open_honours_the_budget_and_the_disturbance(open_solver):
    from groundstation.control.open_rust import OpenRustSolver

    tight = OpenRustSolver(dataclasses.replace(SETTINGS, time_budget=1e-6))
    x0 = np.array([0.0, 0.0, 0.5, 0, 0, 0, 0, 0])
    x_ref = np.zeros((N, 8))
    x_ref[:, :3] = [2.0, 2.0, 0.5]
    u_prev = np.array([9.81, 0.1, -0.1])
    sol = tight.solve(x0, u_prev, x_ref, PROBLEM.hover_input, u_init=np.tile([12.0, 0.2, 0.2], N))
    assert sol.stats.exit_status == ExitStatus.NOT_CONVERGED_OUT_OF_TIME
    assert sol.stats.time_budget == 1e-6 and sol.stats.solve_time > 1e-6
    assert_feasible(sol.inputs, u_prev)
    # the same build, the default budget: converges (the budget is a per-call argument)
    assert open_solver.solve(x0, u_prev, x_ref, PROBLEM.hover_input).stats.converged
    # a steady updraft of 1 m/s^2 is compensated by less thrust, as the embedded solver does
    hover_ref = np.zeros((N, 8))
    hover_ref[:, 2] = 0.5
    d = np.array([0.0, 0.0, 1.0])
    embedded = EmbeddedPanocSolver(COLD)
    u_ref = np.array([SETTINGS.gravity - 1.0, 0.0, 0.0])
    results = []
    for solver in (open_solver, embedded):
        solver.set_disturbance(d)
        results.append(solver.solve(x0, PROBLEM.hover_input, hover_ref, u_ref))
        solver.set_disturbance(np.zeros(3))
    without = open_solver.solve(x0, PROBLEM.hover_input, hover_ref, u_ref)
    assert results[0].inputs[0, 0] < SETTINGS.gravity - 0.3  # less thrust from the first step
    assert without.inputs[0, 0] > results[0].inputs[0, 0] + 0.1  # d reached the Rust solver
    assert results[0].inputs[0, 0] == pytest.approx(results[1].inputs[0, 0], abs=1e-3)
    assert results[0].stats.cost == pytest.approx(results[1].stats.cost, rel=1e-3, abs=1e-6)


@needs_cargo
def test_closed_loop_cost_of_open_equals_the_embedded_solvers():
    reference = SquareWaypoints(side=2.0, height=0.5, hover_time=1.0, leg_time=2.0)
    x0 = np.array([0.0, 0.0, 0.5, 0, 0, 0, 0, 0])
    costs = {}
    for backend in ("open", "embedded"):
        controller = NmpcController(dataclasses.replace(SETTINGS, backend=backend))

        def step(t, x, ref, c=controller):
            return c.step(t, x, ref).u

        result = simulate_closed_loop(step, controller.problem, reference, x0, 60)
        assert result.max_rate_violation <= 1e-12 and result.max_bound_violation <= 1e-12
        costs[backend] = result.cost
    assert costs["open"] == pytest.approx(costs["embedded"], rel=1e-3)


FLIGHT = """
name = "open_flight"
description = "one UAV prints a small block (1 chunk, 2 layers) with the OpEn backend"

[mesh]
path = "block.stl"
on_floor = true

[fleet]
[[fleet.uavs]]
name = "uav1"
material_m3 = 0.04
base = [-1.0, -1.0, 0.0]

[search]
normals = 16
plane_spacing = 0.05
max_cuts = 1

[slicer]
layer_height = 0.1
bead_width = 0.1
print_speed = 0.2

[sitl]
# 2x, not the demos' 5x: a control period is then 25 ms of wall time, enough for OpEn's harder
# solves (about 1 ms of CPU, 4x the embedded solver's) on a busy machine
speed = 2.0
base_port = 16940  # its own ports: another run's emulator may still send to the default ones

[nmpc]
backend = "open"
time_budget = 0.01
"""


@needs_cargo
@pytest.mark.slow
def test_a_short_emulated_flight_with_the_open_backend(tmp_path):
    """The shortest useful print (about 60 s of vehicle time, 30 s of wall time at 2x)."""
    import asyncio

    import trimesh

    from groundstation.mission import load_mission
    from groundstation.recording import read_log
    from groundstation.session import RunSession

    trimesh.creation.box(extents=(0.3, 0.3, 0.2)).export(tmp_path / "block.stl")
    (tmp_path / "open_flight.toml").write_text(FLIGHT)
    mission = load_mission(tmp_path / "open_flight.toml")
    session = RunSession(mission, out_root=tmp_path / "runs")
    summary = asyncio.run(session.run())
    assert summary["completed"], summary["errors"]
    assert summary["chunks_done"] == summary["chunks_total"] == 1
    solvers = {type(u.pilot.controller.solver).__name__ for u in session.runner.uavs.values()}
    assert solvers == {"OpenRustSolver"}
    log = read_log(Path(summary["run_dir"]) / "run.mcap")
    stats = [m.payload for m in log.on("/uav/uav1/nmpc")]
    assert len(stats) > 100
    assert all(np.isfinite(s["cpu_time"]) and s["cpu_time"] <= s["solve_time"] + 1e-3
               for s in stats)
    assert all(s["status"] != "solver_failed" for s in stats)
    setpoints = np.array([[m.payload["roll"], m.payload["pitch"]]
                          for m in log.on("/uav/uav1/setpoint")])
    box = np.array(mission.nmpc.u_max[1:])
    assert np.all(np.abs(setpoints) <= box + 1e-9)


class PanicException(BaseException):
    """Stands in for pyo3's: Rust panics reach Python as a BaseException of this name."""


@needs_cargo
def test_a_panic_of_the_rust_solver_is_a_failed_step_not_a_crash(open_solver):
    # OpEn 0.12's ALM panics when the budget runs out before its first inner residual (seen
    # with a 1 us budget on a loaded machine): the step must come back as out of time, with
    # feasible inputs, and the solver must go on working
    from groundstation.control.open_rust import OpenRustSolver

    tight = OpenRustSolver(dataclasses.replace(SETTINGS, time_budget=1e-6))

    class Panicking:
        def run(self, *args):
            raise PanicException("last_problem_norm_fpr should not be negative")

    tight._solver = Panicking()
    x0 = np.array([0.0, 0.0, 0.5, 0, 0, 0, 0, 0])
    u_prev = np.array([9.81, 0.1, -0.1])
    x_ref = np.zeros((N, 8))
    sol = tight.solve(x0, u_prev, x_ref, PROBLEM.hover_input, u_init=np.tile([12.0, 0.2, 0.2], N))
    assert sol.stats.exit_status == ExitStatus.NOT_CONVERGED_OUT_OF_TIME
    assert sol.stats.iterations == 0 and not sol.stats.converged
    assert_feasible(sol.inputs, u_prev)
    assert not isinstance(tight._solver, Panicking)  # a fresh instance of the real solver
    again = tight.solve(x0, u_prev, x_ref, PROBLEM.hover_input)
    assert again.stats.exit_status in (ExitStatus.NOT_CONVERGED_OUT_OF_TIME, ExitStatus.CONVERGED)
    with pytest.raises(KeyboardInterrupt):  # anything else still goes through
        class Interrupted:
            def run(self, *args):
                raise KeyboardInterrupt
        tight._solver = Interrupted()
        tight.solve(x0, u_prev, x_ref, PROBLEM.hover_input)
