"""Chains of resumes, a run still flying, and the slicer check (no flight: real plans, slices,
logs and runners, with the printing of a chunk written to the log as a sortie writes it).

Before, a resumed run did not log the chunks it inherited, so resuming it printed them again;
a run still flying could be resumed (two ground stations printing the same chunks); and a
renamed mission file skipped the [slicer] check.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from demo_mission import write_demo

from groundstation.errors import MissionError
from groundstation.fleet.link.estop_marker import write_live
from groundstation.fleet.run.resume import resume_point
from groundstation.fleet.run.runner import MissionRunner, PreparedChunk
from groundstation.mission import load_mission
from groundstation.recording import read_log
from groundstation.recording.run_log import RunLog
from groundstation.session import RunSession, prepare


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[PreparedChunk], Path]:
    """The quick demo planned and sliced once (mission file, chunks, runs folder)."""
    folder = tmp_path_factory.mktemp("resume_chain")
    path = write_demo(folder, name="demo.toml")
    out = folder / "runs"
    session = RunSession(load_mission(path), out_root=out)
    session.prepared = prepare(session.mission, out)
    chunks = [session._prepared_chunk(PreparedChunk, s) for s in session.prepared.slices.slices]
    return path, chunks, out


def _run(path: Path, chunks: list[PreparedChunk], out: Path, name: str,
         resume_from: Path | None, prints: int, interrupt_at: int | None = None
         ) -> tuple[Path, list[int]]:
    """One run that resumes ``resume_from``, prints its next ``prints`` chunks (then, with
    ``interrupt_at``, stops the next one at that layer) and ends. Returns its folder and the
    chunks it printed."""
    mission = load_mission(path)
    run_dir = out / name
    session = RunSession(mission, out_root=out)
    session.run_dir = run_dir
    session.prepared = prepare(mission, out)
    shutil.copytree(session.prepared.plan_dir, run_dir / "plan", dirs_exist_ok=True)
    resume = resume_point(resume_from, mission) if resume_from is not None else None
    log = RunLog(run_dir / "run.mcap")
    session._record_static(log, chunks)
    runner = MissionRunner(mission, chunks, run_dir, log, ["udpin://127.0.0.1:1"] * 2,
                           lambda: None, max(c.top_z for c in chunks), resume=resume)
    printed = []
    t = 10.0
    for _ in range(prints):
        job = runner.allocator.pending()[0]
        start = job.next_layer
        log.chunk_event(t, job.chunk_id, "uav1", "started", start)
        log.chunk_event(t + 5.0, job.chunk_id, "uav1", "done")
        runner.allocator.complete(job.chunk_id)
        printed.append(job.chunk_id)
        t += 10.0
    if interrupt_at is not None:
        job = runner.allocator.pending()[0]
        log.chunk_event(t, job.chunk_id, "uav2", "started", job.next_layer)
        log.chunk_event(t + 5.0, job.chunk_id, "uav2", "interrupted", interrupt_at)
        printed.append(job.chunk_id)
    log.close()
    return run_dir, printed


def test_a_chain_of_three_resumes_prints_every_chunk_exactly_once(demo) -> None:
    path, chunks, out = demo
    assert len(chunks) == 4
    a, by_a = _run(path, chunks, out, "a", None, prints=1, interrupt_at=2)
    b, by_b = _run(path, chunks, out, "b", a, prints=0)  # killed before it printed anything
    interrupted = by_a[1]
    c_resume = resume_point(b, load_mission(path))
    assert c_resume.done == frozenset({by_a[0]})
    assert c_resume.next_layer == {interrupted: 2}  # carried through b
    c, by_c = _run(path, chunks, out, "c", b, prints=1)
    d, by_d = _run(path, chunks, out, "d", c, prints=2)
    finished = [by_a[0], *by_b, *by_c, *by_d]
    assert sorted(finished) == sorted(ch.chunk_id for ch in chunks)  # each exactly once
    # the interrupted chunk went on at its layer, in whichever run finished it
    starts = [m.payload for run in (c, d) for m in read_log(run / "run.mcap").on(
        "/chunks/lifecycle") if m.payload["event"] == "started"
        and m.payload["chunk"] == interrupted]
    assert [e["layer"] for e in starts] == [2]
    # the inherited chunks are in the resumed logs, marked as inherited
    events = [m.payload for m in read_log(d / "run.mcap").on("/chunks/lifecycle")]
    assert {(e["chunk"], e["event"]) for e in events if e["uav"] == "earlier run"} == {
        (by_a[0], "done"), (by_c[0], "done")}


def test_a_run_still_flying_is_not_resumed(demo) -> None:
    path, chunks, out = demo
    mission = load_mission(path)
    run_dir, _ = _run(path, chunks, out, "flying", None, prints=1)
    write_live(run_dir, mission, ["udpin://127.0.0.1:1"] * 2)  # this process: alive
    with pytest.raises(MissionError, match="still flying"):
        resume_point(run_dir, mission)
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)
    write_live(run_dir, mission, ["udpin://127.0.0.1:1"] * 2, pid=int(ended.stdout))
    assert resume_point(run_dir, mission).done  # a stale marker (its process gone) is fine
    os.remove(run_dir / "live.json")


def test_the_slicer_check_compares_settings_not_file_names(demo) -> None:
    path, chunks, out = demo
    run_dir, _ = _run(path, chunks, out, "slicer", None, prints=1)
    renamed = path.parent / "renamed.toml"
    renamed.write_text(path.read_text())  # another name, the same settings: fine
    assert resume_point(run_dir, load_mission(renamed)).done
    # the same value spelled out where it was defaulted: fine
    spelled = path.read_text().replace("[slicer]\n", "[slicer]\nprint_speed = 0.1\n")
    renamed.write_text(spelled)
    assert resume_point(run_dir, load_mission(renamed)).done
    renamed.write_text(path.read_text().replace("[slicer]\n", "[slicer]\nprint_speed = 0.12\n"))
    with pytest.raises(MissionError, match=r"\[slicer\] settings changed .*print_speed"):
        resume_point(run_dir, load_mission(renamed))
