"""An emulated motion-capture system (Vicon-like) observing one vehicle.

It samples the true pose at its own rate, adds white position, attitude, velocity and rate
noise, delays each sample by a fixed latency and loses samples in bursts, as marker occlusions
do. The loss is a two-state (Gilbert) Markov chain whose long-run loss fraction is
``dropout_rate`` and whose mean burst length is ``dropout_duration``.
"""

from __future__ import annotations

import random
from collections import deque
from dataclasses import dataclass

from .config import MocapConfig
from .quat import Quat, Vec, from_rotation_vector, multiply, normalize


@dataclass(frozen=True)
class MocapSample:
    """One observation, ENU/FLU, stamped with the simulation time it was captured at."""

    capture_time: float
    position: Vec
    attitude: Quat
    velocity: Vec  # world ENU
    rates: Vec  # body FLU


Pose = tuple[Vec, Quat, Vec, Vec]  # position, attitude, velocity, rates


def _lerp(a: Vec, b: Vec, s: float) -> Vec:
    return (a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, a[2] + (b[2] - a[2]) * s)


def _interpolate(before: Pose, after: Pose, s: float) -> Pose:
    if s >= 1.0:
        return after
    q0, q1 = before[1], after[1]
    if q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3] < 0.0:
        q1 = (-q1[0], -q1[1], -q1[2], -q1[3])
    q = normalize(tuple(q0[i] + (q1[i] - q0[i]) * s for i in range(4)))
    return (_lerp(before[0], after[0], s), q, _lerp(before[2], after[2], s),
            _lerp(before[3], after[3], s))


class Mocap:
    """Produces samples at ``config.rate``; :meth:`due` hands out the ones whose latency passed."""

    def __init__(self, config: MocapConfig, rng: random.Random) -> None:
        self.config = config
        self.rng = rng
        self.period = 1.0 / config.rate
        self.tick = 1
        self.next_capture = self.period
        self.queue: deque[tuple[float, MocapSample]] = deque()
        self.in_dropout = False
        samples_per_burst = max(1.0, config.dropout_duration * config.rate)
        self.p_recover = 1.0 / samples_per_burst
        r = config.dropout_rate
        self.p_drop = min(1.0, r * self.p_recover / (1.0 - r)) if r > 0 else 0.0
        self.captured = 0
        self.dropped = 0

    def observe(self, t0: float, before: Pose, t1: float, after: Pose) -> None:
        """Capture every sample due in (t0, t1], the truth interpolated to its exact time.

        ``before`` and ``after`` are (position, attitude, velocity, rates) at t0 and t1, so the
        capture grid is exact whatever the physics rate is.
        """
        while self.next_capture <= t1 + 1e-9:
            tc = self.next_capture
            self.tick += 1
            self.next_capture = self.tick * self.period
            a = (tc - t0) / (t1 - t0) if t1 > t0 else 1.0
            a = min(1.0, max(0.0, a))
            self._capture(tc, *_interpolate(before, after, a))

    def _capture(self, now: float, position: Vec, attitude: Quat, velocity: Vec,
                 rates: Vec) -> None:
        self.captured += 1
        rng = self.rng
        if self.in_dropout:
            if rng.random() < self.p_recover:
                self.in_dropout = False
        elif self.p_drop > 0.0 and rng.random() < self.p_drop:
            self.in_dropout = True
        if self.in_dropout:
            self.dropped += 1
            return
        c = self.config
        g = rng.gauss
        sp, sa, sv, sr = c.position_noise, c.attitude_noise, c.velocity_noise, c.rate_noise
        noisy_q = attitude
        if sa > 0.0:
            noisy_q = normalize(multiply(attitude, from_rotation_vector(
                g(0.0, sa), g(0.0, sa), g(0.0, sa))))
        sample = MocapSample(
            capture_time=now,
            position=(position[0] + g(0.0, sp), position[1] + g(0.0, sp),
                      position[2] + g(0.0, sp)) if sp > 0 else position,
            attitude=noisy_q,
            velocity=(velocity[0] + g(0.0, sv), velocity[1] + g(0.0, sv),
                      velocity[2] + g(0.0, sv)) if sv > 0 else velocity,
            rates=(rates[0] + g(0.0, sr), rates[1] + g(0.0, sr),
                   rates[2] + g(0.0, sr)) if sr > 0 else rates,
        )
        self.queue.append((now + c.latency, sample))

    def set_period(self, period: float) -> None:
        """Change the capture rate (SET_MESSAGE_INTERVAL on ODOMETRY), keeping the grid exact."""
        self.tick = int(self.next_capture / period)
        self.period = period

    def due(self, now: float) -> list[MocapSample]:
        """Samples whose latency has elapsed by ``now``, oldest first."""
        out = []
        q = self.queue
        while q and q[0][0] <= now + 1e-9:
            out.append(q.popleft()[1])
        return out
