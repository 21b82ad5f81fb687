"""Benchmark of the NMPC solvers on the identical problem, in closed loop, in one run.

Solvers: the embedded ALM + PANOC (numba), OpEn's own Rust solver (opengen-built, backend
``open``; skipped with the reason when it cannot be built), CasADi + IPOPT and, when CasADi has
it, CasADi + fatrop. Scenarios, 400 steps of 50 ms from hover at (0, 0, 0.5), warm-started:

* ``square``: a 2 m x 2 m square of position steps at 0.5 m (4.5 s a leg); the rate limit is
  never reached here (largest applied step about 0.034 of the 0.04 rad allowed);
* ``rate_limited``: a 6 m x 6 m square, 3 s a leg: every corner drives roll/pitch to the box
  and there at the rate limit, so "no violation" is tested where it can happen.

Prints human-readable lines, then one JSON line (times in ms). Per solver: wall and thread CPU
time (median, p95, max), how many solves overran the budget because they lost the core
(``preempted``) or because of their own work (``slow``), the closed-loop cost, the largest
violation of the box and of the rate limit by an applied input, and how many applied steps sat
on the rate limit. JIT warm-up and OpEn's build/load are measured separately.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

# run from the repository root, not benchmarks/ (whose script names may shadow stdlib modules)
sys.path[0] = str(Path(__file__).resolve().parents[1])

import casadi as cs  # noqa: E402
import numpy as np  # noqa: E402

t_import = time.perf_counter()
from groundstation.control import NmpcController, SolverUnavailableError  # noqa: E402
from groundstation.control.ipopt_reference import IpoptReferenceSolver  # noqa: E402
from groundstation.control.reference import SquareWaypoints  # noqa: E402
from groundstation.control.simulation import simulate_closed_loop  # noqa: E402
from groundstation.mission.schema import NmpcSettings  # noqa: E402

IMPORT_SECONDS = time.perf_counter() - t_import
STEPS = 400
SCENARIOS = {
    "square": SquareWaypoints(side=2.0, height=0.5, hover_time=2.0, leg_time=4.5),
    "rate_limited": SquareWaypoints(side=6.0, height=0.5, hover_time=1.0, leg_time=3.0),
}


def closed_loop(controller: NmpcController, reference: SquareWaypoints) -> dict:
    """Fly one scenario and summarise it."""
    outs = []

    def step(t, x, ref):
        outs.append(controller.step(t, x, ref))
        return outs[-1].u

    controller.reset()
    x0 = np.array([0.0, 0.0, 0.5, 0, 0, 0, 0, 0])
    result = simulate_closed_loop(step, controller.problem, reference, x0, STEPS)
    stats = [o.stats for o in outs]
    wall = np.array([s.solve_time for s in stats]) * 1e3
    cpu = np.array([s.cpu_time for s in stats]) * 1e3
    rate = controller.problem.rate_max
    applied = np.vstack([controller.problem.hover_input, result.inputs])
    steps = np.abs(np.diff(applied[:, 1:], axis=0))
    budget = controller.settings.time_budget
    return {
        "median_ms": round(float(np.median(wall)), 4),
        "p95_ms": round(float(np.percentile(wall, 95)), 4),
        "max_ms": round(float(wall.max()), 4),
        "cpu_median_ms": round(float(np.nanmedian(cpu)), 4),
        "cpu_p95_ms": round(float(np.nanpercentile(cpu, 95)), 4),
        "cpu_max_ms": round(float(np.nanmax(cpu)), 4),
        "over_budget_preempted": int(sum(s.solve_time > budget and not s.cpu_time > budget
                                         for s in stats)),
        "over_budget_slow": int(sum(s.cpu_time > budget for s in stats)),
        "closed_loop_cost": round(result.cost, 6),
        "max_rate_violation_rad": float(result.max_rate_violation),
        "max_bound_violation": float(result.max_bound_violation),
        "max_applied_step_rad": round(float(steps.max()), 6),
        "steps_at_rate_limit": int((steps >= rate - 1e-9).sum()),
        "max_rate_violation_before_clip_rad": float(max(s.rate_violation for s in stats)),
        "median_iterations": float(np.median([s.iterations for s in stats])),
        "not_converged": int(sum(not s.converged for s in stats)),
        "fallbacks": int(sum(o.fallback for o in outs)),
    }


def rel(a: dict, b: dict) -> float:
    return (a["closed_loop_cost"] - b["closed_loop_cost"]) / b["closed_loop_cost"]


def main() -> None:
    settings = NmpcSettings()
    figures: dict = {"benchmark": "nmpc_closed_loop", "steps": STEPS,
                     "horizon": settings.horizon, "time_budget_s": settings.time_budget,
                     "import_s": round(IMPORT_SECONDS, 3), "skipped": {}}
    controllers: dict[str, NmpcController] = {}

    embedded = NmpcController(settings)
    figures["jit_warm_up_s"] = round(embedded.warm_up(), 3)
    controllers["embedded_panoc"] = embedded
    try:
        start = time.perf_counter()
        controllers["open_rust"] = NmpcController(dataclasses.replace(settings, backend="open"))
        controllers["open_rust"].warm_up()
        figures["open_build_or_load_s"] = round(time.perf_counter() - start, 3)
    except SolverUnavailableError as exc:
        figures["skipped"]["open_rust"] = str(exc)
    controllers["ipopt"] = NmpcController(
        settings, solver=IpoptReferenceSolver(settings, tolerance=1e-8))
    if cs.has_nlpsol("fatrop"):
        controllers["fatrop"] = NmpcController(
            settings, solver=IpoptReferenceSolver(settings, tolerance=1e-8, plugin="fatrop"))
    else:
        figures["skipped"]["fatrop"] = "CasADi has no fatrop plugin"

    scenarios: dict = {}
    for name, reference in SCENARIOS.items():
        block = {solver: closed_loop(c, reference) for solver, c in controllers.items()}
        e = block["embedded_panoc"]
        ref = block["ipopt"]
        block["embedded_vs_ipopt_cost_rel_diff"] = rel(e, ref)
        if "open_rust" in block:
            block["open_vs_embedded_cost_rel_diff"] = rel(block["open_rust"], e)
            block["open_vs_ipopt_cost_rel_diff"] = rel(block["open_rust"], ref)
        if "fatrop" in block:
            block["fatrop_vs_ipopt_cost_rel_diff"] = rel(block["fatrop"], ref)
        scenarios[name] = block
        for solver in controllers:
            s = block[solver]
            print(f"[{name}] {solver}: wall median {s['median_ms']} ms, p95 {s['p95_ms']} ms, "
                  f"max {s['max_ms']} ms; CPU median {s['cpu_median_ms']} ms, max "
                  f"{s['cpu_max_ms']} ms; cost {s['closed_loop_cost']}; rate steps at limit "
                  f"{s['steps_at_rate_limit']}, violation {s['max_rate_violation_rad']}")

    square = scenarios["square"]
    figures.update({k: v for k, v in square.items()})  # the historical keys: square scenario
    figures["rate_limited"] = scenarios["rate_limited"]
    figures["max_applied_violation_any"] = max(
        max(b[s]["max_rate_violation_rad"], b[s]["max_bound_violation"])
        for b in scenarios.values() for s in controllers)
    if "open_rust" in controllers:
        figures["speedup_embedded_vs_open_median"] = round(
            square["open_rust"]["median_ms"] / square["embedded_panoc"]["median_ms"], 2)
    figures["speedup_embedded_vs_ipopt_median"] = round(
        square["ipopt"]["median_ms"] / square["embedded_panoc"]["median_ms"], 1)
    for solver, reason in figures["skipped"].items():
        print(f"{solver}: skipped ({reason})")
    print(f"JIT warm-up {figures['jit_warm_up_s']} s (cached after the first run)")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
