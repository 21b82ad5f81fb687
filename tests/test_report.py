"""``groundstation report``: every figure from a recorded log, and report.md linking them."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from test_replay_support import Truth, write_fixture_log

from groundstation.cli import main
from groundstation.recording.replay import open_replay
from groundstation.reporting import ReportError, write_run_report
from groundstation.reporting.figures import chunk_groups
from groundstation.reporting.metrics import chunk_records, tracking

PNG = b"\x89PNG\r\n\x1a\n"
FIGURES = {"fig4_paths_3d.png", "fig5_axes.png", "fig6_deposition_sequence.png",
           "tracking_error_histograms.png", "battery.png", "nmpc_solve_time.png"}


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Truth]:
    d = tmp_path_factory.mktemp("report")
    truth = write_fixture_log(d / "run.mcap", killed_copy=d / "killed.mcap", kill_after=60.0)
    return d / "run.mcap", d / "killed.mcap", truth


def test_cli_writes_every_figure_and_the_markdown(tmp_path: Path,
                                                 logs: tuple[Path, Path, Truth]) -> None:
    out = tmp_path / "rep"
    assert main(["report", str(logs[0]), "--out", str(out)]) == 0
    assert {p.name for p in out.glob("*.png")} == FIGURES
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == PNG and len(data) > 5000
    md = (out / "report.md").read_text()
    linked = set(re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md))
    assert linked == FIGURES
    assert "4 of 4 chunks printed" in md and "| 2 | C2 | done | uav1, uav2 |" in md


def test_report_numbers_come_from_the_log(logs: tuple[Path, Path, Truth]) -> None:
    model = open_replay(logs[0])
    truth = logs[2]
    records = {r.chunk: r for r in chunk_records(model)}
    assert records[2].uavs == ["uav1", "uav2"]
    assert records[0].end == pytest.approx(truth.ends[0])
    assert sum(r.markers for r in records.values()) == len(truth.marker_times)
    tr = tracking(model)
    assert len(tr.body) == len(tr.tip) > 0
    # the script lags the reference by 0.15 s of velocity plus a wobble of about 1 cm
    assert abs(tr.body[:, 2]).max() < 0.02 and abs(tr.body[:, :2]).max() < 0.06


def test_killed_log_still_reports(tmp_path: Path, logs: tuple[Path, Path, Truth]) -> None:
    model = open_replay(logs[1])
    res = write_run_report(model, tmp_path / "k")
    assert {p.name for p in res.figures.values()} == FIGURES
    assert "not closed" in res.markdown.read_text()


def test_bad_requests_are_user_errors(tmp_path: Path, logs: tuple[Path, Path, Truth]) -> None:
    model = open_replay(logs[0])
    with pytest.raises(ReportError, match="outside the log"):
        write_run_report(model, tmp_path / "a", window=(500.0, 600.0))
    with pytest.raises(ReportError, match="empty"):
        write_run_report(model, tmp_path / "b", window=(50.0, 40.0))
    with pytest.raises(ReportError, match="no UAV named"):
        write_run_report(model, tmp_path / "c", uav="uav9")
    assert main(["report", str(tmp_path / "missing.mcap")]) == 8


def test_chunk_groups() -> None:
    assert chunk_groups([0, 1, 2, 3, 4], 3) == [[0, 1, 2], [3, 4]]
    assert chunk_groups([], 3) == []


def test_report_scores_the_deposition_against_the_run_folders_gcode(
        tmp_path: Path, logs: tuple[Path, Path, Truth]) -> None:
    """With the G-code and the summary beside the log, the deviation figure is drawn and the
    markdown gives the coverage per chunk; the figures agree with the score of the markers."""
    import json
    import shutil

    from groundstation.reporting.deposition_figure import score_replay

    run = tmp_path / "run"
    (run / "slices").mkdir(parents=True)
    shutil.copyfile(logs[0], run / "run.mcap")
    # one straight bead per chunk along its box's x extent, at mid-height (mm in G-code)
    for cid, (lo, hi, _l, _d) in {0: ((-0.4, -0.2, 0.0), (0.0, 0.2, 0.1), 0, 0)}.items():
        z = 1000 * (lo[2] + hi[2]) / 2
        (run / "slices" / f"chunk_{cid:03d}.gcode").write_text(
            f"G21\nG90\nM83\nG0 X{1000 * lo[0]:.1f} Y0 Z{z:.1f}\n"
            f"G1 X{1000 * hi[0]:.1f} Y0 E10\n")
    (run / "summary.json").write_text(json.dumps({"deposition": {"bead_width_m": 0.1}}))
    out = tmp_path / "rep"
    assert main(["report", str(run / "run.mcap"), "--out", str(out)]) == 0
    data = (out / "deposition_deviation.png").read_bytes()
    assert data[:8] == PNG and len(data) > 5000
    md = (out / "report.md").read_text()
    assert "## Deposition against the G-code" in md and "| C0 |" in md
    assert "![deposition deviation](deposition_deviation.png)" in md
    score = score_replay(open_replay(run / "run.mcap"), run)
    assert score is not None and score.total.target_length_m == pytest.approx(0.4, rel=1e-6)
    assert f"Coverage {100 * score.total.coverage:.1f} %" in md
    # a chunk without G-code has no target: its coverage is not a number, shown as n/a
    assert score.chunks[1].target_length_m == 0.0 and "| C1 | n/a | 0.00 |" in md
