"""One report.md writer (reporting.markdown): the run's end writes it from the summary, and
``groundstation report`` from the log plus the summary.json of the run folder it sits in."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from test_replay_support import write_fixture_log

from groundstation.recording.replay import open_replay
from groundstation.reporting import write_run_report
from groundstation.reporting.markdown import render_report, write_report

SUMMARY = {
    "mission": "demo", "completed": False, "chunks_done": 3, "chunks_total": 4, "markers": 1200,
    "markers_off_chunk": {"off": 0}, "vehicle_time_s": 310.0, "wall_time_s": 70.0,
    "realtime_factor": 4.4, "makespan_s": 250.0, "errors": ["uav2: LINK LOST"],
    "nmpc_solve_time_s": {"median": 0.002, "p95": 0.004, "max": 0.01, "count": 5000},
    "tracking": {"uav": {"x": {"mean": 0.01, "p95": 0.02, "max": 0.03}},
                 "extruder_tip": {"x": {"mean": 0.02, "p95": 0.04, "max": 0.05}}},
    "chunks": [{"order": 0, "chunk": 0, "status": "done", "uav": ["uav1"], "start": 10.0,
                "end": 90.0, "layers": 4}],
    "uavs": {"uav1": {"odometry_received": 9000, "odometry_lost": 2, "odometry_rejected": 0,
                      "setpoints_sent": 6000, "markers": 1200, "solver_failures": 0,
                      "watchdog_trips": 0}},
}


def test_the_runs_own_report_has_its_outcome_tables_and_links(tmp_path: Path) -> None:
    md = write_report(tmp_path, "demo", SUMMARY).read_text()
    assert md.startswith("# Run report: demo\n")
    assert "**NOT completed**: 3 of 4 chunks printed" in md
    assert "- uav2: LINK LOST" in md
    assert "| UAV body | x | 1 cm | 2 cm | 3 cm |" in md  # tables: no log to take them from
    assert "| 0 | 0 | done | uav1 | 10 | 90 | 4 |" in md
    assert "| uav1 | 9000 | 2 | 0 | 6000 | 1200 | 0 | 0 |" in md


def test_with_the_logs_sections_the_summary_keeps_what_the_log_does_not_show() -> None:
    md = render_report("demo", SUMMARY, ["## The log", "", "log text"])
    assert "**NOT completed**" in md and "## Links and messages" in md and "log text" in md
    assert "| UAV body | x |" not in md and "| 0 | 0 | done |" not in md


def test_groundstation_report_adds_the_run_folders_summary(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    write_fixture_log(run / "run.mcap")
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copyfile(run / "run.mcap", alone / "run.mcap")
    (run / "summary.json").write_text(json.dumps(SUMMARY))
    with_summary = write_run_report(open_replay(run / "run.mcap"), tmp_path / "a")
    without = write_run_report(open_replay(alone / "run.mcap"), tmp_path / "b")
    a, b = with_summary.markdown.read_text(), without.markdown.read_text()
    assert "- uav2: LINK LOST" in a and "## Links and messages" in a
    assert "LINK LOST" not in b and "## Links and messages" not in b
    assert a.startswith("# Run report: ") and b.startswith("# Run report: ")
    assert "## Chunks" in a and "## Chunks" in b  # the log's chunk table, in both
