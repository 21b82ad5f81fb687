"""The runner's decisions with fake links and pilots on a fake vehicle clock (no emulator).

The runner is the fleet policy driven by real links; here the links are small fakes whose
odometry and status the test sets, so each decision is checked on its own: the live hold rule
and its deadlock cases, hand-over after ``run.handover_after`` while a link stays lost, an idle
UAV landing, service on the pad, and the default geofence. The recorder is the real one.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from runner_fakes import FakePath, airborne, fake_runner, flying_leg

from groundstation.fleet.flight.legs import Leg
from groundstation.fleet.run.live_deconfliction import VERDICT_KEPT
from groundstation.fleet.run.runner import MissionRunner
from groundstation.fleet.run.runtime import HELD_REPORT_AFTER
from groundstation.fleet.scheduling.allocation import Assignment, UavState
from groundstation.fleet.scheduling.policy import IDLE_HOVER_MAX, RUN_UP, STEP_ASIDE_AFTER
from groundstation.recording.run_log import RunLog


@pytest.fixture
def make_runner(tmp_path: Path, demo_mission_path: Path):
    """A runner over two square chunks with fake UAVs ``uav1``/``uav2`` at the given places."""
    logs: list[RunLog] = []

    def build(positions, allocation: str = "parallel", spacing: float = 3.0,
              **run_changes) -> MissionRunner:
        log = RunLog(tmp_path / f"run{len(logs)}.mcap")
        logs.append(log)
        return fake_runner(demo_mission_path, tmp_path, log, positions, allocation, spacing,
                           **run_changes)

    yield build
    for log in logs:
        log.close()


# -- the live rule ----------------------------------------------------------------------------
def test_the_uav_in_a_printing_ones_way_holds_the_printing_one_goes(make_runner) -> None:
    r = make_runner([[0, 0, 1.0], [2.0, 0, 1.0]])
    airborne(r, "uav1", flying_leg("print", FakePath([0, 0, 1.0], [1, 0, 1.0])), 0)
    # uav2 flies home through where uav1 prints
    airborne(r, "uav2", flying_leg("transit", FakePath([2.0, 0, 1.0], [-1.0, 0, 1.0])), None)
    acts = r.deconflict_step()
    assert acts["uav1"] == "go" and acts["uav2"] != "go"
    assert r.uavs["uav2"].pilot.held and not r.uavs["uav1"].pilot.held
    assert r.deconflict_holds == 1
    assert r.min_separation < 2.0


def test_a_uav_held_for_a_minute_is_reported_to_the_operator_once(make_runner) -> None:
    r = make_runner([[0, 0, 1.0], [2.0, 0, 1.0]])
    airborne(r, "uav1", flying_leg("print", FakePath([0, 0, 1.0], [1, 0, 1.0], 500.0)), 0)
    airborne(r, "uav2", flying_leg("transit", FakePath([2.0, 0, 1.0], [-1.0, 0, 1.0])), None)

    def reports() -> list[str]:
        return [text for _, _, text in r.state.events if "held" in text and "uav2" in text]

    r.deconflict_step()
    for u in r.uavs.values():
        u.link.move(dt=HELD_REPORT_AFTER - 1.0)
    r.deconflict_step()
    assert reports() == []
    for u in r.uavs.values():
        u.link.move(dt=2.0)
    r.deconflict_step()
    r.deconflict_step()
    assert len(reports()) == 1 and "transit" in reports()[0]


def test_two_uavs_in_each_others_way_are_not_held_for_ever(make_runner) -> None:
    # side by side 1.62 m apart, both flying parallel: each stretch stays as close as the
    # other stands now, so the rule alone holds both; the deadlock rule lets one go
    r = make_runner([[0, 0, 3.0], [1.62, 0, 3.0]])
    airborne(r, "uav1", flying_leg("transit", FakePath([0, 0, 3.0], [0, 1.2, 3.0], 2.0)), 0)
    airborne(r, "uav2", flying_leg("transit", FakePath([1.62, 0, 3.0], [1.62, 1.2, 3.0], 2.0)), 1)
    acts = r.deconflict_step()
    assert sorted(acts.values()) == ["go", "hold"]


def test_one_uav_above_another_moving_towards_it_one_backs_off(make_runner) -> None:
    # uav2 climbs out of its chunk towards uav1, which descends straight above it
    r = make_runner([[0, 0, 4.0], [0, 0, 1.9]])
    down = FakePath([0, 0, 5.0], [0, 0, 1.0], 8.0)  # started 2 s ago at 5 m: now at 4 m
    up = FakePath([0, 0, 1.4], [0, 0, 6.0], 9.2)  # started 1 s ago at 1.4 m: now at 1.9 m
    airborne(r, "uav1", flying_leg("transit", down, t0=-2.0), 0)
    airborne(r, "uav2", flying_leg("transit", up, t0=-1.0), None)
    acts = r.deconflict_step()
    assert sorted(acts.values()) == ["back", "hold"]
    backing = next(n for n, a in acts.items() if a == "back")
    assert r.uavs[backing].pilot.backing


def test_a_printer_stalled_in_another_printers_way_is_sent_aside(make_runner) -> None:
    # uav2 has just come down at the start of chunk 1, 1.4 m ahead of where uav1 prints
    # towards it; neither can go on and uav2 has no way back along its print
    r = make_runner([[0, 0, 1.0], [1.4, 0, 1.0]])
    airborne(r, "uav1", flying_leg("print", FakePath([0, 0, 1.0], [1.2, 0, 1.0], 20.0)), 0)
    airborne(r, "uav2", flying_leg("print", FakePath([1.4, 0, 1.0], [0.2, 0, 1.0], 5.0)), 1)
    acts = r.deconflict_step()
    assert "aside" not in acts.values() and not r.uavs["uav2"].step_aside
    for u in r.uavs.values():
        u.pilot.stalled_s = STEP_ASIDE_AFTER
    acts = r.deconflict_step()
    aside = [n for n, a in acts.items() if a == "aside"]
    assert len(aside) == 1 and r.uavs[aside[0]].step_aside and r.uavs[aside[0]].pilot.held
    # the lower-priority one (the shorter chain left) steps aside
    chains = {n: r.allocator.chain(r.uavs[n].record.current_chunk) for n in r.uavs}
    assert chains[aside[0]] == min(chains.values())


async def test_a_printer_sent_aside_climbs_over_its_pad_comes_back_and_prints_on(
        make_runner) -> None:
    r = make_runner([[0, 0, 1.0], [6.0, 0, 1.0]])
    u = r.uavs["uav1"]
    u.airborne = True
    path = r.chunks[0].path  # 10 s, four layers
    printing = asyncio.create_task(r._print_leg(u, Assignment("uav1", 0, 0), path,
                                                Leg("print", path, chunk_id=0)))
    await asyncio.sleep(0.05)
    u.link.move([0.6, 0, 1.0], dt=6.0)
    u.step_aside = True  # the live rule's "aside"
    leg = await asyncio.wait_for(printing, 5.0)
    assert leg.suspended_at == pytest.approx(6.0) and not u.step_aside
    resumed = await asyncio.wait_for(r._step_aside(u, Assignment("uav1", 0, 0), path, leg), 5.0)
    up, back = u.pilot.flown[-2:]
    assert [up.meta["aside"], back.meta["aside"]] == ["up", "back"]
    top = r._transit_altitude(u)
    assert np.allclose(up.path.points[1], [0.6, 0, top])  # straight up
    assert np.allclose(up.path.end_position, [*u.base[:2], top])  # then over its pad
    assert r.step_asides[-1]["waited_s"] == 0.0  # nobody near: it came straight back
    assert np.allclose(back.path.end_position, path.sample(np.array([6.0 - RUN_UP]))[0][0])
    assert resumed.start_s == pytest.approx(6.0 - RUN_UP)
    assert resumed.extrude_from == pytest.approx(6.0)
    texts = [text for _, _, text in r.state.events]
    assert any("stepped aside" in t for t in texts) and any("resumed" in t for t in texts)


async def test_a_printer_aside_with_its_battery_low_hands_the_layer_back(make_runner) -> None:
    r = make_runner([[0, 0, 1.0], [6.0, 0, 1.0]])
    u = r.uavs["uav1"]
    path = r.chunks[0].path
    leg = Leg("print", path, chunk_id=0, suspended_at=6.0)
    u.link.status.battery_fraction = 0.5 * r.mission.run.battery_reserve
    assert await r._step_aside(u, Assignment("uav1", 0, 0), path, leg) is None
    assert leg.interrupted_at_layer == path.layer_at(6.0)  # the layer in progress goes back
    assert u.pilot.flown == []  # it did not climb: the sortie ends, it goes home


async def _aside_beside_a_printing_neighbour(make_runner):
    """uav1 steps aside 6 s into its print while uav2 prints where uav1 would come back to;
    returns the runner, uav1's print leg and its step aside, uav1 waiting over its pad."""
    r = make_runner([[0, 0, 1.0], [0.8, 0, 1.0]], spacing=0.0)
    r.uavs["uav1"].airborne = True
    path = r.chunks[0].path
    airborne(r, "uav2", flying_leg("print", FakePath([0.8, 0, 1.0], [0.8, 1.0, 1.0], 60.0)), 1)
    leg = Leg("print", path, chunk_id=0, suspended_at=6.0)
    aside = asyncio.create_task(r._step_aside(r.uavs["uav1"], Assignment("uav1", 0, 0), path,
                                              leg))
    await asyncio.sleep(0.6)
    return r, leg, aside


async def test_a_printer_aside_waits_over_its_pad_until_its_neighbour_has_gone(
        make_runner) -> None:
    # uav1 hovers over its pad until uav2 is down on its own pad, then flies back, prints on
    r, leg, aside = await _aside_beside_a_printing_neighbour(make_runner)
    u = r.uavs["uav1"]
    assert not aside.done() and [f.meta["aside"] for f in u.pilot.flown] == ["up"]
    r.uavs["uav2"].airborne = False  # landed
    for o in r.uavs.values():
        o.link.move(dt=30.0)
    resumed = await asyncio.wait_for(aside, 5.0)
    assert [f.meta["aside"] for f in u.pilot.flown] == ["up", "back"]
    assert resumed.start_s == pytest.approx(6.0 - RUN_UP)
    assert r.step_asides[-1]["waited_s"] >= 30.0


async def test_a_printer_waiting_aside_hands_the_layer_back_when_recalled(make_runner) -> None:
    r, leg, aside = await _aside_beside_a_printing_neighbour(make_runner)
    u = r.uavs["uav1"]
    u.recall = True
    assert await asyncio.wait_for(aside, 5.0) is None
    assert leg.interrupted_at_layer == r.chunks[0].path.layer_at(6.0)
    assert [f.meta["aside"] for f in u.pilot.flown] == ["up"]  # it never came back


async def test_a_uav_given_a_chunk_on_its_way_home_flies_there_from_where_it_is(
        make_runner) -> None:
    """As the forecast's UAV sent straight on: the way home ends where the UAV is, no
    landing and no detour over its pad (each such hop took 40 s longer on the pavilion)."""
    r = make_runner([[0.2, 0.0, 1.5], [3.0, -1.5, 0.0]])
    u = r.uavs["uav1"]
    u.airborne, u.record.state = True, UavState.IDLE  # its chunk printed, free for the next
    flown = u.pilot.fly
    home = asyncio.Event()

    async def fly(leg: Leg) -> Leg:  # the way home lasts until the UAV is called away
        if leg.kind == "transit" and leg.chunk_id is None:
            u.pilot.leg, leg.t0 = leg, u.link.latest.t
            await home.wait()
            return leg
        return await flown(leg)

    def suspend_leg() -> bool:
        home.set()
        return True

    u.pilot.fly, u.pilot.suspend_leg = fly, suspend_leg
    homing = asyncio.create_task(r._after_sortie(u))
    await asyncio.sleep(0.05)
    assert not homing.done()
    [a] = r.allocator.assign([u.record])
    assert a.chunk_id == 0 and u.record.state is UavState.PRINTING
    # what the others' checks see of it: the way out from here, not the rest of the way home
    way, _, end = r._flying_pieces(u)[0]
    start = r.chunks[0].path.sample(np.array([0.0]))[0][0]
    np.testing.assert_allclose(way.sample(np.array([end]))[0][0], start)
    sortie = asyncio.create_task(r._sortie(u, a, homing))
    await asyncio.sleep(0.05)
    assert homing.done() and homing.exception() is None
    assert "land" not in u.link.commands
    out = next(leg for leg in u.pilot.flown if leg.kind == "transit")
    assert out.chunk_id == 0  # the way out to the chunk, from where the way home ended
    np.testing.assert_allclose(out.path.sample(np.array([0.0]))[0][0], [0.2, 0.0, 1.5])
    u.pilot.finish()
    await asyncio.wait_for(sortie, 5.0)


def test_the_checks_see_a_uav_between_two_legs(make_runner) -> None:
    """Between the end of a print and the first sample of its way home, and before the first
    sample of any leg, a UAV is still somewhere: the checks see it, whichever task the event
    loop runs first (two runs of the quick demo gave a chunk out 14 s apart)."""
    r = make_runner([[1.0, 0.0, 1.0], [3.0, -1.5, 0.0]])
    u = r.uavs["uav1"]
    u.airborne, u.record.state = True, UavState.IDLE
    u.pilot.leg = flying_leg("print", FakePath([0, 0, 1.0], [1, 0, 1.0]), t0=-30.0)
    done = r._flying_pieces(u)  # printed, its chunk no longer current: home from here
    assert len(done) == 2 and done[0][1] == done[0][2]
    way, _, end = done[1]
    np.testing.assert_allclose(way.sample(np.array([0.0]))[0][0], [1.0, 0.0, 1.0])
    np.testing.assert_allclose(way.sample(np.array([end]))[0][0][:2], u.base[:2])
    u.pilot.leg = Leg("transit", way)  # handed to the pilot, not begun: flown from its start
    [(path, start, _)] = r._flying_pieces(u)
    assert path is way and start == 0.0


def test_sequential_mode_holds_nobody(make_runner) -> None:
    r = make_runner([[0, 0, 1.0], [0.5, 0, 1.0]], allocation="sequential")
    airborne(r, "uav1", flying_leg("print", FakePath([0, 0, 1.0], [1, 0, 1.0])), 0)
    airborne(r, "uav2", flying_leg("transit", FakePath([0.5, 0, 1.0], [-1, 0, 1.0])), None)
    assert set(r.deconflict_step().values()) == {"go"}


# -- the check before dispatch, the ETA -----------------------------------------------------
def test_a_sortie_over_a_chunk_being_printed_is_refused_one_far_away_is_not(make_runner) -> None:
    r = make_runner([[0, 0, 1.0], [1.5, -1.5, 0.0]], spacing=0.0)  # both chunks in one place
    airborne(r, "uav1", flying_leg("print", r.chunks[0].path), 0)
    assert r._conflicts((1, 0, "uav2"), [(0, 0, "uav1")])
    far = make_runner([[0, 0, 1.0], [30.0, -1.5, 0.0]], spacing=30.0)
    airborne(far, "uav1", flying_leg("print", far.chunks[0].path), 0)
    far.uavs["uav2"].base = np.array([30.0, -1.5, 0.0])
    assert not far._conflicts((1, 0, "uav2"), [(0, 0, "uav1")])


def test_a_refused_sortie_is_asked_again_after_half_a_dispatch_period_of_vehicle_time(
        make_runner) -> None:
    # the verdict cache counts vehicle time: a sortie refused a moment ago goes out as soon
    # as the next dispatch round finds the way clear, at any emulator speed (a cache of one
    # second of wall time held it 20 s of vehicle time at 20x)
    r = make_runner([[0, 0, 1.0], [1.5, -1.5, 0.0]], spacing=0.0)
    airborne(r, "uav1", flying_leg("print", r.chunks[0].path), 0)
    assert r._conflicts((1, 0, "uav2"), [])
    gone = FakePath([30.0, 0, 5.0], [31.0, 0, 5.0])
    airborne(r, "uav1", flying_leg("transit", gone, t0=0.0), None)  # uav1 far away now
    for u in r.uavs.values():
        u.link.move(dt=0.5 * VERDICT_KEPT)
    assert r._conflicts((1, 0, "uav2"), [])  # the same round: the verdict stands
    for u in r.uavs.values():
        u.link.move(dt=0.5 * VERDICT_KEPT + 0.01)
    assert not r._conflicts((1, 0, "uav2"), [])  # the next round asks again


def test_a_uav_given_a_chunk_in_the_same_round_counts_before_it_flies(make_runner) -> None:
    r = make_runner([[-1.5, -1.5, 0.0], [1.5, -1.5, 0.0]], spacing=0.0)
    assert not r._conflicts((1, 0, "uav2"), [])  # uav1 on its pad, given nothing
    assert r._conflicts((1, 0, "uav2"), [(0, 0, "uav1")])  # uav1 about to print there


def test_the_uav_nearer_the_chunk_has_the_smaller_eta(make_runner) -> None:
    r = make_runner([[3.0, 0, 1.0], [-6.0, 0, 0.0]])
    job = r.allocator.jobs[1]  # at x = 3 m
    assert r._eta(r.uavs["uav1"].record, job) < r._eta(r.uavs["uav2"].record, job)


# -- hand-over, idle landing, service ---------------------------------------------------------
async def test_a_lost_uavs_chunk_is_handed_over_after_handover_after_of_vehicle_time(
        make_runner) -> None:
    r = make_runner([[0, 0, 1.0], [5.0, 0, 1.0]], handover_after=30.0)
    lost, other = r.uavs["uav1"], r.uavs["uav2"]
    job = r.allocator.jobs[0]
    job.assigned_to = "uav1"  # held for the lost UAV
    lost.link_lost = True
    waiting = asyncio.create_task(r._await_link(lost, 0))
    await asyncio.sleep(0.15)
    other.link.move(dt=20.0)  # 20 s of vehicle time: still kept for uav1
    await asyncio.sleep(0.15)
    assert job.assigned_to == "uav1"
    other.link.move(dt=11.0)  # 31 s: handed over, while uav1 is still lost
    await asyncio.sleep(0.15)
    assert job.assigned_to is None and lost.link_lost
    lost.link_lost = False
    lost.link.move(dt=2.0)
    await asyncio.wait_for(waiting, 5.0)


async def test_an_idle_uav_hovering_too_long_lands(make_runner) -> None:
    r = make_runner([[-1.5, -1.5, 1.0], [1.5, -1.5, 0.0]])
    u = r.uavs["uav1"]
    u.airborne, u.record.state, u.idle_since = True, UavState.IDLE, 0.0
    u.link.move(dt=IDLE_HOVER_MAX - 1.0)
    r._park_idle_hoverers()
    assert u.task is None  # not yet
    u.link.move(dt=2.0)
    r._park_idle_hoverers()
    assert u.task is not None and u.record.state is UavState.RETURNING
    await asyncio.wait_for(u.task, 5.0)
    assert "land" in u.link.commands or u.pilot.stopped
    assert not u.airborne


async def test_a_spent_uav_on_its_pad_is_serviced_a_fresh_one_is_not(make_runner) -> None:
    r = make_runner([[-1.5, -1.5, 0.0], [1.5, -1.5, 0.0]])
    spent, fresh = r.uavs["uav1"], r.uavs["uav2"]
    spent.link.status.battery_fraction = 0.255  # a 10 s chunk would end below the reserve
    r._refresh_records()
    r._service_idle_on_pads()
    assert spent.record.state is UavState.SERVICING and spent.task is not None
    assert fresh.record.state is UavState.IDLE and fresh.task is None
    spent.task.cancel()


def test_the_default_geofence_holds_pads_structure_and_every_transit_altitude(make_runner
                                                                              ) -> None:
    r = make_runner([[-1.5, -1.5, 0.0], [1.5, -1.5, 0.0]])
    lo, hi = r.geofence
    margin = r.mission.run.geofence_margin
    for u in r.uavs.values():
        assert np.all(u.base >= lo) and np.all(u.base <= hi)
    assert hi[0] >= 4.0 + margin - 1e-9  # the second chunk reaches x = 4 m
    top = max(r._transit_altitude(u) for u in r.uavs.values())
    assert hi[2] > top  # a UAV at its transit altitude is inside
    assert lo[2] < 0.0
