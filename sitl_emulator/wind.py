"""Wind: a mean plus gusts as a seeded first-order Gauss-Markov process per axis."""

from __future__ import annotations

import math
import random

from .quat import Vec


class Wind:
    """Ornstein-Uhlenbeck gusts: stationary std ``gust_std``, correlation time ``tau``."""

    def __init__(self, mean: Vec, gust_std: float, tau: float, rng: random.Random) -> None:
        self.mean = mean
        self.gust_std = gust_std
        self.tau = tau
        self.rng = rng
        self.gust = [rng.gauss(0.0, gust_std) if gust_std > 0 else 0.0 for _ in range(3)]

    def step(self, dt: float) -> Vec:
        """Advance by ``dt`` and return the wind velocity (ENU, m/s)."""
        if self.gust_std > 0.0:
            a = math.exp(-dt / self.tau)
            s = self.gust_std * math.sqrt(1.0 - a * a)
            g = self.gust
            gauss = self.rng.gauss
            g[0] = a * g[0] + s * gauss(0.0, 1.0)
            g[1] = a * g[1] + s * gauss(0.0, 1.0)
            g[2] = a * g[2] + 0.5 * s * gauss(0.0, 1.0)
        return self.velocity

    @property
    def velocity(self) -> Vec:
        m, g = self.mean, self.gust
        return (m[0] + g[0], m[1] + g[1], m[2] + g[2])
