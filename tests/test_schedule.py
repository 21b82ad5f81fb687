"""Schedule simulation: dependencies, separation (with a slowed-down UAV), hand-over at layers."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import trimesh

from groundstation.errors import FleetError
from groundstation.fleet.scheduling.forecast import (
    ChunkWork,
    FleetUav,
    ScheduleSettings,
    Slowdown,
    check_dependencies,
    simulate,
)
from groundstation.fleet.scheduling.forecast_output import forecast_schedule, schedule_text
from groundstation.mission import load_mission
from groundstation.slicing import slice_chunk

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mission():
    m = load_mission(ROOT / "missions" / "quick_demo.toml")
    return dataclasses.replace(m, slicer=dataclasses.replace(m.slicer, layer_height=0.05,
                                                             layer_hover=0.0))


def box_chunk(mission, cid: int, centre: tuple[float, float], z0: float, z1: float,
              deps: tuple[int, ...] = (), size: float = 0.3) -> ChunkWork:
    mesh = trimesh.creation.box(extents=(size, size, z1 - z0))
    mesh.apply_translation((centre[0], centre[1], (z0 + z1) / 2))
    s = slice_chunk(mesh, mission, cid)
    return ChunkWork(cid, cid, deps, s.path, s.material_volume)


def uavs(n: int, load: float = 0.05, xs=(-4.0, 4.0, 0.0)) -> list[FleetUav]:
    return [FleetUav(f"u{i}", (xs[i], -3.0, 0.0), load, 1500.0) for i in range(n)]


FAST = ScheduleSettings(step=0.5, service_time=30.0, max_time=4000.0)


@pytest.fixture(scope="module")
def diamond(mission) -> list[ChunkWork]:
    # 0 and 1 far apart on the floor; 2 rests on 0; 3 rests on 1 and 2 (on top of 1)
    return [box_chunk(mission, 0, (-2.0, 0.0), 0.0, 0.15),
            box_chunk(mission, 1, (2.0, 0.0), 0.0, 0.15),
            box_chunk(mission, 2, (-2.0, 0.0), 0.15, 0.3, (0,)),
            box_chunk(mission, 3, (2.0, 0.0), 0.15, 0.3, (1, 2))]


def test_parallel_respects_dependencies_and_overlaps_independent_chunks(diamond) -> None:
    par = simulate(diamond, uavs(2), FAST)
    seq = simulate(diamond, uavs(2), dataclasses.replace(FAST, policy="sequential"))
    for s in (par, seq):
        assert check_dependencies(s, diamond) == []
        assert sorted(x.chunk_id for x in s.sorties) == [0, 1, 2, 3]
        assert s.min_separation() >= 1.0
    first = {x.chunk_id: x for x in par.sorties}
    assert first[1].start < first[0].end and first[0].start < first[1].end  # printed together
    assert first[3].start >= max(first[1].end, first[2].end)
    assert par.makespan < seq.makespan
    assert "expected makespan" in schedule_text(par)


def test_dependency_check_catches_a_violation(diamond) -> None:
    s = simulate(diamond, uavs(2), FAST)
    bad = [dataclasses.replace(c, depends_on=(3,)) if c.chunk_id == 0 else c for c in diamond]
    assert check_dependencies(s, bad)  # chunk 0 was printed before 3: reported


@pytest.fixture(scope="module")
def neighbours(mission) -> list[ChunkWork]:
    # two floor chunks 0.9 m apart: their paths come far closer than the separation
    return [box_chunk(mission, 0, (-0.45, 0.0), 0.0, 0.1),
            box_chunk(mission, 1, (0.45, 0.0), 0.0, 0.1)]


def test_without_deconfliction_neighbours_collide(neighbours) -> None:
    s = simulate(neighbours, uavs(2), dataclasses.replace(FAST, deconflict=False))
    assert s.min_separation() < 1.0  # the check below is not vacuous


@pytest.mark.parametrize("slow", [None, Slowdown("u0", 40.0, 400.0, 0.3),
                                  Slowdown("u1", 20.0, 300.0, 0.5)])
def test_live_wait_rule_keeps_separation_even_when_slowed(neighbours, slow) -> None:
    # the working-volume check is off so both sorties fly at once: only the live rule protects
    settings = dataclasses.replace(FAST, volume_check=False)
    s = simulate(neighbours, uavs(2), settings, [slow] if slow else [])
    assert s.min_separation() >= settings.separation
    assert sum(s.waits.values()) > 0
    assert sorted(x.chunk_id for x in s.sorties) == [0, 1]


@pytest.mark.parametrize("slow", [None, Slowdown("u0", 10.0, 200.0, 0.4),
                                  Slowdown("u1", 30.0, 300.0, 0.3)])
def test_forecast_check_never_runs_conflicting_chunks_together(neighbours, slow) -> None:
    s = simulate(neighbours, uavs(2), FAST, [slow] if slow else [])
    a, b = sorted(s.sorties, key=lambda x: x.start)
    assert b.start >= a.end  # never printed at the same time: they would always be too close
    assert s.min_separation() >= FAST.separation


def test_forecast_check_lets_far_chunks_overlap_and_a_slowdown_stays_safe(diamond) -> None:
    # chunks 0 and 1 are 4 m apart: printed together, even with one UAV slowed mid-print
    s = simulate(diamond, uavs(3), FAST, [Slowdown("u0", 30.0, 250.0, 0.3)])
    first = {x.chunk_id: x for x in s.sorties}
    assert first[1].start < first[0].end and first[0].start < first[1].end
    assert check_dependencies(s, diamond) == []
    assert s.min_separation() >= FAST.separation


def test_a_uav_back_with_enough_material_takes_the_next_chunk_without_service(diamond) -> None:
    s = simulate(diamond, uavs(1, load=1.0), FAST)
    assert s.services == []  # the load covers everything: never serviced
    small = simulate(diamond, uavs(1, load=max(c.material_m3 for c in diamond) * 1.01), FAST)
    assert len(small.services) >= 2  # a load per chunk: serviced when the next does not fit


def test_hand_over_resumes_at_the_right_layer(mission) -> None:
    big = box_chunk(mission, 0, (0.0, 0.0), 0.0, 0.4, size=0.4)
    layers = big.path.layers()
    load = big.material_m3 * 0.4  # each load holds less than half the chunk
    for n in (1, 2):
        s = simulate([big], uavs(n, load=load), FAST)
        sorties = sorted(s.sorties, key=lambda x: x.start)
        assert len(sorties) >= 3
        printed = [k for x in sorties for k in x.layers]
        assert printed == layers  # every layer once, in order: none twice, none skipped
        for a, b in zip(sorties, sorties[1:]):
            assert b.start_layer == a.end_layer and b.start >= a.end
            assert b.layers[0] == a.end_layer
        if n == 1:
            assert len(s.services) >= len(sorties) - 1  # the same UAV, after a service


def test_bad_inputs_are_user_errors(diamond) -> None:
    with pytest.raises(FleetError):
        simulate(diamond, [], FAST)
    with pytest.raises(FleetError, match="can carry"):
        simulate(diamond, uavs(1, load=1e-7), FAST)


def test_plan_folder_gets_table_and_gantt(tmp_path: Path) -> None:
    from groundstation.planning import plan_mission, write_plan_outputs

    m = load_mission(ROOT / "missions" / "quick_demo.toml")
    plan = write_plan_outputs(plan_mission(m), tmp_path)
    s = forecast_schedule(plan, m, tmp_path)
    rows = (tmp_path / "schedule.csv").read_text().splitlines()
    assert rows[0].startswith("chunk,uav,start_s,end_s")
    assert len(rows) == 1 + len(s.sorties) and len(s.sorties) >= len(plan.chunks)
    assert (tmp_path / "schedule.png").stat().st_size > 5000


def test_the_paper_mission_is_planned_with_its_schedule(tmp_path: Path) -> None:
    """``groundstation plan missions/paper_rectangle.toml`` used to end in a deconfliction
    deadlock of the forecast (exit 7): the live rule ran in sequential mode, which the flight
    never does. Every chunk must now be scheduled, after its supports."""
    from groundstation.cli import main

    out = tmp_path / "paper"
    assert main(["plan", str(ROOT / "missions" / "paper_rectangle.toml"), "--out", str(out),
                 "--quiet"]) == 0
    rows = (out / "schedule.csv").read_text().splitlines()[1:]
    plan_chunks = {int(r.split(",")[0]) for r in rows}
    assert plan_chunks == set(range(18))


def test_the_check_sees_a_uav_given_a_chunk_earlier_in_the_same_round(mission) -> None:
    """The pre-dispatch check of one sortie must not use another UAV's forecast from before
    that UAV was given its chunk in the same round: its old legs (the way home) would let
    through a neighbour's sortie that its new one meets (the pavilion: a printer stepped
    aside for 290 s)."""
    from groundstation.fleet.scheduling.forecast import ScheduleSimulation, _Leg

    chunks = [*[box_chunk(mission, i, (x, 0.0), 0.0, 0.1) for i, x in ((0, -0.45), (1, 0.45))],
              box_chunk(mission, 2, (6.0, 6.0), 0.0, 0.1)]
    sim = ScheduleSimulation(chunks, uavs(3), FAST)
    u0 = sim._by_name["u0"]  # on its way home from far away, free for the next chunk
    home = sim.space.corridor("u0", np.array([-6.0, 3.0, 1.0]), u0.base)
    u0.legs = [_Leg("home", home, home.duration, priority=-1.0)]
    layer = {c.chunk_id: c.path.layers()[0] for c in chunks}
    assert not sim._conflicts((2, layer[2], "u2"), [])  # u0's way home forecast on the way
    given = [(0, layer[0], "u0")]  # then u0 is given chunk 0, beside chunk 1
    assert sim._conflicts((1, layer[1], "u1"), given)
    assert not ScheduleSimulation(chunks, uavs(3), FAST)._conflicts((1, layer[1], "u1"), [])
