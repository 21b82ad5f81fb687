"""The MCAP recorder and reader: round trip, bounded loss when the writer dies, bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from groundstation.errors import LogError
from groundstation.recording import McapRecorder, read_log
from groundstation.recording import foxglove as fx


class FakeClock:
    """Wall clock under the test's control (a mock is fine inside a unit test)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def write_some(rec: McapRecorder, clock: FakeClock, n: int, t0: int = 0) -> None:
    for i in range(n):
        t = (t0 + i) * 10_000_000
        rec.write_proto("/uav/a/pose", fx.pose_in_frame(t, [i, 0, 1], [1, 0, 0, 0]), t)
        rec.write_json("/uav/a/state", "aerial_print.UavState", {"i": t0 + i}, t)
        clock.now += 0.01


def test_round_trip_with_foxglove_schemas(tmp_path: Path) -> None:
    clock = FakeClock()
    path = tmp_path / "run.mcap"
    with McapRecorder(path, wall_clock=clock) as rec:
        write_some(rec, clock, 50)
        rec.write_proto("/deposition/cloud", fx.point_cloud(10**9, np.ones((7, 3))), 10**9)
        rec.write_proto("/deposition/markers",
                        fx.spheres(10**9, "m", np.zeros((3, 3)), 0.003, fx.color(0)), 10**9)
        rec.write_proto("/events", fx.log(10**9, "warning", "runner", "hello"), 10**9)
        rec.attach("mission.toml", "application/toml", b"name = 'x'")
        rec.metadata("run", {"mission": "x"})
    log = read_log(path)
    assert log.complete and log.loss_note() == "log complete"
    assert log.topics() == {
        "/uav/a/pose": "foxglove.PoseInFrame",
        "/uav/a/state": "aerial_print.UavState",
        "/deposition/cloud": "foxglove.PointCloud",
        "/deposition/markers": "foxglove.SceneUpdate",
        "/events": "foxglove.Log",
    }
    poses = log.on("/uav/a/pose")
    assert [p.payload.pose.position.x for p in poses] == list(range(50))
    assert log.on("/uav/a/state")[7].payload == {"i": 7}
    cloud = log.on("/deposition/cloud")[0].payload
    assert np.frombuffer(cloud.data, dtype=np.float32).reshape(-1, 3).shape == (7, 3)
    assert len(log.on("/deposition/markers")[0].payload.entities[0].spheres) == 3
    assert log.on("/events")[0].payload.message == "hello"
    assert log.attachments["mission.toml"] == b"name = 'x'"
    assert log.metadata["run"] == {"mission": "x"}


def test_killed_writer_loses_at_most_one_flush_interval(tmp_path: Path) -> None:
    clock = FakeClock()
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, flush_interval=1.0, wall_clock=clock)
    write_some(rec, clock, 300)  # 3 s of wall time: flushed at 1 s, 2 s, 3 s
    write_some(rec, clock, 20, t0=300)  # 0.2 s more, not yet flushed
    snapshot = path.read_bytes()  # what the disk holds if the process dies now
    rec.close()
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(snapshot)
    log = read_log(killed)
    assert not log.complete
    states = [m.payload["i"] for m in log.on("/uav/a/state")]
    assert states == list(range(len(states)))  # a prefix, nothing reordered or invented
    assert 300 - 100 <= len(states) <= 320  # at most about one flush interval lost
    assert "not closed" in log.loss_note()


def test_torn_last_chunk_is_reported(tmp_path: Path) -> None:
    clock = FakeClock()
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, flush_interval=0.5, wall_clock=clock)
    write_some(rec, clock, 200)
    rec.flush()
    data = path.read_bytes()
    rec.close()
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(data[: len(data) // 2])  # cut inside a chunk
    log = read_log(torn)
    assert not log.complete and log.bytes_unread > 0
    assert 0 < len(log.on("/uav/a/state")) < 200


def test_bad_files_give_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="not found"):
        read_log(tmp_path / "none.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not a log")
    with pytest.raises(LogError, match="not an MCAP file"):
        read_log(junk)


def test_topic_keeps_its_schema(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "r.mcap") as rec:
        rec.write_json("/x", "aerial_print.A", {"a": 1}, 0)
        with pytest.raises(ValueError, match="carries aerial_print.A"):
            rec.write_json("/x", "aerial_print.B", {"a": 1}, 0)


def test_write_after_close_is_an_error(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "r.mcap")
    rec.close()
    rec.close()
    with pytest.raises(LogError, match="closed"):
        rec.write_json("/x", "aerial_print.A", {}, 0)
