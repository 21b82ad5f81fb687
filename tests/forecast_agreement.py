"""Comparing a flown run with the forecast of the same mission (shared by the flight tests)."""

from __future__ import annotations

from groundstation.fleet.scheduling.forecast import (
    chunks_from_slices,
    fleet_from_mission,
    settings_from_mission,
    simulate,
)


def forecast_agreement(session) -> tuple[list, list, float, float]:
    """(flown, forecast) chunk-to-UAV sorties in start order and (flown, forecast) makespans,
    both as the span from the first print start to the last print end."""
    prepared = session.prepared
    schedule = simulate(chunks_from_slices(prepared.plan, prepared.slices),
                        fleet_from_mission(session.mission), settings_from_mission(session.mission))
    expected = [(s.chunk_id, s.uav) for s in sorted(schedule.sorties, key=lambda s: s.start)]
    flown_sorties = sorted((so["start"], c["chunk"], so["uav"])
                           for c in session.summary["chunks"] for so in c["sorties"])
    flown = [(c, u) for _t, c, u in flown_sorties]
    span = (max(s.end for s in schedule.sorties) - min(s.start for s in schedule.sorties))
    return flown, expected, float(session.summary["makespan_s"]), float(span)
