"""Live and replay show the same thing for the same moment: the plan's volumes and seed flags,
progress in one unit (layers of the chunk), and the link timeout of the mission, not a constant
of the replay. The live side is the runner's own view code on fake vehicles (runner_fakes); the
replay side reads a log the real RunLog wrote."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from runner_fakes import FakePath, airborne, fake_runner, flying_leg

from groundstation.fleet.run.runner import MissionRunner
from groundstation.recording.replay import open_replay
from groundstation.recording.run_log import RunLog
from groundstation.run_state import UavView, layer_progress


def test_progress_is_the_fraction_of_the_chunks_layers_flown() -> None:
    assert layer_progress(5, [4, 5, 6, 7]) == 0.25
    assert layer_progress(5, [4, 5, 6, 7], within=0.5) == 0.375
    assert layer_progress(7, [4, 5, 6, 7], within=3.0) == 1.0  # never past the chunk
    assert layer_progress(4, (4, 5, 6, 7)) == 0.0
    assert layer_progress(-1, [4, 5, 6, 7]) == 0.0  # on its way: nothing printed yet
    assert layer_progress(9, [4, 5]) == 0.0


def test_the_live_chunk_views_carry_the_plans_volume_and_seed_flag(
        tmp_path: Path, demo_mission_path: Path) -> None:
    log = RunLog(tmp_path / "run.mcap")
    base = fake_runner(demo_mission_path, tmp_path, log, [[-1.5, -1.5, 0.0], [1.5, -1.5, 0.0]])
    chunks = [dataclasses.replace(base.chunks[0], seed=True, volume_m3=0.0021),
              dataclasses.replace(base.chunks[1], depends_on=(0,))]
    r = MissionRunner(base.mission, chunks, tmp_path, log, [], lambda: None, 0.2)
    log.close()
    seed, other = r.state.chunks[0], r.state.chunks[1]
    assert seed.seed and seed.volume_m3 == 0.0021  # the plan's, not the slicer's material
    assert not other.seed and other.volume_m3 == chunks[1].material_m3  # no plan volume known


def test_the_live_progress_is_in_layers_as_in_replay(tmp_path: Path,
                                                     demo_mission_path: Path) -> None:
    log = RunLog(tmp_path / "run.mcap")
    r = fake_runner(demo_mission_path, tmp_path, log, [[0, 0, 1.0], [1.5, -1.5, 0.0]])
    log.close()
    u = r.uavs["uav1"]
    r.state.uavs["uav1"] = UavView("uav1")
    airborne(r, "uav1", flying_leg("print", FakePath([0, 0, 1.0], [1, 0, 1.0])), 0)
    u.pilot.layer = 2
    u.pilot.leg_progress = 0.9  # the leg's time: not what the views show
    u.link.move(dt=6.25)  # half way through layer 2 (5 to 7.5 s of the 10 s leg)
    r._update_view(u)
    view = r.state.uavs["uav1"]
    assert (view.chunk, view.layer, view.layers) == (0, 2, 4)
    assert view.progress == 0.625


def _log_with_a_gap(path: Path, link_timeout: str | None) -> None:
    log = RunLog(path)
    if link_timeout is not None:
        log.recorder.metadata("run", {"mission": "gap", "link_timeout": link_timeout})
    for t in np.arange(0.0, 10.0, 0.05):
        z = np.zeros(3)
        log.odometry("uav1", float(t), z, z, np.array([1.0, 0, 0, 0]), 0.0, 0.0, 0.0, z)
    log.event(12.5, "info", "runner", "still here")  # 2.5 s after the last sample
    log.event(14.0, "info", "runner", "later")  # 4 s after it
    log.close()


def test_replay_declares_a_link_lost_after_the_missions_link_timeout(tmp_path: Path) -> None:
    _log_with_a_gap(tmp_path / "run.mcap", "3.0")
    model = open_replay(tmp_path / "run.mcap")
    assert model.link_timeout == 3.0
    assert model.state_at(12.5).uavs["uav1"].link == "up"  # 2.5 s silent: within 3 s
    assert model.state_at(14.0).uavs["uav1"].link == "lost"


def test_a_log_without_the_timeout_uses_the_missions_default(tmp_path: Path) -> None:
    _log_with_a_gap(tmp_path / "run.mcap", None)
    model = open_replay(tmp_path / "run.mcap")
    assert model.link_timeout == 1.0
    assert model.state_at(12.5).uavs["uav1"].link == "lost"
