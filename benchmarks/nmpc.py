"""Benchmark of the NMPC: embedded ALM + PANOC vs CasADi + IPOPT on the identical problem.

Closed loop on the paper's model: hover at (0, 0, 0.5), then a 2 m x 2 m square of position
steps at 0.5 m height, 400 steps of 50 ms, warm-started. Prints human-readable lines, then one
JSON line with the figures (times in ms). JIT warm-up (compile, or load from numba's cache on a
second run) is measured separately and not part of the solve times.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

# run from the repository root, not benchmarks/ (whose script names may shadow stdlib modules)
sys.path[0] = str(Path(__file__).resolve().parents[1])

import numpy as np  # noqa: E402

t_import = time.perf_counter()
from groundstation.control import NmpcController, SquareWaypoints  # noqa: E402
from groundstation.control.ipopt_reference import IpoptReferenceSolver  # noqa: E402
from groundstation.control.simulation import simulate_closed_loop  # noqa: E402
from groundstation.mission.schema import NmpcSettings  # noqa: E402

IMPORT_SECONDS = time.perf_counter() - t_import
STEPS = 400


def closed_loop(controller: NmpcController, reference: SquareWaypoints):
    """Fly the scenario; also returns the largest rate excess of the solver's own iterates."""
    last = {}
    solver_violation: list[float] = []

    def step(t, x, ref):
        last["out"] = controller.step(t, x, ref)
        solver_violation.append(last["out"].stats.rate_violation)
        return last["out"].u

    def stats():
        s = last["out"].stats
        return s.solve_time, s.iterations, s.exit_status

    x0 = np.array([0.0, 0.0, 0.5, 0, 0, 0, 0, 0])
    result = simulate_closed_loop(step, controller.problem, reference, x0, STEPS, stats_of=stats)
    return result, max(solver_violation)


def summary(run) -> dict:
    result, solver_violation = run
    ms = result.solve_times * 1e3
    return {
        "median_ms": round(float(np.median(ms)), 4),
        "p95_ms": round(float(np.percentile(ms, 95)), 4),
        "max_ms": round(float(ms.max()), 4),
        "closed_loop_cost": round(result.cost, 6),
        "max_rate_violation_rad": float(result.max_rate_violation),
        "max_bound_violation": float(result.max_bound_violation),
        "max_rate_violation_before_clip_rad": float(solver_violation),
        "median_iterations": float(np.median(result.iterations)),
        "not_converged": int(sum(s != "converged" for s in result.exit_statuses)),
    }


def main() -> None:
    settings = NmpcSettings()
    reference = SquareWaypoints(side=2.0, height=0.5, hover_time=2.0, leg_time=4.5)

    ours = NmpcController(settings)
    warm_up = ours.solver.warm_up()
    ours_result = closed_loop(ours, reference)

    ipopt = NmpcController(settings, solver=IpoptReferenceSolver(settings, tolerance=1e-8))
    ipopt_result = closed_loop(ipopt, reference)

    a, b = summary(ours_result), summary(ipopt_result)
    figures = {
        "benchmark": "nmpc_closed_loop_square",
        "steps": STEPS,
        "horizon": settings.horizon,
        "jit_warm_up_s": round(warm_up, 3),
        "import_s": round(IMPORT_SECONDS, 3),
        "embedded_panoc": a,
        "ipopt": b,
        "speedup_median": round(b["median_ms"] / a["median_ms"], 1),
        "cost_rel_diff": (a["closed_loop_cost"] - b["closed_loop_cost"]) / b["closed_loop_cost"],
        "max_constraint_violation": max(a["max_rate_violation_rad"], a["max_bound_violation"]),
    }
    print(f"embedded PANOC: median {a['median_ms']} ms, p95 {a['p95_ms']} ms, "
          f"max {a['max_ms']} ms, cost {a['closed_loop_cost']}")
    print(f"CasADi + IPOPT: median {b['median_ms']} ms, p95 {b['p95_ms']} ms, "
          f"max {b['max_ms']} ms, cost {b['closed_loop_cost']}")
    print(f"JIT warm-up {figures['jit_warm_up_s']} s (cached after the first run)")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
