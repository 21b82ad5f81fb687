"""The start of a run in strict lockstep: the clock stands at the preflight until released.

Real lockstep gate and real pilot (the rig of tests/test_lockstep_rejected.py): the pilot
leaves the first due sample at or after the hold time unanswered, so the emulator's clock
stands there while the ground station does its wall-time work (telemetry, preflight, the
first allocation round), and the first chunk takes off at the same vehicle time on any
machine. A hold is never longer than its wall-time bound.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from test_lockstep_rejected import Rig


@pytest.fixture
def rig(tmp_path: Path) -> Rig:
    return Rig(tmp_path)


def test_the_clock_stands_at_the_hold_until_it_is_released(rig: Rig) -> None:
    async def scenario() -> tuple[float, float]:
        rig.pilot.hold_clock_from(0.5, wall_max=30.0)
        held = await rig.fly(1.0, wait_turns=100)  # 0.1 s of wall time in vain
        rig.pilot.release_clock()
        return held, await rig.fly(1.0)

    held, after = asyncio.run(scenario())
    # the first due sample at or after 0.5 s is 0.51 s; its answer is due by 0.53 s, and the
    # rig's clock steps 0.004 s at a time
    assert 0.51 <= held <= 0.53 + 0.004 + 1e-9
    assert after == pytest.approx(1.0, abs=0.004)


def test_a_hold_never_outlasts_its_wall_time_bound(rig: Rig) -> None:
    async def scenario() -> float:
        rig.pilot.hold_clock_from(0.5, wall_max=0.05)
        return await rig.fly(1.0, wait_turns=2000)  # nobody releases it

    assert asyncio.run(scenario()) == pytest.approx(1.0, abs=0.004)
