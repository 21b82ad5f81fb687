"""The plan of record stored beside the cached plan: read back exactly, keyed on everything the
choice is made from, solved again when anything changed or the file is damaged."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from test_schedule import box_chunk

from groundstation.fleet.scheduling import optimised_plan
from groundstation.fleet.scheduling.optimised_plan import PlanChoice
from groundstation.fleet.scheduling.plan_record_store import (
    choice_key,
    load_choice,
    save_choice,
    stored_plan_of_record,
)
from groundstation.fleet.scheduling.schedule_model import OptimisedSchedule, PlannedSortie
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mission():
    """The quick demo flown in parallel on the schedule that pays (``"best"``), 2 s of solver."""
    m = load_mission(ROOT / "missions" / "quick_demo.toml")
    return dataclasses.replace(m, run=dataclasses.replace(m.run, allocation="parallel",
                                                          schedule="best", optimiser_time=2))


@pytest.fixture(scope="module")
def chunks(mission):
    return [box_chunk(mission, 0, (-2.0, 0.0), 0.0, 0.15),
            box_chunk(mission, 1, (2.0, 0.0), 0.0, 0.15),
            box_chunk(mission, 2, (-2.0, 0.0), 0.15, 0.3, (0,))]


def _choice() -> PlanChoice:
    sorties = [PlannedSortie(0, "uav1", 0.0, 12.5, 60.25, 75.0),
               PlannedSortie(2, "uav1", 75.0, 80.0, 130.0, 145.0, lands=True, from_pad=False),
               PlannedSortie(1, "uav2", 0.0, 12.0, 70.0, 82.5)]
    result = OptimisedSchedule(sorties, 145.0, 140.5, "feasible", 2.1, 30.0, ["uav1", "uav2"])
    return PlanChoice(result.plan_of_record(), result, note=None)


def test_a_stored_choice_reads_back_exactly(tmp_path: Path) -> None:
    path = tmp_path / "plan_of_record.json"
    choice = _choice()
    assert save_choice(path, "k1", choice) is None
    back = load_choice(path, "k1")
    assert back is not None
    assert back.record == choice.record and back.optimised == choice.optimised
    assert back.note is None and back.forecast is None
    reactive = PlanChoice(None, choice.optimised, note="the reactive policy flies")
    save_choice(path, "k2", reactive)
    back = load_choice(path, "k2")
    assert back is not None and back.record is None and back.note == reactive.note


def test_another_key_a_damaged_or_missing_file_is_solved_again(tmp_path: Path) -> None:
    path = tmp_path / "plan_of_record.json"
    assert load_choice(path, "k1") is None  # missing
    save_choice(path, "k1", _choice())
    assert load_choice(path, "other") is None
    assert load_choice(path, None) == load_choice(path, "k1")  # a run folder's own copy
    data = json.loads(path.read_text())
    data["optimised"]["sorties"][0].pop("uav")
    path.write_text(json.dumps(data))
    assert load_choice(path, "k1") is None  # a field missing
    path.write_text('{"format": 1, "key": "k1", "rec')
    assert load_choice(path, "k1") is None  # cut short
    assert save_choice(tmp_path / "no" / "such" / "dir.json", "k1", _choice()) is not None


def test_the_key_follows_the_settings_and_the_sliced_paths(mission, chunks) -> None:
    key = choice_key(mission, chunks)
    assert choice_key(mission, list(reversed(chunks))) == key
    renamed = dataclasses.replace(mission, name="another name")
    assert choice_key(renamed, chunks) == key  # the name schedules nothing
    copied = dataclasses.replace(mission, source=Path("elsewhere") / "copy.toml")
    assert choice_key(copied, chunks) == key  # nor where the mission file lies
    wider = dataclasses.replace(mission, run=dataclasses.replace(mission.run, separation=1.2))
    assert choice_key(wider, chunks) != key
    assert choice_key(mission, chunks[:2]) != key
    moved = [chunks[0], box_chunk(mission, 1, (2.1, 0.0), 0.0, 0.15), chunks[2]]
    assert choice_key(mission, moved) != key


def test_the_second_run_reads_the_choice_instead_of_solving(mission, chunks, tmp_path: Path,
                                                           monkeypatch) -> None:
    path = tmp_path / "plan_of_record.json"
    first = stored_plan_of_record(mission, chunks, path)
    assert first.optimised is not None and "solved and stored" in (first.source or "")
    solved = []
    monkeypatch.setattr(optimised_plan, "plan_of_record",
                        lambda *a: solved.append(a) or PlanChoice(None, None))
    again = stored_plan_of_record(mission, chunks, path)
    assert solved == [] and "read from" in (again.source or "")
    assert again.record == first.record and again.optimised == first.optimised
    assert again.note == first.note
    wider = dataclasses.replace(mission, run=dataclasses.replace(mission.run, separation=1.2))
    stored_plan_of_record(wider, chunks, path)
    assert len(solved) == 1  # a changed setting is solved again
    reactive = dataclasses.replace(mission, run=dataclasses.replace(mission.run,
                                                                    schedule="reactive"))
    assert stored_plan_of_record(reactive, chunks, path).source is None  # nothing to solve


def test_a_run_flies_the_plan_and_schedule_groundstation_plan_wrote(tmp_path: Path,
                                                                    monkeypatch) -> None:
    from demo_mission import write_demo

    from groundstation.cli import main
    from groundstation.fleet.scheduling.forecast import chunks_from_slices
    from groundstation.fleet.scheduling.plan_record_store import STORE_FILE
    from groundstation.session import planned_dir, prepare

    monkeypatch.chdir(tmp_path)  # groundstation plan writes out/<mission name> here
    path = write_demo(tmp_path, run_extra='allocation = "parallel"\nschedule = "best"\n'
                                          "optimiser_time = 2\n")
    assert main(["plan", str(path), "--quiet"]) == 0
    m = load_mission(path)
    written = planned_dir(m)
    assert (written / "plan.json").is_file() and (written / STORE_FILE).is_file()
    prepared = prepare(m, tmp_path / "runs")
    assert prepared.cached  # no beam search: the plan written by groundstation plan
    assert (prepared.plan_dir / STORE_FILE).read_bytes() == (written / STORE_FILE).read_bytes()
    chunks = chunks_from_slices(prepared.plan, prepared.slices)
    choice = stored_plan_of_record(m, chunks, prepared.plan_dir / STORE_FILE)
    assert "read from" in (choice.source or "")  # and no solve: the schedule that was shown
    # planned with another seed (--seed): not the mission's plan, so a run plans its own
    other = tmp_path / "elsewhere"
    assert main(["plan", str(path), "--quiet", "--seed", "7", "--out", str(other)]) == 0
    (written / "plan.json").unlink()
    (other / "plan.json").rename(written / "plan.json")
    fresh = prepare(m, tmp_path / "runs2")
    assert not fresh.cached
