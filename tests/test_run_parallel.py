"""Parallel printing end to end: two emulated UAVs, the dependency graph and the separation.

The quick-demo ring in ``parallel`` mode (slow test, about a minute): every chunk starts only
after the chunks it rests on are finished, the clearance flown between the two UAVs, bodies and
extruders included, is measured and never drops below the mission's separation, and the flight
follows the forecast (assignment, order, makespan within 10 %). The ring's chunks are too close
together for two UAVs to print at once with a 0.8 m separation (the forecast says so too).
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from demo_mission import write_demo

from groundstation.mission import load_mission
from groundstation.session import RunSession

pytestmark = pytest.mark.slow


def test_parallel_print_respects_supports_and_separation(tmp_path: Path) -> None:
    path = write_demo(tmp_path, run_extra='allocation = "parallel"\nseparation = 0.8\n',
                      name="parallel.toml")
    session = RunSession(load_mission(path), out_root=tmp_path / "runs")
    s = asyncio.run(session.run())
    assert s["completed"], s["errors"]
    plan = session.prepared.plan
    by_id = {c["chunk"]: c for c in s["chunks"]}
    for chunk in plan.chunks:
        first_start = min(so["start"] for so in by_id[chunk.id]["sorties"])
        for support in chunk.depends_on:
            assert first_start >= by_id[support]["end"] - 1e-6, (chunk.id, support)
    # both UAVs were in the air together (uav2 takes off for its chunk while uav1 flies home),
    # so the clearance was measured: it must be there, and above the separation
    assert s["min_separation_m"] is not None
    assert s["min_separation_m"] >= 0.8
    assert {u for c in s["chunks"] for u in c["uav"]} == {"uav1", "uav2"}
    # one policy: the flight follows the forecast of the same parallel mission
    from forecast_agreement import forecast_agreement

    flown, expected, makespan, forecast = forecast_agreement(session)
    assert flown == expected
    assert abs(makespan - forecast) <= 0.1 * forecast, (makespan, forecast)
