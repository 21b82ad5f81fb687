"""Benchmark of fleet scheduling: ``python benchmarks/fleet.py [--missions a,b] [--uavs 1,2,4,8]``.

For each mission (``paper_rectangle``: the paper's 2 m ring; ``pavilion``: the 6 m ring of
issue 15) the plan is made and sliced once, then printed on paper by the first 1, 2, 4 and 8
UAVs of its fleet (the paper mission has two pads; the benchmark adds six more around the
ring, loads alternating 0.06 and 0.05 m^3):

* ``sequential``: the paper's rule, simulated (:func:`forecast.simulate`);
* ``reactive``: the parallel policy with deconfliction, simulated (what the runner flies today);
* ``model``: the CP-SAT schedule (:mod:`fleet.scheduling.optimised_plan`), its proven
  ``lower_bound`` (for the model's rules: static working-volume separation) and the clearance
  on its tracks at the planned pace (transits are left to the live rule);
* ``optimised``: that schedule flown as the plan of record (same simulation as reactive, the
  allocator following the plan's assignment and order, live rule on).

Keys of the last line (one JSON object): per mission the cases, ``parallel4_over_sequential4``
and ``parallel8_over_sequential8`` (the best schedule the runner would fly, reactive or
optimised when its clearance holds, over sequential with as many UAVs),
``optimised4_over_lower_bound4``, and ``min_clearance_m`` (smallest clearance of the
schedules counted as flown). Targets (issue 15): pavilion 4 UAVs <= 0.35, 8 UAVs <= 0.22;
paper ring 4 UAVs <= 0.65; optimised within 5 % of its bound; clearance >= separation.
Progress goes to stderr and every finished case to ``--partial`` (JSON), so a long run that
is cut short still leaves its figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.errors import FleetError  # noqa: E402
from groundstation.fleet.scheduling.forecast import (  # noqa: E402
    FleetUav,
    check_dependencies,
    chunks_from_slices,
    fleet_from_mission,
    settings_from_mission,
    simulate,
)
from groundstation.fleet.scheduling.optimised_plan import optimise  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.planning import plan_mission, write_plan_outputs  # noqa: E402
from groundstation.slicing import slice_plan  # noqa: E402

# pads added to the paper mission's two, around its 2 m ring (over 2 m from each other)
PAPER_EXTRA_PADS = [(2.0, 2.0), (-2.0, 2.0), (0.0, -2.9), (2.9, 0.0), (0.0, 2.9), (-2.9, 0.0)]


def fleet_of(mission, n: int) -> list[FleetUav]:
    fleet = fleet_from_mission(mission)
    for i, (x, y) in enumerate(PAPER_EXTRA_PADS):
        if len(fleet) >= n:
            break
        fleet.append(dataclasses.replace(fleet[i % 2], name=f"uav{len(fleet) + 1}",
                                         base=(x, y, 0.0)))
    return fleet[:n]


def clearance(schedule) -> float | None:
    sep = schedule.min_separation()
    return round(sep, 3) if sep != float("inf") else None


def run_mission(name: str, counts: list[int], time_limit: float, partial: dict,
                partial_path: Path | None, step: float) -> dict:
    mission = load_mission(ROOT / "missions" / f"{name}.toml")
    with tempfile.TemporaryDirectory() as tmp:
        plan = write_plan_outputs(plan_mission(mission), Path(tmp) / "plan")
        chunks = chunks_from_slices(plan, slice_plan(plan, mission))
    base = settings_from_mission(mission, step=step)
    parallel = dataclasses.replace(base, policy="parallel")
    out: dict = {"chunks": len(chunks), "separation_m": base.separation,
                 "print_time_s": round(sum(c.path.duration for c in chunks), 1)}
    partial[name] = out
    for n in counts:
        fleet = fleet_of(mission, n)
        case: dict = {}
        cap = None
        for policy in ("sequential", "parallel"):
            start = time.perf_counter()
            settings = dataclasses.replace(base, policy=policy)
            if cap is not None:  # a parallel print slower than three sequential ones is stuck
                settings = dataclasses.replace(settings, max_time=cap)
            key = "reactive" if policy == "parallel" else policy
            try:
                s = simulate(chunks, fleet, settings)
            except FleetError as exc:
                print(f"{name} x{n} {key}: {exc.message}", file=sys.stderr, flush=True)
                case.update({f"{key}_s": None, f"{key}_error": exc.message,
                             f"{key}_clearance_m": None})
                continue
            cap = 3 * s.makespan
            case[f"{key}_s"] = round(s.makespan, 1)
            case[f"{key}_clearance_m"] = clearance(s)
            case[f"{key}_wall_s"] = round(time.perf_counter() - start, 1)
            print(f"{name} x{n} {key}: {s.makespan:.0f} s, clearance {case[key + '_clearance_m']}"
                  f" ({case[key + '_wall_s']} s)", file=sys.stderr, flush=True)
        start = time.perf_counter()
        result, sched, problem = optimise(chunks, fleet, parallel, time_limit=time_limit,
                                          rounds=1)
        case.update({"model_s": round(result.makespan, 1),
                     "lower_bound_s": round(result.lower_bound, 1),
                     "model_status": result.status,
                     "model_clearance_m": clearance(sched),
                     "solve_wall_s": round(time.perf_counter() - start, 1),
                     "conflict_pairs": len(problem.conflicts)})
        # the optimised schedule flown as the plan of record (live rule on, as in flight)
        start = time.perf_counter()
        try:
            flown = simulate(chunks, fleet, dataclasses.replace(parallel, max_time=cap),
                             plan=result.plan_of_record(), plan_lands=result.landings())
        except FleetError as exc:  # a deadlock of the plan of record is a result too
            # with the plan itself: CP-SAT's search on two workers is not repeatable, and a
            # deadlock that cannot be replayed cannot be read
            case.update({"optimised_s": None, "optimised_error": exc.message,
                         "optimised_clearance_m": None,
                         "optimised_plan": {str(c): [u, round(t, 3)]
                                            for c, (u, t) in result.plan_of_record().items()}})
            print(f"{name} x{n} optimised: {exc.message}", file=sys.stderr, flush=True)
            out[str(n)] = case
            continue
        case.update({"optimised_s": round(flown.makespan, 1),
                     "optimised_clearance_m": clearance(flown),
                     "optimised_same_uav": sum(result.assignment()[s.chunk_id] == s.uav
                                               for s in flown.sorties) / len(flown.sorties),
                     "optimised_dependency_errors": len(check_dependencies(flown, chunks)),
                     "optimised_wall_s": round(time.perf_counter() - start, 1)})
        print(f"{name} x{n} optimised: model {result.makespan:.0f} s, bound "
              f"{result.lower_bound:.0f} s, flown {flown.makespan:.0f} s, clearance "
              f"{case['optimised_clearance_m']} ({case['solve_wall_s']} + "
              f"{case['optimised_wall_s']} s)", file=sys.stderr, flush=True)
        out[str(n)] = case
        if partial_path is not None:
            partial_path.write_text(json.dumps(partial, indent=1))
    summarise(out, counts, base.separation)
    if partial_path is not None:
        partial_path.write_text(json.dumps(partial, indent=1))
    return out


def summarise(out: dict, counts: list[int], separation: float) -> dict:
    """The headline keys of one mission from its cases (see the module docstring)."""
    for n in (4, 8):
        c = out.get(str(n))
        if c is None:
            continue
        best = best_flown(c, separation)
        out[f"parallel{n}_over_sequential{n}"] = (round(best[0] / c["sequential_s"], 3)
                                                  if best[0] is not None else None)
        out[f"parallel{n}_schedule"] = best[1]
    if "4" in out:
        c = out["4"]
        out["optimised4_over_lower_bound4"] = round(c["optimised_s"] / c["lower_bound_s"], 3) \
            if c["lower_bound_s"] > 0 and c["optimised_s"] is not None else None
        out["model4_over_lower_bound4"] = round(c["model_s"] / c["lower_bound_s"], 3) \
            if c["lower_bound_s"] > 0 else None
    flown = []
    for n in counts:
        c = out.get(str(n))
        if c is None:
            continue
        flown += [c[k] for k in ("sequential_clearance_m", "reactive_clearance_m")
                  if c[k] is not None]
        if best_flown(c, separation)[1] == "optimised" and c["optimised_clearance_m"]:
            flown.append(c["optimised_clearance_m"])
    out["min_clearance_m"] = min(flown) if flown else None
    return out


def best_flown(case: dict, separation: float) -> tuple[float, str]:
    """The schedule the runner would fly: the optimised plan of record (flown with the live
    rule) if it is shorter and keeps the separation, else the reactive one."""
    opt_ok = (case["optimised_clearance_m"] is None
              or case["optimised_clearance_m"] >= separation)
    reactive = case["reactive_s"]
    if opt_ok and case["optimised_s"] is not None and (reactive is None
                                                       or case["optimised_s"] < reactive):
        return case["optimised_s"], "optimised"
    return reactive, "reactive"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", default="paper_rectangle,pavilion")
    parser.add_argument("--uavs", default="1,2,4,8")
    parser.add_argument("--time-limit", type=float, default=15.0, help="optimiser time (s)")
    parser.add_argument("--partial", type=Path, help="write finished cases here as they come")
    parser.add_argument("--step", type=float, default=1.0,
                        help="simulation step (s); the forecast's 0.5 s is twice as slow")
    parser.add_argument("--from-partial", type=Path, nargs="+",
                        help="print the JSON line from the --partial files of earlier runs")
    args = parser.parse_args()
    counts = [int(x) for x in args.uavs.split(",")]
    partial: dict = {}
    figures = {"benchmark": "fleet"}
    if args.from_partial:
        for path in args.from_partial:
            for name, out in json.loads(path.read_text()).items():
                figures[name] = summarise(out, counts, out["separation_m"])
        print(json.dumps(figures))
        return
    for name in args.missions.split(","):
        figures[name] = run_mission(name, counts, args.time_limit, partial, args.partial,
                                    args.step)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
