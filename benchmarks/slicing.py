"""Benchmark of slicing: ``python benchmarks/slicing.py``.

Plans the paper mission once (not timed), then times slicing every chunk into G-code and turning
it into a timed UAV path (interpreter, tip path, time parametrisation) with the built-in slicer
(target: under 2 s in total) and, when CuraEngine and its definitions are installed, with
CuraEngine. Prints one JSON line at the end.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.errors import SlicingError  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.planning import plan_mission, write_plan_outputs  # noqa: E402
from groundstation.slicing.plan_slicing import slice_plan  # noqa: E402


def time_backend(plan, mission, backend: str) -> dict:
    start = time.perf_counter()
    result = slice_plan(plan, mission, backend=backend)
    wall = time.perf_counter() - start
    rows = result.rows()
    material = sum(r["material_m3"] for r in rows)
    volume = sum(r["chunk_volume_m3"] for r in rows)
    return {"wall_s": round(wall, 3), "chunks": len(rows),
            "per_chunk_ms": round(1000 * wall / len(rows), 1),
            "layers": sum(r["layers"] for r in rows),
            "extruded_m": round(sum(r["extruded_length_m"] for r in rows), 2),
            "print_time_s": round(sum(r["print_time_s"] for r in rows), 1),
            "flight_time_s": round(sum(r["duration_s"] for r in rows), 1),
            "material_ratio": round(material / volume, 4)}


def main() -> None:
    mission = load_mission(ROOT / "missions" / "paper_rectangle.toml")
    with tempfile.TemporaryDirectory() as tmp:
        plan = write_plan_outputs(plan_mission(mission), Path(tmp) / "plan")
        time_backend(plan, mission, "builtin")        # warm caches and imports
        figures = {"benchmark": "slicing", "mission": mission.name,
                   "builtin": time_backend(plan, mission, "builtin"),
                   "target_builtin_s": 2.0}
        try:
            figures["cura"] = time_backend(plan, mission, "cura")
        except SlicingError as exc:
            figures["cura"] = {"skipped": exc.message.splitlines()[0]}
        print(f"built-in: {figures['builtin']['wall_s']} s for {len(plan.chunks)} chunks",
              file=sys.stderr)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
