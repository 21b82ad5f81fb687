"""Strict lockstep with the ground station, one gate per vehicle (see docs/sitl.md).

Why: a sped-up emulator on a loaded machine must not let a vehicle fly on while the controller
is still thinking, or the flight depends on the machine's load. PX4's lockstep SITL makes the
simulator wait for the autopilot at every step; here the emulator waits for the ground station
at every control step. The ground station answers the odometry samples it controls on with a
``DEBUG_VECT`` named ``LOCKSTEP`` right after the setpoint it computed from them:

* ``time_usec``: capture time of the odometry sample answered (vehicle clock, us);
* ``x``: vehicle time of the next sample it will answer (s, relative to ``time_usec``);
* ``y``: what the answer is: ``TICK`` (no setpoint, e.g. on the ground), ``SETPOINT`` (the
  SET_ATTITUDE_TARGET just before this message was computed from that sample), ``HELLO`` (the
  ground station is ready: it answers the next sample sent), ``BYE`` (it stops answering).

The setpoint of sample ``s`` is applied at vehicle time ``s + latency`` (a modelled, configured
controller latency), never earlier, and the clock does not pass ``s + latency`` before it holds
it. The flight is then a function of the seed alone; wall-clock load changes only the speed.
A ground station that stops answering is released after ``timeout`` of wall time: the vehicle
says so (STATUSTEXT) and runs on, and its offboard-loss failsafe acts as it would on a vehicle.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

TICK, SETPOINT, HELLO, BYE = 0, 1, 2, 3
NAME = "LOCKSTEP"  # DEBUG_VECT.name of the answers


def _us(t: float) -> int:
    """Whole microseconds: stamps travel so, and the gate compares them exactly (a float
    tolerance here and another on the ground station's side once disagreed on which sample
    was due, and the clock stalled; see groundstation/fleet/flight/control_clock.py)."""
    return round(t * 1e6)


@dataclass
class LockstepGate:
    """One vehicle's side of strict lockstep: which sample is awaited, which setpoints wait.

    Times in and out are seconds of vehicle time; inside, sample stamps are whole microseconds."""

    latency: float
    engaged: bool = False  # the ground station has said hello and answers samples
    promise_us: int | None = None  # it answers the first sample sent at or after this time
    awaited_us: int | None = None  # capture time of that sample, once it has been sent
    sent_at: float = 0.0  # vehicle time the awaited sample went out
    answers: int = 0
    releases: int = 0  # times the ground station was given up on
    released: bool = False  # given up on: runs on until an answer names the newest sample
    recent: collections.deque = field(default_factory=lambda: collections.deque(maxlen=64))
    pending: collections.deque = field(default_factory=collections.deque)  # (apply at, setpoint)
    _hello: bool = False  # hello received: the next sample sent is the awaited one

    @property
    def awaited(self) -> float | None:
        """Capture time (s) of the sample whose answer the clock waits for."""
        return None if self.awaited_us is None else self.awaited_us * 1e-6

    @property
    def promise(self) -> float | None:
        """The ground station answers the first sample captured at or after this time (s)."""
        return None if self.promise_us is None else self.promise_us * 1e-6

    def on_sample_sent(self, capture: float, now: float) -> None:
        """An ODOMETRY sample captured at ``capture`` left the vehicle at ``now``."""
        capture_us = _us(capture)
        self.recent.append(capture_us)
        if not self.engaged or self.awaited_us is not None:
            return
        if self._hello or (self.promise_us is not None and capture_us >= self.promise_us):
            self._hello = False
            self.awaited_us, self.sent_at = capture_us, now

    def on_answer(self, kind: int, stamp: float, next_t: float, setpoint: object | None) -> None:
        """An answer from the ground station (see the module docstring)."""
        self.answers += 1
        if kind == BYE:
            self.engaged, self.promise_us, self.awaited_us, self._hello = False, None, None, False
            return
        if kind == HELLO:
            self.engaged, self._hello, self.promise_us, self.awaited_us = True, True, None, None
            self.released = False
            return
        stamp_us = _us(stamp)
        if self.released:
            # the ground station is catching up on what was sent while it was silent: its
            # setpoints act on arrival, as on a vehicle paced by the wall clock, and the clock
            # waits for it again only once it answers the newest sample
            if self.recent and stamp_us < self.recent[-1]:
                return
            self.released = False
        self.engaged = True
        if kind == SETPOINT and setpoint is not None:
            self.pending.append((stamp + self.latency, setpoint))
        if self.awaited_us is not None and stamp_us < self.awaited_us:
            return  # an answer to an older sample (overtaken on the network)
        self.awaited_us, self._hello = None, False
        self.promise_us = _us(next_t)
        for capture_us in self.recent:  # the promised sample may have gone out already
            if stamp_us < capture_us and capture_us >= self.promise_us:
                self.awaited_us, self.sent_at = capture_us, capture_us * 1e-6
                break

    def blocks(self, t_next: float) -> bool:
        """True when stepping to ``t_next`` would pass the awaited sample's answer time."""
        if not self.engaged or self.awaited_us is None:
            return False
        return t_next > max(self.awaited_us * 1e-6 + self.latency, self.sent_at) + 1e-9

    def due(self, now: float) -> list[object]:
        """Setpoints whose application time has come, oldest first."""
        out = []
        while self.pending and self.pending[0][0] <= now + 1e-9:
            out.append(self.pending.popleft()[1])
        return out

    def release(self) -> None:
        """Give up on the ground station: run on until it answers again."""
        self.releases += 1
        self.released = True
        self.engaged, self.promise_us, self.awaited_us, self._hello = False, None, None, False
