"""Two runs started together never share an emulator's UDP ports (``PortReservation``)."""

from __future__ import annotations

import random

from groundstation.fleet.link.emulator_process import PortReservation


def test_a_block_held_by_one_run_is_skipped_by_the_next_and_free_again_after() -> None:
    preferred = random.Random().randrange(30000, 50000)
    first = PortReservation(preferred, 3)
    second = PortReservation(preferred, 3)  # the ports are still unbound: only the lock tells
    try:
        assert first.base == preferred
        assert not set(range(first.base, first.base + 3)) & set(range(second.base,
                                                                       second.base + 3))
    finally:
        first.release()
        second.release()
    again = PortReservation(preferred, 3)
    try:
        assert again.base == preferred  # released: the preferred block is free again
    finally:
        again.release()
        again.release()  # idempotent
