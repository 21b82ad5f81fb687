"""Odometry plausibility: which mocap samples the ground station may believe.

Why a gate: one ODOMETRY datagram stamped far in the future, or placed kilometres away, used to
become the vehicle's state. Every later genuine sample then looked "reordered", control stopped,
and the watchdogs measured on the corrupted clock. A mocap glitch does the same without any
attacker. So every sample is judged against the last *accepted* one before anything uses it:

* its time stamp must advance, and by no more than the vehicle clock can have run since then
  (``speed`` times the wall time elapsed between the two receptions, with slack for a backlog
  that delayed the earlier reception). A jump is rejected and never adopted as the new clock;
  the real clock simply goes on past it.
* its position must be reachable from the last accepted one at ``max_speed``, and its velocity
  within ``max_speed`` and reachable at ``max_accel``.

The bounds widen with the time since the last accepted sample, so a genuine vehicle that was
out of sight (a link drop) is believed again when it reappears somewhere it could have flown.
Samples older than the last accepted one are "reordered" (network jitter) when they are
otherwise plausible: they are logged, but never controlled on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .vehicle_state import Odometry

MAX_SPEED = 20.0  # m/s: no print UAV flies faster (position and velocity bound)
MAX_ACCEL = 40.0  # m/s^2: about 4 g, beyond any multirotor (velocity change bound)
CLOCK_RATE_MARGIN = 2.0  # the vehicle clock may run this much faster than speed x wall
# s of wall time added to the clock bound: the last accepted sample may itself have reached us
# late, behind a backlog (a loaded machine drains MAVSDK's and the socket's queues seconds late),
# so the wall time between two receptions can be far shorter than between the two sendings.
# Measured on a machine at load 50: genuine jumps up to 4 s of wall time beyond 2x the
# reception interval; 10 s keeps a margin and still rejects any stamp minutes ahead.
CLOCK_SLACK_WALL = 10.0
CLOCK_SLACK = 0.1  # s of vehicle time added to the clock bound
POSITION_SLACK = 0.3  # m (mocap noise, one sample of latency)
VELOCITY_SLACK = 1.5  # m/s (mocap velocity noise)

ACCEPTED, REORDERED = "accepted", "reordered"


@dataclass
class GateCounters:
    """How many samples were judged which way (reported per UAV in summary.json)."""

    accepted: int = 0
    reordered: int = 0
    rejected: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)  # "clock", "position", "velocity"


class OdometryGate:
    """Judges each sample against the last accepted one; see the module docstring.

    ``speed`` is the simulation speed factor (1 for real vehicles): the most vehicle seconds
    that can pass per wall second.
    """

    def __init__(self, speed: float = 1.0, max_speed: float = MAX_SPEED,
                 max_accel: float = MAX_ACCEL) -> None:
        if not speed > 0 or not math.isfinite(speed):
            raise ValueError(f"speed must be finite and > 0, got {speed}")
        self.speed = speed
        self.max_speed = max_speed
        self.max_accel = max_accel
        self.last: Odometry | None = None
        self.last_rx_wall = 0.0  # wall clock (monotonic) at which ``last`` was received
        self.counters = GateCounters()

    def clock_bound(self, wall_elapsed: float) -> float:
        """The most vehicle time that may have passed in ``wall_elapsed`` s of wall time."""
        wall = max(0.0, wall_elapsed)
        return self.speed * (CLOCK_RATE_MARGIN * wall + CLOCK_SLACK_WALL) + CLOCK_SLACK

    def judge(self, sample: Odometry, rx_wall: float) -> tuple[str, str]:
        """(verdict, detail): ``accepted``, ``reordered``, or a rejection reason ("clock",
        "position", "velocity") with a human-readable detail. An accepted sample becomes the
        reference for the next ones."""
        verdict, detail = self._verdict(sample, rx_wall)
        c = self.counters
        if verdict == ACCEPTED:
            c.accepted += 1
            self.last, self.last_rx_wall = sample, rx_wall
        elif verdict == REORDERED:
            c.reordered += 1
        else:
            c.rejected += 1
            c.by_reason[verdict] = c.by_reason.get(verdict, 0) + 1
        return verdict, detail

    def _verdict(self, s: Odometry, rx_wall: float) -> tuple[str, str]:
        if not math.isfinite(s.t):
            return "clock", "time stamp is not finite"
        # scalar math: this runs for every sample, at up to 100 Hz x speed per vehicle
        vel = s.velocity.tolist()
        speed = math.hypot(*vel)
        if speed > self.max_speed + VELOCITY_SLACK:
            return "velocity", f"speed {speed:.1f} m/s is not physical"
        last = self.last
        if last is None:
            return ACCEPTED, ""
        dt = s.t - last.t
        if dt > 0.0:
            bound = self.clock_bound(rx_wall - self.last_rx_wall)
            if dt > bound:
                return "clock", (f"time stamp jumps {dt:.3g} s ahead, but at most "
                                 f"{bound:.2f} s of vehicle time can have passed")
        # a late sample must also have been where the vehicle could be: it is logged
        moved = math.dist(s.position.tolist(), last.position.tolist())
        reach = self.max_speed * abs(dt) + POSITION_SLACK
        if moved > reach:
            return "position", (f"{moved:.2f} m from the last accepted position, at most "
                                f"{reach:.2f} m is reachable in {dt:.3f} s")
        dv = math.dist(vel, last.velocity.tolist())
        dv_max = self.max_accel * abs(dt) + VELOCITY_SLACK
        if dv > dv_max:
            return "velocity", (f"velocity changed {dv:.1f} m/s in {abs(dt):.3f} s (at most "
                                f"{dv_max:.1f})")
        if dt <= 0.0:
            return REORDERED, f"{-dt:.3f} s older than the last accepted sample"
        return ACCEPTED, ""
