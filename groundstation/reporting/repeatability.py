"""Did two runs of one mission fly the same print? (strict lockstep's promise, docs/sitl.md)

Compares two run folders: which UAV printed which chunk, when each sortie started (vehicle
time), and the extruder-tip trajectory of every UAV, sample by sample on the mocap's time grid
(both runs sample the same instants when the seed is the same). Used by the load benchmark and
by the test that flies the quick demo on a loaded machine.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..recording.reader import read_log


def tip_tracks(run_dir: Path) -> dict[str, dict[float, np.ndarray]]:
    """UAV -> {vehicle time (s, rounded to 0.1 ms): extruder-tip position (m)} from run.mcap."""
    contents = read_log(Path(run_dir) / "run.mcap")
    tracks: dict[str, dict[float, np.ndarray]] = {}
    for m in contents.messages:
        if m.topic.startswith("/uav/") and m.topic.endswith("/state"):
            uav = m.topic.split("/")[2]
            tracks.setdefault(uav, {})[round(float(m.payload["t"]), 4)] = np.asarray(
                m.payload["tip"], dtype=float)
    return tracks


def sorties(summary: dict) -> list[tuple[int, str, float]]:
    """(chunk, UAV, start vehicle time) of every sortie, in chunk order then start."""
    out = []
    for c in summary.get("chunks", []):
        for s in c.get("sorties", []):
            out.append((int(c["chunk"]), str(s["uav"]), float(s["start"])))
    return sorted(out, key=lambda x: (x[0], x[2]))


def compare_runs(a: Path, b: Path) -> dict:
    """The differences between run folders ``a`` and ``b`` (see the module docstring).

    ``tip_rms_m`` per UAV is the RMS distance between the two tips over the samples both runs
    logged; ``common_fraction`` says how much of the longer track that covers.
    """
    sa = json.loads((Path(a) / "summary.json").read_text())
    sb = json.loads((Path(b) / "summary.json").read_text())
    ra, rb = sorties(sa), sorties(sb)
    same_assignment = [(c, u) for c, u, _ in ra] == [(c, u) for c, u, _ in rb]
    start_diff = (max((abs(x[2] - y[2]) for x, y in zip(ra, rb, strict=False)), default=0.0)
                  if same_assignment else None)
    ta, tb = tip_tracks(a), tip_tracks(b)
    tips = {}
    for uav in sorted(set(ta) | set(tb)):
        xa, xb = ta.get(uav, {}), tb.get(uav, {})
        common = sorted(set(xa) & set(xb))
        if not common:
            tips[uav] = {"tip_rms_m": None, "common_fraction": 0.0}
            continue
        d = np.array([xa[t] - xb[t] for t in common])
        tips[uav] = {"tip_rms_m": float(np.sqrt(np.mean(np.sum(d * d, axis=1)))),
                     "tip_max_m": float(np.max(np.linalg.norm(d, axis=1))),
                     "common_fraction": len(common) / max(len(xa), len(xb))}
    return {"same_assignment": same_assignment, "sorties_a": ra, "sorties_b": rb,
            "max_start_diff_s": start_diff, "tips": tips}
