"""Benchmark of fleet scheduling: ``python benchmarks/fleet.py``.

Plans and slices the paper structure once (``missions/fleet_parallel.toml``: the paper mission
with four UAVs), then simulates the print with the first 1, 2 and 4 UAVs of that fleet, in
sequential (the paper's rule) and parallel mode, with deconfliction on. Reports per case the
makespan, the speed-up over one UAV of the same mode, the utilisation (share of fleet time
spent printing) and the minimum clearance between UAVs flying at the same time, measured on the
simulated tracks. Target: four UAVs in parallel need at most 40 % of the sequential makespan,
and the clearance never drops below the separation. Also reports the parallel makespan with
deconfliction off (unsafe: it shows what the schedule itself costs) and the critical chain (the
longest chain of printing along the dependency graph, a bound no fleet can beat). The service
time is the mission's ``run.service_time``. One JSON line at the end.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.fleet.scheduling.forecast import (  # noqa: E402
    ScheduleSimulation,
    chunks_from_slices,
    fleet_from_mission,
    settings_from_mission,
    simulate,
)
from groundstation.mission import load_mission  # noqa: E402
from groundstation.planning import plan_mission, write_plan_outputs  # noqa: E402
from groundstation.slicing import slice_plan  # noqa: E402


def main() -> None:
    mission = load_mission(ROOT / "missions" / "fleet_parallel.toml")
    with tempfile.TemporaryDirectory() as tmp:
        plan = write_plan_outputs(plan_mission(mission), Path(tmp) / "plan")
        chunks = chunks_from_slices(plan, slice_plan(plan, mission))
    fleet = fleet_from_mission(mission)
    base = settings_from_mission(mission)
    cases: dict[str, dict] = {}
    for policy in ("sequential", "parallel"):
        for n in (1, 2, 4):
            start = time.perf_counter()
            s = simulate(chunks, fleet[:n], dataclasses.replace(base, policy=policy))
            wall = time.perf_counter() - start
            sep = s.min_separation()
            cases[f"{policy}_{n}"] = {**s.figures(), "min_separation_m":
                                      round(sep, 3) if sep != float("inf") else None,
                                      "sim_wall_s": round(wall, 2)}
            print(f"{policy} x{n}: makespan {s.makespan:.0f} s, min separation {sep:.2f} m",
                  file=sys.stderr)
    for policy in ("sequential", "parallel"):
        one = cases[f"{policy}_1"]["makespan_s"]
        for n in (1, 2, 4):
            cases[f"{policy}_{n}"]["speedup"] = round(one / cases[f"{policy}_{n}"]["makespan_s"], 3)
    unsafe = simulate(chunks, fleet, dataclasses.replace(base, policy="parallel",
                                                         deconflict=False))
    ratio = cases["parallel_4"]["makespan_s"] / cases["sequential_4"]["makespan_s"]
    chain = max(ScheduleSimulation(chunks, fleet, base).allocator.chain(c.chunk_id)
                for c in chunks)
    seps = [c["min_separation_m"] for c in cases.values() if c["min_separation_m"] is not None]
    figures = {"benchmark": "fleet", "mission": mission.name, "chunks": len(chunks),
               "separation_m": base.separation, "body_radius_m": base.shape.body_radius,
               "service_time_s": base.service_time, "cases": cases,
               "parallel4_over_sequential4": round(ratio, 3), "target_ratio": 0.4,
               "min_separation_m": min(seps),
               "separation_held": min(seps) >= base.separation,
               "parallel4_without_deconfliction_s": round(unsafe.makespan, 1),
               "parallel4_without_deconfliction_ratio":
                   round(unsafe.makespan / cases["sequential_4"]["makespan_s"], 3),
               "critical_chain_s": round(chain, 1),
               "critical_chain_ratio": round(chain / cases["sequential_4"]["makespan_s"], 3)}
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
