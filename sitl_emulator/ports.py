"""Finding free UDP ports, so that tests and parallel runs never fight over 14540."""

from __future__ import annotations

import random
import socket

from .errors import SitlNetworkError


def free_udp_port_block(count: int, host: str = "127.0.0.1", attempts: int = 200) -> int:
    """The first of ``count`` consecutive UDP ports that are free right now on ``host``."""
    rng = random.Random()
    for _ in range(attempts):
        base = rng.randrange(20000, 60000 - count)
        socks = []
        try:
            for port in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, port))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        return base
    raise SitlNetworkError(f"no block of {count} free UDP ports found on {host}")
