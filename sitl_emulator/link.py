"""The radio link between one vehicle and the ground station, with its faults.

Why a model of its own: packet loss, latency, jitter and link drops are what make a ground
station lose a vehicle, and they must be reproducible (seeded) and measurable from outside.
Every UDP datagram, in either direction, passes :meth:`LinkModel.admit`, which says when it is
delivered (simulation time) or that it is lost. Delayed datagrams wait in a heap and may be
overtaken by later ones, as over a real network with jitter.
"""

from __future__ import annotations

import heapq
import itertools
import random
from dataclasses import dataclass

from .config import FaultConfig

TO_VEHICLE, FROM_VEHICLE = 0, 1


@dataclass
class LinkCounters:
    """What the link did to the traffic, per direction (index TO_VEHICLE / FROM_VEHICLE)."""

    passed: list[int]
    lost_random: list[int]
    lost_dropped: list[int]
    delayed: list[int]

    @classmethod
    def zero(cls) -> LinkCounters:
        return cls([0, 0], [0, 0], [0, 0], [0, 0])


class LinkModel:
    """Loss, delay and drop windows for one vehicle's link (all off by default)."""

    def __init__(self, faults: FaultConfig, rng: random.Random,
                 drops: list[tuple[float, float]] | None = None) -> None:
        self.loss = (faults.loss_to_vehicle_percent / 100.0,
                     faults.loss_from_vehicle_percent / 100.0)
        self.latency = faults.latency
        self.jitter = faults.jitter
        self.rng = rng
        self.drops: list[tuple[float, float]] = list(drops or [])
        self.counters = LinkCounters.zero()
        self._queues: tuple[list, list] = ([], [])
        self._order = itertools.count()

    @property
    def delays(self) -> bool:
        return self.latency > 0.0 or self.jitter > 0.0

    def drop(self, start: float, duration: float) -> None:
        """Cut the link in both directions from ``start`` for ``duration`` seconds."""
        if duration > 0.0:
            self.drops.append((start, start + duration))

    def is_down(self, now: float) -> bool:
        return any(a <= now < b for a, b in self.drops)

    def admit(self, direction: int, data: bytes, now: float) -> bool:
        """Pass ``data`` through the link at ``now``; True when it goes out immediately.

        False means it was lost, or queued for :meth:`due` to hand out later.
        """
        c = self.counters
        if self.is_down(now):
            c.lost_dropped[direction] += 1
            return False
        loss = self.loss[direction]
        if loss > 0.0 and self.rng.random() < loss:
            c.lost_random[direction] += 1
            return False
        if not self.delays:
            c.passed[direction] += 1
            return True
        delay = self.latency + (self.rng.random() * self.jitter if self.jitter > 0 else 0.0)
        heapq.heappush(self._queues[direction], (now + delay, next(self._order), data))
        c.delayed[direction] += 1
        return False

    def due(self, direction: int, now: float) -> list[bytes]:
        """Delayed datagrams whose delivery time has come, in delivery order.

        A datagram still in flight when the link drops is lost with it.
        """
        queue = self._queues[direction]
        out = []
        down = self.is_down(now)
        while queue and queue[0][0] <= now + 1e-12:
            data = heapq.heappop(queue)[2]
            if down:
                self.counters.lost_dropped[direction] += 1
            else:
                self.counters.passed[direction] += 1
                out.append(data)
        return out

    def forget(self) -> None:
        """Lose everything in flight (the vehicle rebooted)."""
        for q in self._queues:
            q.clear()
