"""Replay model: the state at any time matches what the scripted mission did."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_replay_support import CHUNKS, Truth, write_fixture_log

from groundstation.errors import LogError
from groundstation.recording.replay import ReplayModel, open_replay
from groundstation.recording.run_log import RunLog
from groundstation.run_state import PreflightCheck


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Truth]:
    d = tmp_path_factory.mktemp("replay")
    truth = write_fixture_log(d / "run.mcap", killed_copy=d / "killed.mcap", kill_after=60.0)
    return d / "run.mcap", d / "killed.mcap", truth


@pytest.fixture(scope="module")
def model(logs: tuple[Path, Path, Truth]) -> ReplayModel:
    return open_replay(logs[0])


def test_time_base_and_chunk_starts(model: ReplayModel, logs: tuple[Path, Path, Truth]) -> None:
    truth = logs[2]
    assert model.complete and model.loss_note == "log complete"
    assert model.t_start == 0.0 and model.t_end == pytest.approx(truth.t_end)
    expected = sorted((t, c) for c, ts in truth.starts.items() for t in ts)
    assert model.chunk_starts() == [(pytest.approx(t), c) for t, c in expected]
    assert set(model.chunks) == set(CHUNKS)
    assert model.plan_tree is not None and model.plan_tree["plane"] == 0
    assert set(model.chunk_meshes) == set(CHUNKS)


def test_chunk_status_follows_the_lifecycle(model: ReplayModel,
                                            logs: tuple[Path, Path, Truth]) -> None:
    truth = logs[2]
    mid0 = (truth.starts[0][0] + truth.ends[0]) / 2
    st = model.state_at(mid0)
    assert st.chunks[0].status == "printing" and st.chunks[0].uav == "uav1"
    assert st.chunks[1].status == "pending"
    assert st.uavs["uav1"].chunk == 0 and 0 <= st.uavs["uav1"].layer <= 1
    after_interrupt = truth.interrupted[2] + 0.5
    st = model.state_at(after_interrupt)
    assert st.chunks[2].status == "interrupted" and st.chunks[2].uav is None
    assert st.chunks[0].status == st.chunks[1].status == "done"
    end = model.state_at(model.t_end)
    assert all(c.status == "done" for c in end.chunks.values())
    assert end.phase == "done" and end.chunks_done == len(CHUNKS)
    assert end.chunks[2].start == pytest.approx(truth.starts[2][0])


def test_markers_up_to_the_seek_time(model: ReplayModel, logs: tuple[Path, Path, Truth]) -> None:
    truth = logs[2]
    times = np.array(truth.marker_times)
    for t in (0.0, truth.starts[0][0] + 5.0, truth.ends[1], 90.0, model.t_end):
        st = model.state_at(t)
        assert st.markers == int(np.count_nonzero(times <= t))
        assert sum(len(p) for _, p in st.deposits) == st.markers
    # every marker is attributed to the chunk its UAV was printing
    counts = {c: int(np.count_nonzero(model.marker_chunk == c)) for c in CHUNKS}
    assert all(n > 0 for n in counts.values()) and -1 not in set(model.marker_chunk.tolist())
    uav2 = np.array(truth.marker_uav) == "uav2"
    assert np.count_nonzero(model.marker_uav == model.uav_names.index("uav2")) == uav2.sum()


def test_uav_rows_at_a_time(model: ReplayModel) -> None:
    st = model.state_at(30.0)
    u1, u2 = st.uavs["uav1"], st.uavs["uav2"]
    assert u1.link == "up" and u1.heartbeat_age < 0.2
    assert 0.0 < u1.battery < 1.0 and u1.voltage > 14.0 and u1.mode == "OFFBOARD"
    assert np.isfinite(u1.tracking_error) and u1.tracking_error < 0.1
    assert 0.2 < u1.solve_time_ms < 0.6
    assert u1.reference is not None and u1.position is not None
    assert u2.armed and u2.chunk == 1  # assigned at 27.5 s, flying to chunk 1
    early = model.state_at(0.05)
    assert early.uavs["uav2"].armed is False


def test_seeking_to_chunk_starts(model: ReplayModel) -> None:
    starts = [t for t, _ in model.chunk_starts()]
    assert model.next_chunk_start(0.0) == starts[0]
    assert model.next_chunk_start(starts[0]) == starts[1]
    assert model.previous_chunk_start(starts[2]) == starts[1]
    assert model.previous_chunk_start(starts[0]) is None
    assert model.next_chunk_start(starts[-1]) is None


def test_window_aligns_reference_and_measurement(model: ReplayModel) -> None:
    w = model.window("uav1", 10.0, 20.0)
    assert len(w.t) == pytest.approx(100, abs=2)
    assert np.all(np.linalg.norm(w.measured - w.reference, axis=1) < 0.1)
    assert w.extrude.any()


def test_preflight_checks_come_back_from_their_topic(model: ReplayModel) -> None:
    checks = model.preflight_at(model.t_end)
    assert set(checks) == {"uav1", "uav2"}
    assert [c.name for c in checks["uav1"]] == ["odometry", "battery", "on its base", "level"]
    assert all(c.passed for c in checks["uav2"])
    assert checks["uav1"][2].detail == "0.00 m from the pad"
    assert model.preflight_at(0.1) == {}
    assert model.state_at(model.t_end).preflight == checks  # the console reads the state


def test_preflight_checks_are_read_from_the_topic_not_from_the_event_text(tmp_path) -> None:
    log = RunLog(tmp_path / "run.mcap")
    log.preflight(0.5, "u9", [PreflightCheck("battery", False, "12%"),
                              PreflightCheck("level", True, "roll 0.00 pitch 0.00 rad")])
    log.event(0.6, "info", "runner", "u9 preflight battery: pass words that disagree")
    log.chunk_event(1.0, 0, "u9", "assigned")
    log.close()
    model = open_replay(tmp_path / "run.mcap")
    assert model.preflight_at(1.0) == {"u9": [("battery", False, "12%"),
                                              ("level", True, "roll 0.00 pitch 0.00 rad")]}


def test_killed_writer_log_opens_and_says_what_was_lost(logs: tuple[Path, Path, Truth]) -> None:
    _, killed, truth = logs
    m = open_replay(killed)
    assert not m.complete
    assert "not closed" in m.loss_note and f"{m.t_end:.1f} s" in m.loss_note
    assert m.t_end == pytest.approx(truth.killed_at, abs=0.2)
    st = m.state_at(m.t_end)
    assert st.phase == "log ends"
    assert st.chunks[0].status == "done"  # chunk 0 ended long before the kill
    assert st.markers == int(np.count_nonzero(np.array(truth.marker_times) <= m.t_end))


def test_torn_file_inside_a_chunk(tmp_path: Path, logs: tuple[Path, Path, Truth]) -> None:
    data = logs[0].read_bytes()
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(data[: len(data) * 2 // 3])
    m = open_replay(torn)
    assert not m.complete and m.t_end < logs[2].t_end
    assert "unreadable" in m.loss_note
    m.state_at(m.t_end / 2)


def test_not_a_log(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_text("hello")
    with pytest.raises(LogError, match="not an MCAP"):
        open_replay(bad)
    with pytest.raises(LogError, match="not found"):
        open_replay(tmp_path / "none.mcap")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(logs_magic())
    with pytest.raises(LogError, match="no messages"):
        open_replay(empty)


def logs_magic() -> bytes:
    return b"\x89MCAP0\r\n"
