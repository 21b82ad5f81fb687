"""Benchmark: does the emulator's speed change the flight? ``python benchmarks/speed.py
[--mission missions/quick_demo.toml] [--speeds 5,20] [--timeout S]``.

Flies the mission once per speed through ``groundstation run`` (a subprocess, strict lockstep,
as a user runs it) and prints one JSON line: per speed the exit code, wall time, makespan and
every chunk's print start and end (s of vehicle time); then the largest difference of any
chunk's start or end between the speeds and of the makespans. In strict lockstep every
decision of the ground station waits on the vehicle clock, so the difference should be a
control step or two, whatever the speed and the machine's load. Until 2026-12-25 the
allocation loop, the landing and service polls and the live rule ran on wall-time periods
scaled by the speed, and the pre-dispatch check kept its verdicts for a second of wall time:
the quick demo's makespan was 299.95 s at 5x and 315.0 s at 20x.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # never let this folder shadow a standard module
sys.path.insert(1, str(ROOT / "benchmarks"))

from paper import fly  # noqa: E402


def at_speed(mission: Path, speed: float, folder: Path) -> Path:
    """The mission file with its emulator speed set (mesh path made absolute)."""
    text = mission.read_text()
    text, n = re.subn(r"(?m)^speed\s*=.*$", f"speed = {speed}", text)
    if n != 1:
        raise SystemExit(f"{mission}: expected one 'speed = ...' line in [sitl]")
    text = re.sub(r'(?m)^path\s*=\s*"([^"]+)"',
                  lambda m: f'path = "{(mission.parent / m.group(1)).resolve().as_posix()}"', text,
                  count=1)
    out = folder / f"{mission.stem}_{speed:g}x.toml"
    out.write_text(text)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", type=Path, default=ROOT / "missions" / "quick_demo.toml")
    parser.add_argument("--speeds", default="5,20")
    parser.add_argument("--timeout", type=float, default=900.0, help="wall s per flight")
    args = parser.parse_args()
    speeds = [float(s) for s in args.speeds.split(",")]
    result: dict = {"benchmark": "speed", "mission": args.mission.name, "flights": {}}
    starts: dict[float, dict[int, tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for speed in speeds:
            code, run_dir, timed_out, wall = fly(at_speed(args.mission, speed, folder),
                                                 folder / "runs", args.timeout)
            flight: dict = {"exit": code, "timed_out": timed_out, "wall_s": round(wall, 1)}
            if run_dir is not None and (run_dir / "summary.json").exists():
                s = json.loads((run_dir / "summary.json").read_text())
                flight["makespan_s"] = s.get("makespan_s")
                flight["chunks"] = {c["chunk"]: [c["start"], c["end"]] for c in s["chunks"]
                                    if c.get("start") is not None}
                starts[speed] = {int(k): (v[0], v[1]) for k, v in flight["chunks"].items()}
            result["flights"][f"{speed:g}x"] = flight
            print(f"{speed:g}x: exit {code}, {flight.get('makespan_s')} s, {wall:.0f} s wall",
                  file=sys.stderr, flush=True)
    if len(starts) == len(speeds) > 1:
        first = starts[speeds[0]]
        common = set(first).intersection(*(set(v) for v in starts.values()))
        result["max_chunk_difference_s"] = round(max(
            (abs(v[c][i] - first[c][i]) for v in starts.values() for c in common
             for i in (0, 1)), default=0.0), 3)
        spans = [f["makespan_s"] for f in result["flights"].values() if "makespan_s" in f]
        result["makespan_difference_s"] = round(max(spans) - min(spans), 3) if spans else None
    print(json.dumps(result))
    ok = all(f["exit"] == 0 for f in result["flights"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
