"""The pilot's control schedule and the emulator's lockstep gate agree on every due sample.

The paper mission once stalled at t = 2684.33 s: the pilot summed a float period, drifted 1e-9 s
past the 100 Hz sample it should have equalled, and left the sample the gate awaited
unanswered. These tests run the schedule and the gate together for longer than that mission.
"""

from __future__ import annotations

import collections

import pytest

from groundstation.fleet.flight.control_clock import ControlClock, to_us
from sitl_emulator.lockstep import HELLO, TICK, LockstepGate


def test_a_period_summed_for_an_hour_still_lands_on_the_samples() -> None:
    clock = ControlClock(1 / 20)
    steps = []
    for k in range(1, 100 * 3600):  # one hour of 100 Hz samples, from t = 0.01 s
        stamp = to_us(k * 0.01)
        if clock.due(stamp):
            clock.advance(stamp)
            steps.append(stamp)
    gaps = {b - a for a, b in zip(steps, steps[1:], strict=False)}
    assert gaps == {50_000}  # every fifth sample, never one late


def test_a_late_sample_does_not_set_off_catch_up_steps() -> None:
    clock = ControlClock(0.05)
    clock.advance(to_us(1.00))
    assert not clock.due(to_us(1.04)) and clock.due(to_us(1.05))
    clock.advance(to_us(1.23))  # a 0.18 s hole in the odometry
    assert clock.next_us == to_us(1.255)  # half a period on, not 1.10, 1.15, 1.20 at once
    assert clock.next_in(to_us(1.23)) == pytest.approx(0.025)


def test_a_bad_period_is_refused() -> None:
    with pytest.raises(ValueError, match="positive"):
        ControlClock(0.0)


def test_the_gate_never_waits_for_a_sample_the_pilot_skips() -> None:
    """Gate and pilot stepped together past t = 2684 s with the emulator's own float clock
    (250 Hz steps, 100 Hz samples sent 0.01 s after capture, as in the paper mission): every
    awaited sample is answered. With the old float schedule this stalls at t = 2684.332 s."""
    gate, clock = LockstepGate(latency=0.02), ControlClock(0.05)
    gate.on_answer(HELLO, 0.0, 0.0, None)
    t, dt, next_capture, answered = 0.0, 0.004, 0.01, 0
    in_transit: collections.deque[tuple[float, int]] = collections.deque()
    while t < 2800.0:
        if gate.blocks(t + dt):
            pytest.fail(f"the clock would stall at t = {t:.3f} s: sample {gate.awaited} unanswered")
        t += dt
        if t + 1e-12 >= next_capture:
            next_capture += 0.01
            in_transit.append((t + 0.01, to_us(t)))  # the mocap's capture-to-send latency
        while in_transit and in_transit[0][0] <= t + 1e-12:
            capture_us = in_transit.popleft()[1]
            gate.on_sample_sent(capture_us * 1e-6, t)
            if clock.due(capture_us):  # the pilot answers at once (a TICK is enough here)
                clock.advance(capture_us)
                gate.on_answer(TICK, capture_us * 1e-6,
                               capture_us * 1e-6 + clock.next_in(capture_us), None)
                answered += 1
    assert answered == pytest.approx(2800.0 * 20, rel=0.01)


def test_the_fleet_decides_on_the_control_instants_the_gate_waits_for() -> None:
    # steps at 0.01, 0.06, ...: the instant at or after any time is one of those, never a
    # round multiple of the period (0.05 s is not a sample the emulator waits for)
    clock = ControlClock(0.05)
    assert clock.instant_from(to_us(0.3)) == to_us(0.3)  # before the first step: as given
    clock.advance(to_us(0.01))
    assert clock.instant_from(to_us(69.30)) == to_us(69.31)
    assert clock.instant_from(to_us(69.31)) == to_us(69.31)
    assert clock.instant_from(to_us(0.0)) == to_us(0.01)
    assert clock.instant_from(to_us(2.0)) == to_us(2.01)
