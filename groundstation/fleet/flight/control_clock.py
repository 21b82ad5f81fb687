"""The pilot's control instants, kept in whole microseconds of vehicle time.

Why integers: in strict lockstep the emulator's gate and the pilot must agree exactly on which
odometry sample is due for a control step; the gate waits for the answer to that sample. Adding
a float period step after step drifts: after about 54,000 steps at 20 Hz (45 minutes of vehicle
time) the sum was 1e-9 s past the sample it should have equalled, the pilot judged the awaited
sample "not yet due" and left it unanswered, and the paper mission's clock stalled at
t = 2684.33 s. Sample stamps travel as whole microseconds (ODOMETRY.time_usec), so the schedule
lives in the same unit and the comparison is exact.
"""

from __future__ import annotations

US_PER_S = 1_000_000


def to_us(t: float) -> int:
    """Vehicle time in whole microseconds (how stamps travel in MAVLink)."""
    return round(t * US_PER_S)


class ControlClock:
    """When the next control step is due, on the vehicle clock.

    A sample is due when its stamp reaches the next instant. After a step the next instant is
    one period on from the last planned one (so the rate holds on average when samples are
    late), but never less than half a period after the sample just used (a late sample does not
    trigger a burst of catch-up steps)."""

    def __init__(self, period: float) -> None:
        if not period > 0.0:
            raise ValueError(f"control period must be positive, got {period!r} s")
        self.period_us = max(1, to_us(period))
        self.next_us: int | None = None

    def due(self, stamp_us: int) -> bool:
        """True when the sample stamped ``stamp_us`` calls for a control step."""
        return self.next_us is None or stamp_us >= self.next_us

    def advance(self, stamp_us: int) -> None:
        """A control step was taken on the sample stamped ``stamp_us``."""
        base = stamp_us if self.next_us is None else self.next_us
        self.next_us = max(base + self.period_us, stamp_us + self.period_us // 2)

    def instant_from(self, stamp_us: int) -> int:
        """The first control instant of the current schedule at or after ``stamp_us`` (the
        instants ``next_us`` plus or minus whole periods; ``stamp_us`` itself before the
        first step)."""
        if self.next_us is None:
            return stamp_us
        return self.next_us + -(-(stamp_us - self.next_us) // self.period_us) * self.period_us

    def next_in(self, stamp_us: int) -> float:
        """Seconds from ``stamp_us`` to the next due instant (what lockstep answers carry)."""
        if self.next_us is None:
            return 0.0
        return (self.next_us - stamp_us) / US_PER_S
