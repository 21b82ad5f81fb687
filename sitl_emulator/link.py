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

# Messages a ground station waits on (commands and parameters, and the vehicle's replies).
# Strict lockstep lets the clock run on while one of these is delayed on the link: the clock
# waiting for an answer that waits for the clock would stall it for good.
_SYNC_IDS = (frozenset({75, 76, 20, 21, 23}),  # COMMAND_INT/LONG, PARAM_REQUEST_*/SET
             frozenset({77, 22}))  # COMMAND_ACK, PARAM_VALUE
DEBUG_VECT_ID = 250  # strict lockstep's answers (sitl_emulator/lockstep.py)


def message_id(data: bytes) -> int | None:
    """MAVLink message id of the (first) frame in ``data``; None if it is not MAVLink."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return None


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
        self._sync_queued = [0, 0]  # delayed datagrams a ground station waits on, per direction
        # the clock stands still (waiting for the ground stations before the start, or heartbeats
        # sent by the wall clock): what is sent is not delayed, as sim-time delays cannot elapse
        self.clock_frozen = False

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
        if not self.delays or self.clock_frozen:
            c.passed[direction] += 1
            return True
        delay = self.latency + (self.rng.random() * self.jitter if self.jitter > 0 else 0.0)
        sync = message_id(data) in _SYNC_IDS[direction]
        heapq.heappush(self._queues[direction], (now + delay, next(self._order), data, sync))
        self._sync_queued[direction] += sync
        c.delayed[direction] += 1
        return False

    def sync_in_flight(self) -> bool:
        """True while a command or parameter message, or a reply to one, is delayed on the
        link (strict lockstep does not hold the clock for it: see _SYNC_IDS)."""
        return self._sync_queued[0] > 0 or self._sync_queued[1] > 0

    def due(self, direction: int, now: float) -> list[bytes]:
        """Delayed datagrams whose delivery time has come, in delivery order.

        A datagram still in flight when the link drops is lost with it.
        """
        queue = self._queues[direction]
        out = []
        down = self.is_down(now)
        while queue and queue[0][0] <= now + 1e-12:
            _, _, data, sync = heapq.heappop(queue)
            self._sync_queued[direction] -= sync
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
        self._sync_queued = [0, 0]
