"""Three UAVs print at the same time, following the optimised schedule (slow: emulator flights).

The three-rings mission (``three_rings.py``) flown over MAVLink by the real runner with
``run.schedule = "optimised"``: the CP-SAT schedule is the plan of record. The first flight
shows three UAVs printing together, the clearance held, every support printed before what
rests on it, and the plan of record respected (the same chunk-to-UAV assignments, every print
starting within the plan's slack of its planned time). The second drops one UAV's link in the
middle of its first chunk: the runner re-optimises the rest without it (the rest of that chunk
and its planned chunks go to the others), follows the new plan, and every layer of every chunk
is printed exactly once.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from three_rings import SEPARATION, most_printing_at_once, sorties, three_rings_mission

from groundstation.fleet.scheduling.plan_record_store import STORE_FILE, load_choice
from groundstation.fleet.scheduling.policy import PLAN_SLACK
from groundstation.mission import load_mission
from groundstation.session import RunSession

pytestmark = pytest.mark.slow


def _supports_first(session: RunSession, summary: dict) -> None:
    by_id = {c["chunk"]: c for c in summary["chunks"]}
    for chunk in session.prepared.plan.chunks:
        first_start = min(so["start"] for so in by_id[chunk.id]["sorties"])
        for support in chunk.depends_on:
            assert first_start >= by_id[support]["end"] - 1e-6, (chunk.id, support)


def _layers_once(session: RunSession, summary: dict) -> None:
    """Every layer of every chunk printed by exactly one sortie: none twice, none skipped."""
    slices = {sl.chunk_id: sl for sl in session.prepared.slices.slices}
    for c in summary["chunks"]:
        times = {k: sum(so["start_layer"] <= k < so["end_layer"] for so in c["sorties"])
                 for k in slices[c["chunk"]].path.layers()}
        assert set(times.values()) == {1}, (c["chunk"], times, c["sorties"])


def test_three_uavs_print_together_on_the_optimised_schedule(tmp_path: Path) -> None:
    session = RunSession(load_mission(three_rings_mission(tmp_path)),
                         out_root=tmp_path / "runs")
    s = asyncio.run(session.run())
    assert s["completed"] and s["errors"] == [], s["errors"]
    assert most_printing_at_once(s) == 3, sorties(s)
    assert s["min_separation_m"] is not None and s["min_separation_m"] >= SEPARATION
    _supports_first(session, s)
    _layers_once(session, s)
    planned = session.runner.optimised
    assert planned is not None and planned.status == "optimal"
    flown = sorties(s)
    assert len(flown) == len(planned.sorties)  # one sortie per chunk, as planned
    assert {so["chunk"]: so["uav"] for so in flown} == planned.assignment()
    # the run folder keeps the plan it flew, to measure the flight against later
    kept = load_choice(session.run_dir / "plan" / STORE_FILE, None)
    assert kept is not None and kept.optimised == planned
    # start times: the plan's clock starts when the fleet may take off, the flight's when the
    # run does; with the offset of the first print taken out, every print starts within the
    # plan's slack of its planned time
    start = {p.chunk_id: p.start for p in planned.sorties}
    offset = flown[0]["start"] - start[flown[0]["chunk"]]
    late = {so["chunk"]: round(so["start"] - offset - start[so["chunk"]], 2) for so in flown}
    assert all(abs(d) <= PLAN_SLACK for d in late.values()), late


def test_a_uav_lost_mid_chunk_is_replanned_without_reprinting(tmp_path: Path) -> None:
    # uav2's link drops 25 s into its first print (of 40 s) and stays down past the print:
    # after handover_after (8 s) the rest is re-planned on the two others
    from groundstation.fleet.scheduling.forecast import chunks_from_slices
    from groundstation.fleet.scheduling.optimised_plan import plan_of_record
    from groundstation.session import prepare

    # the drop is placed from the plan of record
    mission = load_mission(three_rings_mission(tmp_path))
    prepared = prepare(mission, tmp_path / "runs")
    planned = plan_of_record(mission, chunks_from_slices(prepared.plan, prepared.slices)).optimised
    assert planned is not None
    drop = min(p.start for p in planned.sorties if p.uav == "uav2") + 25.0
    path = three_rings_mission(
        tmp_path, f'[[faults.vehicle]]\nuav = "uav2"\nlink_drop_at = {drop:.1f}\n'
                  "link_drop_duration = 260.0\n", run_extra="handover_after = 8.0\n")
    session = RunSession(load_mission(path), out_root=tmp_path / "runs")
    s = asyncio.run(session.run())
    assert s["completed"], s["errors"]
    links = [e for e in s["links"] if e["uav"] == "uav2"]
    assert links and links[0]["event"] == "lost"
    uav2 = [so for so in sorties(s) if so["uav"] == "uav2"]
    assert uav2 and uav2[0].get("failed"), uav2  # cut off mid-chunk
    interrupted = uav2[0]["chunk"]
    rest = [so for so in sorties(s) if so["chunk"] == interrupted and so["uav"] != "uav2"]
    assert rest and rest[0]["start_layer"] == uav2[0]["end_layer"]  # resumed where it stopped
    assert rest[0]["start_layer"] > 0  # part of it was printed before the drop
    # uav2's planned top was printed by another UAV while uav2 was out
    top = next(p.chunk_id for p in planned.sorties if p.uav == "uav2" and p.chunk_id
               != interrupted)
    assert all(so["uav"] != "uav2" for so in sorties(s) if so["chunk"] == top)
    # the rest was re-optimised without uav2, and the flight followed the new plan
    assert s["replans"], "no re-plan"
    assert "uav2 out of the print" in s["replans"][0]["reason"]
    replanned = s["replans"][-1]  # after the hand-over: the rest of chunk 2 is in it
    assert interrupted in map(int, replanned["assignment"])
    assert "uav2" not in replanned["assignment"].values()
    last_uav = {c["chunk"]: c["sorties"][-1]["uav"] for c in s["chunks"]}
    assert {c: last_uav[int(c)] for c in replanned["assignment"]} == replanned["assignment"]
    _supports_first(session, s)
    _layers_once(session, s)
    assert s["min_separation_m"] is None or s["min_separation_m"] >= SEPARATION
