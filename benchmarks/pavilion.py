"""Benchmark: the pavilion (issue 15) flown by its first N UAVs, against its forecast.

``python benchmarks/pavilion.py [--uavs 4] [--timeout S] [--out DIR]`` writes the pavilion
mission with only its first ``--uavs`` UAVs (the pads alternate sides of the ring, so any
first few are spread round it), runs ``groundstation run`` on it as a subprocess (as
``benchmarks/paper.py`` does, with the same time limit and landing grace) and prints one JSON
line measured from the run's own files (``--measure RUN_DIR``: of an earlier flight's folder,
without flying again):

* chunks printed / planned, exit code, errors;
* the flown makespan (first print start to last print end, summary.json) against the
  forecast of the same mission (:func:`forecast.simulate` following the optimised plan of
  record, as ``groundstation plan`` shows it; the reactive forecast, with the reason, when
  that one deadlocks) and against the optimised model's makespan;
* how many chunks were printed by the UAV the plan of record gave them to (the plan the run
  stored in its plan folder, not solved again);
* the smallest clearance flown between two UAVs, and the separation asked for;
* extruder-tip p95 tracking error per axis (cm), markers more than 5 cm outside their chunk;
* the most UAVs printing at the same time, the real-time factor, the machine's load.

Why a subprocess: it measures what ``groundstation run`` gives a user, not what a test harness
believes. The exit status is 0 when every chunk was printed without error and the clearance
held.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # never let this folder shadow a standard module
sys.path.insert(1, str(ROOT / "benchmarks"))

from paper import fly, print_figures  # noqa: E402

from groundstation.errors import FleetError  # noqa: E402
from groundstation.fleet.scheduling.forecast import (  # noqa: E402
    chunks_from_slices,
    fleet_from_mission,
    settings_from_mission,
    simulate,
)
from groundstation.fleet.scheduling.optimised_plan import plan_of_record  # noqa: E402
from groundstation.fleet.scheduling.plan_record_store import (  # noqa: E402
    STORE_FILE,
    load_choice,
)
from groundstation.mission import load_mission  # noqa: E402
from groundstation.planning import read_plan  # noqa: E402
from groundstation.slicing import slice_plan  # noqa: E402

PAVILION = ROOT / "missions" / "pavilion.toml"


def first_uavs(text: str, n: int, mesh: Path) -> str:
    """The mission text with only its first ``n`` [[fleet.uavs]] blocks and the mesh path made
    absolute (the copy lives elsewhere)."""
    head, sep, rest = text.partition("[[fleet.uavs]]")
    blocks = re.split(r"(?m)^\[\[fleet\.uavs\]\]\n", sep + rest)[1:]
    if n > len(blocks):
        raise SystemExit(f"the pavilion has {len(blocks)} UAVs, not {n}")
    last = blocks[-1]
    tail_at = re.search(r"(?m)^\[(?!\[)", last)
    tail = last[tail_at.start():] if tail_at else ""
    blocks[-1] = last[:tail_at.start()] if tail_at else last
    kept = "".join("[[fleet.uavs]]\n" + b for b in blocks[:n])
    return (head + kept + tail).replace('path = "meshes/pavilion.stl"', f'path = "{mesh}"')


def concurrency(summary: dict) -> int:
    """Most sorties printing at the same instant."""
    spans = [(so["start"], so["end"]) for c in summary["chunks"] for so in c["sorties"]]
    return max((sum(a <= t < b for a, b in spans) for t, _ in spans), default=0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, default=4, help="fly the first N UAVs (default 4)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="wall seconds (default 3600)")
    ap.add_argument("--out", type=Path, default=ROOT / "runs",
                    help="run folder parent; its plan cache is reused (default runs/)")
    ap.add_argument("--measure", type=Path, metavar="RUN_DIR",
                    help="measure a run folder of an earlier flight of the first --uavs UAVs "
                         "instead of flying")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="pavilion-"))
    mission_path = work / f"pavilion{args.uavs}.toml"
    mission_path.write_text(first_uavs(PAVILION.read_text(), args.uavs,
                                       PAVILION.parent / "meshes" / "pavilion.stl"))
    result: dict = {"benchmark": "pavilion", "uavs": args.uavs}
    if args.measure is not None:
        run_dir: Path | None = args.measure.resolve()
        timed_out = False
        result["measured_later"] = True
    else:
        load_before = os.getloadavg()
        code, run_dir, timed_out, wall = fly(mission_path, args.out, args.timeout)
        result.update({"exit_code": code, "timed_out": timed_out, "wall_s": round(wall, 1),
                       "load_before": [round(x, 2) for x in load_before],
                       "load_after": [round(x, 2) for x in os.getloadavg()]})
    summary_path = run_dir / "summary.json" if run_dir is not None else None
    if summary_path is None or not summary_path.is_file():
        result.update(errors=["no summary.json: the run did not finish its log"], ok=False)
        print(json.dumps(result))
        return 1
    s = json.loads(summary_path.read_text())
    if s["makespan_s"] is None:  # nothing printed: the run's own errors say why
        result.update(run_dir=os.path.relpath(run_dir, ROOT), outcome=s["outcome"],
                      errors=s["errors"], ok=False)
        print(json.dumps(result))
        return 1
    mission = load_mission(mission_path)
    plan = read_plan(run_dir / "plan")
    chunks = chunks_from_slices(plan, slice_plan(plan, mission))
    # the plan the run flew, as it stored it in its folder: CP-SAT need not find the same
    # schedule twice (beside CPU burners it seldom does), so solving again would compare the
    # flight with another plan
    choice = load_choice(run_dir / "plan" / STORE_FILE, None)
    plan_source = "the run's" if choice is not None else "solved again (the run stored none)"
    if choice is None:
        choice = plan_of_record(mission, chunks)
    record, optimised = choice.record, choice.optimised
    fleet, settings = fleet_from_mission(mission), settings_from_mission(mission)
    forecast_error = None
    try:
        forecast = choice.forecast or simulate(chunks, fleet, settings, plan=record,
                                               plan_lands=choice.lands)
    except FleetError as exc:
        # as `groundstation plan` does: the reactive forecast stands in, and the reason is
        # reported (the plan of record can still walk the forecast into a deadlock)
        forecast_error = exc.message
        forecast = simulate(chunks, fleet, settings)
    span = max(x.end for x in forecast.sorties) - min(x.start for x in forecast.sorties)
    figures, _ = print_figures(s, run_dir)
    flown_uav = {c["chunk"]: c["uav"][-1] for c in s["chunks"] if c["uav"]}
    planned = optimised.assignment() if optimised is not None else {}
    errors = list(s["errors"]) + (["timed out"] if timed_out else [])
    clearance = s["min_separation_m"]
    ok = (s["chunks_done"] == s["chunks_total"] and not errors
          and (clearance is None or clearance >= mission.run.separation))
    result.update({
        "run_dir": os.path.relpath(run_dir, ROOT),
        "chunks": f"{s['chunks_done']}/{s['chunks_total']}",
        "makespan_s": round(s["makespan_s"], 1),
        "forecast_makespan_s": round(span, 1),
        "forecast": "plan of record" if record is not None and forecast_error is None
        else "reactive",
        "forecast_error": forecast_error,
        "plan": plan_source,
        "makespan_over_forecast": round(s["makespan_s"] / span, 3),
        "optimised_model_s": None if optimised is None else round(optimised.makespan, 1),
        "lower_bound_s": None if optimised is None else round(optimised.lower_bound, 1),
        "on_planned_uav": (f"{sum(flown_uav.get(c) == u for c, u in planned.items())}"
                           f"/{len(planned)}"),
        "most_printing_at_once": concurrency(s),
        "min_clearance_m": clearance,
        "separation_m": mission.run.separation,
        **figures,
        "errors": errors,
        "ok": ok,
    })
    print(json.dumps(result))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
