"""The safety monitor (groundstation/fleet/flight/safety.py): its rule, then on an emulated vehicle.

* The rule: extruder off at once over extrude_error_max, back on below 80 % of it; position hold
  over hold_error_max or after K NMPC failures in a row; not recovered within recover_time: the
  sortie ends. Each change of stage is one event.
* In flight (one emulated vehicle over MAVLink, strict lockstep, the real pilot and NMPC): a gust
  pushes the printing vehicle off its path (extruder off, no marker while over the limit, then
  hold, then recovery); then its motors lose half their thrust and it cannot recover: the print
  leg ends at its layer, marked for hand-over.
"""

from __future__ import annotations

import asyncio
import dataclasses
from pathlib import Path

import numpy as np
from emulated_pilot import Flying, emulated_pilot

from groundstation.fleet.flight.legs import Leg, PolylinePath
from groundstation.fleet.flight.pilot import Pilot
from groundstation.fleet.flight.safety import SafetyLimits, SafetyMonitor, Stage
from groundstation.mission import load_mission
from groundstation.recording.reader import read_log

ROOT = Path(__file__).resolve().parents[1]
LIMITS = SafetyLimits(extrude_error_max=0.05, hold_error_max=0.3, nmpc_failures_max=3,
                      recover_time=1.0)


def monitor() -> tuple[SafetyMonitor, list[tuple[float, str, str]]]:
    events: list[tuple[float, str, str]] = []
    return SafetyMonitor(LIMITS, on_event=lambda *e: events.append(e)), events


def test_tip_error_switches_the_extruder_off_at_once_and_back_on_with_hysteresis() -> None:
    m, events = monitor()
    assert m.step(0.0, 0.01, 0.01, True) is Stage.NORMAL and m.extruder_allowed
    assert not m.tip_sample(0.01, 0.06)  # between control steps: off at once
    assert m.stage is Stage.EXTRUDER_OFF and len(events) == 1
    assert m.step(0.05, 0.05, 0.045, True) is Stage.EXTRUDER_OFF  # not yet 80 % of the limit
    assert m.step(0.10, 0.03, 0.03, True) is Stage.NORMAL and m.extruder_allowed
    assert [lvl for _, lvl, _ in events] == ["warning", "info"]


def test_body_error_holds_and_an_unrecovered_hold_ends_the_sortie() -> None:
    m, events = monitor()
    assert m.step(0.0, 0.35, 0.2, True) is Stage.HOLD
    assert m.holding and not m.extruder_allowed
    assert m.step(0.5, 0.28, 0.2, True) is Stage.HOLD  # above 80 % of the limit: still held
    assert m.step(0.9, 0.1, 0.02, True) is Stage.NORMAL  # recovered within recover_time
    assert m.step(1.0, 0.4, None, True) is Stage.HOLD
    assert m.step(2.05, 0.4, None, True) is Stage.ABORT
    assert m.step(2.1, 0.0, 0.0, True) is Stage.ABORT  # stays ended until the next leg
    m.reset()
    assert m.stage is Stage.NORMAL
    texts = [t for _, _, t in events]
    assert sum("position hold" in t for t in texts) == 2 and "not recovered" in texts[-1]


def test_nmpc_failures_in_a_row_hold() -> None:
    m, _ = monitor()
    for k in range(2):
        assert m.step(0.05 * k, 0.0, 0.0, False) is Stage.NORMAL
    m.step(0.1, 0.0, 0.0, True)  # one good step resets the count
    for k in range(3):
        stage = m.step(0.2 + 0.05 * k, 0.0, 0.0, False)
    assert stage is Stage.HOLD and "NMPC failed 3 steps" in m._hold_reason


class PrintLine(PolylinePath):
    """A straight extruding print line in two layers (a print leg without the slicer)."""

    def __init__(self, a: np.ndarray, b: np.ndarray, speed: float) -> None:
        super().__init__(np.array([a, b]), speed, 0.5)

    def extruding_at(self, t: float) -> bool:
        return 0.0 <= t <= self.duration

    def layer_at(self, t: float) -> int:
        return 0 if t < 0.5 * self.duration else 1

    def layers(self) -> list[int]:
        return [0, 1]


async def _fly_scenario(tmp_path: Path) -> tuple[Pilot, list[Leg], list[bool]]:
    mission = load_mission(ROOT / "missions" / "quick_demo.toml")
    mission = dataclasses.replace(mission, run=dataclasses.replace(
        mission.run, recover_time=3.0, extrude_error_max=0.05, hold_error_max=0.3))
    legs: list[Leg] = []
    over_when_placed: list[bool] = []  # the monitor's verdict whenever markers were placed
    flying: list[Flying] = []
    async with emulated_pilot(mission, tmp_path / "run.mcap", on_markers=lambda _n, _p: (
            over_when_placed.append(flying[0].pilot.safety.tip_over))) as f:
        flying.append(f)
        pilot, fleet, up = f.pilot, f.fleet, f.up

        async def gusts() -> None:
            # a sideways gust while printing: pushed off its path...
            await pilot.wait_vehicle_time(2.0, timeout=30.0)
            with fleet.paused() as vs:
                vs[0].plant.velocity = (0.0, 2.0, 0.0)
            await pilot.wait_vehicle_time(6.0, timeout=60.0)
            # ...then half the thrust gone: it cannot hold its height any more
            with fleet.paused() as vs:
                plant = vs[0].plant
                plant.p = dataclasses.replace(plant.p, motor_factor=0.4)

        push = asyncio.create_task(gusts())
        leg = await pilot.fly(Leg("print", PrintLine(up, up + [1.5, 0.0, 0.0], 0.1),
                                  chunk_id=0))
        legs.append(leg)
        push.cancel()
        await pilot.stop()
    return pilot, legs, over_when_placed


def test_a_vehicle_pushed_off_its_path_goes_through_the_three_stages(tmp_path: Path) -> None:
    pilot, legs, over_when_placed = asyncio.run(_fly_scenario(tmp_path))
    leg = legs[0]
    assert leg.meta.get("safety_abort"), "the print leg should have been ended by the monitor"
    assert leg.interrupted_at_layer in (0, 1)
    events = [m.payload for m in read_log(tmp_path / "run.mcap").on("/events")]
    texts = [e.message for e in events if e.name == "uav1"]
    off = [t for t in texts if "safety: extruder off" in t]
    hold = [t for t in texts if "safety: position hold" in t]
    ended = [t for t in texts if "not recovered" in t]
    assert off and hold and ended, texts
    assert texts.index(off[0]) < texts.index(hold[0]) < texts.index(ended[-1])
    assert any("recovered after" in t for t in texts), texts  # the gust was ridden out
    # markers were placed while printing, never while the tip was over the limit
    assert pilot.stats.markers > 0 and over_when_placed
    assert not any(over_when_placed)
    assert pilot.stats.safety_events >= 2 and pilot.stats.safety_extruder_off >= 1

