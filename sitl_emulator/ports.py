"""Finding free UDP ports, so that tests and parallel runs never fight over 14540."""

from __future__ import annotations

import random
import socket

from .errors import SitlNetworkError


def udp_block_free(base: int, count: int, host: str = "127.0.0.1") -> bool:
    """Whether the ``count`` UDP ports from ``base`` can all be bound on ``host`` right now."""
    socks = []
    try:
        for port in range(base, base + count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def free_udp_port_block(count: int, host: str = "127.0.0.1", attempts: int = 200,
                        preferred: int | None = None) -> int:
    """The first of ``count`` consecutive UDP ports that are free right now on ``host``:
    ``preferred`` if that block is free (a mission's configured ports), else a random one."""
    if preferred is not None and udp_block_free(preferred, count, host):
        return preferred
    rng = random.Random()
    for _ in range(attempts):
        base = rng.randrange(20000, 60000 - count)
        if udp_block_free(base, count, host):
            return base
    raise SitlNetworkError(f"no block of {count} free UDP ports found on {host}")
