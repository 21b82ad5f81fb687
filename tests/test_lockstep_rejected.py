"""Strict lockstep and the odometry gate together: a rejected sample is answered, never used.

The emulator's side is the real lockstep gate (sitl_emulator/lockstep.py) stepped on its own
clock, 100 Hz mocap samples leaving 0.01 s after capture; the ground side is the real link's
batch path (gate, hand-on queue) and the real pilot, with a controller that only records the
states it was given. A mocap glitch puts the awaited sample and the next one 5 m off: before,
neither was answered and the emulator's clock stood still until its 3 s timeout. A forged
stamp (the future, the past, too far on) must never be answered: it would move the clock.
"""

from __future__ import annotations

import asyncio
import collections
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from test_odometry_gate import raw

from groundstation.control.controller import ControlOutput
from groundstation.control.solution import SolverStats
from groundstation.fleet.flight.control_clock import to_us
from groundstation.fleet.flight.legs import Leg, PolylinePath
from groundstation.fleet.flight.pilot import Pilot
from groundstation.fleet.link.vehicle_link import (
    BODY_NED_FRAME,
    LOCKSTEP_SETPOINT,
    LOCKSTEP_TICK,
    VehicleLink,
)
from groundstation.mission import load_mission
from groundstation.recording.run_log import RunLog
from sitl_emulator.lockstep import LockstepGate

ROOT = Path(__file__).resolve().parents[1]
GLITCH_NORTH = 5.0  # m: the glitched samples' offset (far beyond 20 m/s x 0.01 s + 0.3 m)


class RecordingController:
    """Stands in for the NMPC: hover input, and a note of every state it was stepped from."""

    def __init__(self) -> None:
        self.states: list[np.ndarray] = []

    def step(self, t: float, x: np.ndarray, reference: object,
             disturbance: np.ndarray | None = None) -> ControlOutput:
        self.states.append(np.array(x, dtype=float))
        stats = SolverStats("converged", 1, 1, 0.0, 0.0, 0.0, 1.0, 1e-4, 0.0, 1e-4)
        return ControlOutput(np.array([9.81, 0.0, 0.0]), None, stats)


class Rig:
    """One vehicle in strict lockstep: the emulator's gate, the link, the pilot."""

    def __init__(self, tmp_path: Path) -> None:
        self.gate = LockstepGate(latency=0.02)
        self.answers: list[tuple[int, int]] = []  # (kind, stamp in us)
        self.link = VehicleLink("uav1", "udpin://127.0.0.1:1", speed=1.0, lockstep=True)
        self.link.send_lockstep = self._answer  # the emulator hears it at once
        self.link.send_attitude = lambda *a: None  # no MAVSDK behind this link
        self.controller = RecordingController()
        mission = load_mission(ROOT / "missions" / "quick_demo.toml")
        self.pilot = Pilot(self.link, self.controller, mission,
                           RunLog(tmp_path / "run.mcap"), 0)
        self.t, self.next_capture = 0.0, 0.01
        self.in_transit: collections.deque[tuple[float, int]] = collections.deque()
        self.waits = 0  # control steps the emulator's clock had to wait for an answer

    def _answer(self, kind: int, stamp: float, next_in: float) -> None:
        self.answers.append((kind, to_us(stamp)))
        self.gate.on_answer(kind, stamp, stamp + next_in, None)

    async def fly(self, until: float, glitch: Callable[[int], bool] = lambda _us: False,
                  wait_turns: int = 200) -> float:
        """Step the emulator's clock (250 Hz) to ``until``; a sample ``glitch`` picks (by
        its capture time in us) is 5 m off. Returns the time reached: short of ``until``
        when the clock waited ``wait_turns`` ms of wall time for an answer in vain."""
        dt = 0.004
        while self.t < until - 1e-9:
            if self.gate.blocks(self.t + dt):
                self.waits += 1
                for _ in range(wait_turns):  # the pilot answers on the event loop
                    await asyncio.sleep(0.001)
                    if not self.gate.blocks(self.t + dt):
                        break
                else:
                    return self.t
            self.t += dt
            if self.t + 1e-12 >= self.next_capture:
                self.next_capture += 0.01
                self.in_transit.append((self.t + 0.01, to_us(self.t)))  # mocap latency
            while self.in_transit and self.in_transit[0][0] <= self.t + 1e-12:
                capture_us = self.in_transit.popleft()[1]
                self.gate.on_sample_sent(capture_us * 1e-6, self.t)
                north = GLITCH_NORTH if glitch(capture_us) else 0.0
                self.link._on_odometry_batch([raw(capture_us * 1e-6, north, rx=self.t)])
        return self.t


@pytest.fixture
def rig(tmp_path: Path) -> Rig:
    return Rig(tmp_path)


def _hovering(rig: Rig) -> None:
    rig.pilot.leg = Leg("hover", PolylinePath(np.array([[0.0, 0.0, 1.0]]), 1.0, 1.0))
    rig.pilot.streaming = True


def _glitch_from_next_control_step(rig: Rig, samples: int | None) -> tuple[Callable, list]:
    """Glitch ``samples`` samples (None: all) from the next one the emulator will await."""
    promise = rig.pilot._control_clock.next_us
    glitched: list[int] = []

    def glitch(capture_us: int) -> bool:
        if capture_us >= promise and (samples is None or len(glitched) < samples):
            glitched.append(capture_us)
            return True
        return False

    return glitch, glitched


def _genuine(rig: Rig) -> bool:
    """Every state the controller was stepped from is the genuine hover (north 0)."""
    states = np.array(rig.controller.states)
    return len(states) > 0 and bool(np.all(np.abs(states[:, :3] - [0.0, 0.0, 1.0]) < 1e-9))


def test_a_glitched_awaited_sample_is_answered_and_never_controlled_on(rig: Rig) -> None:
    async def scenario() -> tuple[float, float, list[int]]:
        before = await rig.fly(1.0)
        _hovering(rig)
        await rig.fly(1.5)
        glitch, glitched = _glitch_from_next_control_step(rig, 2)
        return before, await rig.fly(2.5, glitch), glitched

    before, end, glitched = asyncio.run(scenario())
    assert before == pytest.approx(1.0)
    assert end == pytest.approx(2.5), f"the emulator's clock stalled at t = {end:.3f} s"
    assert len(glitched) == 2 and rig.link.odometry_rejected == 2 and rig.gate.releases == 0
    # the awaited sample was answered with a tick (no setpoint computed from it)
    assert (LOCKSTEP_TICK, glitched[0]) in rig.answers
    assert rig.pilot.stats.rejected_answered >= 1
    stamps = [s for _k, s in rig.answers[1:]]  # after the hello, in order
    assert stamps == sorted(stamps)
    # control never saw the glitch, and went on after it
    assert len(rig.controller.states) > 15 and _genuine(rig)
    assert any(k == LOCKSTEP_SETPOINT and s > glitched[1] for k, s in rig.answers)
    assert rig.link.latest is not None and rig.link.latest.position[1] == 0.0


def test_a_glitch_longer_than_stale_after_is_left_to_the_timeout(rig: Rig) -> None:
    """The vehicle may fly on one setpoint for ``stale_after``; beyond, the clock waits as
    before (and the emulator's timeout and failsafe act, as on a vehicle)."""
    async def scenario() -> float:
        await rig.fly(1.0)
        _hovering(rig)
        await rig.fly(1.5)
        glitch, _ = _glitch_from_next_control_step(rig, None)
        return await rig.fly(3.0, glitch, wait_turns=50)

    end = asyncio.run(scenario())
    last_good = rig.pilot._last_odometry_t
    assert end < 3.0 and last_good is not None
    assert end <= last_good + rig.pilot.stale_after + 0.05  # it stalled within the window
    answered = [s for _k, s in rig.answers if s > to_us(last_good)]
    assert answered and max(answered) <= to_us(last_good + rig.pilot.stale_after)
    assert _genuine(rig)


@pytest.mark.parametrize("stamp_us", [10**15, 1, 0], ids=["future", "far past", "zero"])
def test_a_forged_stamp_is_never_answered(rig: Rig, stamp_us: int) -> None:
    async def scenario() -> None:
        await rig.fly(1.0)
        _hovering(rig)
        await rig.fly(1.2)
        await asyncio.sleep(0.01)  # the last genuine sample's answer goes out
        n, awaited, next_us = len(rig.answers), rig.gate.awaited, rig.pilot._control_clock.next_us
        forged = (stamp_us, (2000.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                  BODY_NED_FRAME, rig.t)
        rig.link._on_odometry_batch([forged])
        await asyncio.sleep(0.01)
        assert len(rig.answers) == n and rig.gate.awaited == awaited
        assert rig.pilot._control_clock.next_us == next_us
        assert await rig.fly(1.5) == pytest.approx(1.5)

    asyncio.run(scenario())
    assert rig.link.odometry_rejected == 1 and rig.pilot.stats.rejected_answered == 0
    assert _genuine(rig)


def test_a_forged_plausible_stamp_releases_one_sample_at_most(rig: Rig) -> None:
    """Without signing a forger can stamp a sample just ahead of the genuine stream (the 2 km
    sample of tests/test_attacks.py). Its tick lets the emulator send one sample without
    waiting; after that the clock waits for every control step again, and the forged pose is
    never used."""
    async def scenario() -> tuple[int, int]:
        await rig.fly(1.0)
        _hovering(rig)
        await rig.fly(1.2)
        await asyncio.sleep(0.01)
        ahead = rig.pilot._last_odometry_t + 0.1
        rig.link._on_odometry_batch([raw(ahead, 2000.0, rx=rig.t)])
        await asyncio.sleep(0.01)
        assert rig.answers[-1] == (LOCKSTEP_TICK, to_us(ahead))
        waits = rig.waits
        assert await rig.fly(2.2) == pytest.approx(2.2)
        return waits, rig.waits

    before, after = asyncio.run(scenario())
    assert after - before >= 18  # 20 control steps a second, all waited for but one or two
    assert rig.gate.releases == 0 and _genuine(rig)
