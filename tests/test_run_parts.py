"""Unit tests of the runner's parts (groundstation.fleet.run.*): the pure decisions each part
takes, and the operator commands, link monitor, geofence and hand-back on a runner whose
vehicles are fakes (runner_fakes) on a clock the test moves. No emulator, no network."""

from __future__ import annotations

import asyncio
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from runner_fakes import FakePath, airborne, fake_runner, flying_leg

from groundstation.fleet.run.allocation_loop import fleet_stuck, measured_drain
from groundstation.fleet.run.connect import preflight_verdicts
from groundstation.fleet.run.monitor import behind_the_clock, stall_excused_from
from groundstation.fleet.run.recovery import may_fly_again, resumes_at_layer_in_progress
from groundstation.fleet.run.runtime import EMULATOR_STALL_MAX, MAX_SORTIE_FAILURES
from groundstation.fleet.scheduling.allocation import UavState
from groundstation.recording.run_log import RunLog

BASE = np.array([1.5, -1.5, 0.0])


def odometry(position=BASE, roll: float = 0.0, pitch: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(position=np.asarray(position, float), roll=roll, pitch=pitch)


def verdicts(od, battery: float = 0.9, reserve: float = 0.25) -> dict[str, bool]:
    checks = preflight_verdicts(od, SimpleNamespace(battery_fraction=battery), BASE, reserve)
    return {c.name: c.passed for c in checks}


# -- preflight ---------------------------------------------------------------------------------
def test_a_uav_level_on_its_pad_with_a_charged_pack_passes_every_check() -> None:
    assert verdicts(odometry()) == {"odometry": True, "battery": True, "on its base": True,
                                    "level": True}


def test_each_preflight_check_fails_on_its_own_fault() -> None:
    assert verdicts(odometry(), battery=0.34) == {"odometry": True, "battery": False,
                                                  "on its base": True, "level": True}
    assert not verdicts(odometry(), battery=float("nan"))["battery"]
    assert not verdicts(odometry(BASE + [0.6, 0, 0]))["on its base"]
    assert verdicts(odometry(BASE + [0.3, 0.3, 0]))["on its base"]  # 0.42 m: still on it
    assert not verdicts(odometry(pitch=0.15))["level"]
    # no odometry at all: the checks that need a position are not taken, the run stops
    assert verdicts(None) == {"odometry": False, "battery": True}


def test_a_preflight_check_reads_as_a_name_verdict_detail_triple() -> None:
    name, passed, detail = preflight_verdicts(odometry(BASE + [0.6, 0, 0]),
                                              SimpleNamespace(battery_fraction=0.9), BASE,
                                              0.25)[2]
    assert (name, passed, detail) == ("on its base", False, "0.60 m from the pad")


# -- link monitor ------------------------------------------------------------------------------
def test_silence_of_every_emulated_vehicle_at_once_is_excused_for_a_while() -> None:
    now = 100.0
    assert stall_excused_from(now, [99.9, 99.95], 0.75) == 0.0  # both heard: no excuse
    assert stall_excused_from(now, [97.0], 0.75) == 0.0  # one vehicle: its link is lost
    assert stall_excused_from(now, [97.0, 99.9], 0.75) == 0.0  # one still heard
    # both silent 2 s: counted from now, until EMULATOR_STALL_MAX after the last was heard
    assert stall_excused_from(now, [97.0, 98.0], 0.75) == now
    late = 98.0 + EMULATOR_STALL_MAX + 1.0
    assert stall_excused_from(late, [97.0, 98.0], 0.75) == 98.0 + EMULATOR_STALL_MAX


def test_in_lockstep_a_silent_vehicle_is_measured_behind_the_others_clock() -> None:
    assert behind_the_clock(40.0, []) is None  # alone: no shared clock to read, the wall rule
    assert behind_the_clock(40.0, [40.02, 39.99]) == pytest.approx(0.02)  # streaming together
    assert behind_the_clock(35.0, [43.0, 36.0]) == pytest.approx(8.0)  # 8 s behind the newest


# -- allocation loop ---------------------------------------------------------------------------
def test_the_fleet_is_stuck_only_when_nobody_can_come_back() -> None:
    assert fleet_stuck([(UavState.INACTIVE, False), (UavState.IDLE, True)])
    assert not fleet_stuck([(UavState.INACTIVE, False), (UavState.SERVICING, False)])
    assert not fleet_stuck([(UavState.INACTIVE, False), (UavState.IDLE, False)])
    assert not fleet_stuck([(UavState.PRINTING, False)])


def test_the_battery_drain_is_measured_only_after_a_minute_aloft_and_a_percent_used() -> None:
    assert measured_drain(30.0, 0.05) is None
    assert measured_drain(120.0, 0.005) is None
    assert measured_drain(120.0, 0.1) == pytest.approx(0.1 / 120.0)


# -- recovery ----------------------------------------------------------------------------------
def test_a_failed_uav_flies_again_only_when_down_linked_inside_and_not_failing_often() -> None:
    assert may_fly_again(armed=False, link_lost=False, breached=False, failures=1)
    assert not may_fly_again(armed=True, link_lost=False, breached=False, failures=1)
    assert not may_fly_again(armed=False, link_lost=True, breached=False, failures=1)
    assert not may_fly_again(armed=False, link_lost=False, breached=True, failures=1)
    assert not may_fly_again(armed=False, link_lost=False, breached=False,
                             failures=MAX_SORTIE_FAILURES)


def test_a_failed_chunk_resumes_at_the_layer_in_progress_only_past_the_sorties_start() -> None:
    layers = [3, 4, 5, 6, 7]
    assert not resumes_at_layer_in_progress(-1, layers, 3)  # print leg not started
    assert not resumes_at_layer_in_progress(3, layers, 3)  # nothing printed yet
    assert resumes_at_layer_in_progress(5, layers, 3)
    assert not resumes_at_layer_in_progress(5, layers, 6)  # handed at 6 already
    assert not resumes_at_layer_in_progress(9, layers, 3)  # not one of the chunk's


# -- the runner with fake vehicles -------------------------------------------------------------
@pytest.fixture
def runner(tmp_path: Path, demo_mission_path: Path):
    log = RunLog(tmp_path / "run.mcap")
    yield fake_runner(demo_mission_path, tmp_path, log, [[-1.5, -1.5, 0.0], [1.5, -1.5, 0.0]])
    log.close()


def texts(r) -> list[str]:
    return [text for _, _, text in r.state.events]


def test_pause_resume_and_recall_are_flags_the_sorties_read(runner) -> None:
    u = runner.uavs["uav1"]
    runner.pause("uav1")
    assert u.paused and not runner.uavs["uav2"].paused
    runner.resume("uav1")
    assert not u.paused and runner._changed.is_set()
    airborne(runner, "uav1", flying_leg("print", FakePath([0, 0, 1.0], [1, 0, 1.0])), 0)
    runner.return_to_base("uav1")
    assert u.recall and u.pilot.leg.stop_at_layer_end  # it ends the layer, then comes home
    assert texts(runner)[-3:] == ["uav1: paused (no new chunks)", "uav1: resumed",
                                  "uav1: return to base requested"]


def test_a_stop_request_is_logged_once_and_wakes_the_loop(runner) -> None:
    runner.request_stop("operator")
    runner.request_stop("operator")
    assert runner._stop.is_set() and runner._changed.is_set()
    assert sum("operator: extruders off" in t for t in texts(runner)) == 1


def test_a_link_lost_on_the_pad_takes_the_uav_out_until_it_is_back(runner) -> None:
    u = runner.uavs["uav1"]
    runner._on_link_lost(u, 1.2)
    assert u.link_lost and u.parked_lost and u.record.state is UavState.INACTIVE
    assert u.link.status.extruder_on is None  # unknown until it reports again
    assert runner.link_events[-1]["event"] == "lost"
    u.link.move(dt=3.0)
    runner._on_link_back(u, u.lost_wall + 1.0)
    assert not u.link_lost and not u.parked_lost and u.record.state is UavState.IDLE
    back = runner.link_events[-1]
    assert back["event"] == "recovered" and back["silent_vehicle_s"] == pytest.approx(3.0)


async def test_a_uav_outside_the_geofence_is_recovered(runner) -> None:
    u = runner.uavs["uav1"]
    airborne(runner, "uav1", flying_leg("transit", FakePath([0, 0, 1.0], [1, 0, 1.0])), None)
    runner._check_geofence(u)
    assert not u.breach and u.task is None  # inside
    lo, hi = runner.geofence
    u.link.move(position=[hi[0] + 0.5, 0.0, 1.0])
    runner._check_geofence(u)
    assert u.breach and u.task is not None and u.task.get_name() == "recover-uav1"
    u.task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await u.task


def test_a_broken_sortie_hands_its_chunk_back_at_the_layer_in_progress(runner) -> None:
    u = runner.uavs["uav1"]
    job = runner.allocator.jobs[0]
    job.assigned_to = "uav1"
    airborne(runner, "uav1", flying_leg("print", runner.chunks[0].path), 0)
    u.pilot.layer = 2
    assert runner._give_back(u) is None
    assert job.assigned_to is None and job.next_layer == 2 and not job.done
    assert job.material_m3 == pytest.approx(runner.chunks[0].material_m3 / 2)
    assert runner.state.chunks[0].status == "interrupted" and u.record.current_chunk is None


def test_a_lost_uavs_chunk_is_kept_for_it(runner) -> None:
    u = runner.uavs["uav1"]
    job = runner.allocator.jobs[0]
    airborne(runner, "uav1", flying_leg("transit", FakePath([0, 0, 1.0], [1, 0, 1.0])), 0)
    job.assigned_to = "uav1"
    assert runner._give_back(u, hold=True) == 0
    assert job.assigned_to == "uav1" and job.next_layer == 0  # nothing printed: from its start
    runner._release(0, "handed over")
    assert job.assigned_to is None


def test_the_runner_is_the_consoles_run_control(runner) -> None:
    """The console drives a run only through RunControl (no getattr): the runner offers every
    member of it (mypy checks the signatures where the console is given its session)."""
    from groundstation.run_control import RunControl

    assert isinstance(runner, RunControl)
    assert runner.vehicles() == ["uav1", "uav2"]


async def test_the_preflight_checks_go_to_the_state_and_their_own_log_topic(
        tmp_path: Path, demo_mission_path: Path) -> None:
    from groundstation.recording.replay import open_replay

    log = RunLog(tmp_path / "run.mcap")
    r = fake_runner(demo_mission_path, tmp_path, log, [[-1.5, -1.5, 0.0], [1.5, -1.2, 0.0]])
    r.uavs["uav2"].link.status.battery_fraction = 0.3  # below the reserve + 10 %
    with pytest.raises(Exception, match="preflight failed: uav2: battery 30%"):
        await r._preflight()
    log.chunk_event(1.0, 0, "uav1", "assigned")
    log.close()
    assert [c.passed for c in r.state.preflight["uav1"]] == [True] * 4
    assert [c.name for c in r.state.preflight["uav2"] if not c.passed] == ["battery"]
    replayed = open_replay(tmp_path / "run.mcap").preflight_at(1.0)
    assert replayed == r.state.preflight
