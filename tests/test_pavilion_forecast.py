"""The building-scale mission's forecast with its whole fleet, at the mission's own step.

``groundstation plan missions/pavilion.toml`` forecasts the print of eight UAVs in parallel.
That forecast once stopped with "no UAV moved for 600 s at t = 3497 s": a printer had stepped
aside straight up beside a neighbour that then had to climb out past it, and the two took turns
a step on and a step back for ever (docs/fleet.md). The step aside now waits over its own pad
until the rest of its sortie clears the others'. What must hold: the forecast finishes, every
chunk printed after its supports, and no two UAVs closer than the separation.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.fleet.scheduling.forecast import (
    check_dependencies,
    chunks_from_slices,
    fleet_from_mission,
    settings_from_mission,
    simulate,
)
from groundstation.mission import load_mission
from groundstation.planning import plan_mission, write_plan_outputs
from groundstation.slicing import slice_plan

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def test_the_pavilion_forecast_of_eight_uavs_flies_to_the_end(tmp_path: Path) -> None:
    mission = load_mission(ROOT / "missions" / "pavilion.toml")
    plan = write_plan_outputs(plan_mission(mission), tmp_path / "plan")
    chunks = chunks_from_slices(plan, slice_plan(plan, mission))
    fleet = fleet_from_mission(mission)
    assert len(fleet) == 8
    schedule = simulate(chunks, fleet, settings_from_mission(mission))
    assert check_dependencies(schedule, chunks) == []
    printed = {s.chunk_id for s in schedule.sorties if s.end_layer > s.start_layer}
    assert printed == {c.chunk_id for c in chunks}
    assert schedule.min_separation() >= mission.run.separation
    assert len({s.uav for s in schedule.sorties}) == 8
