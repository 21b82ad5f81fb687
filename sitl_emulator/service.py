"""The ground crew: swaps the battery and refills the material of a vehicle resting on its pad.

Real prints land a UAV to renew its pack and material; the emulator does it for the vehicle
that has been disarmed on the ground for ``service_time`` seconds (0: never), and says so in a
STATUSTEXT, so that a ground station sees the renewal through telemetry alone.
"""

from __future__ import annotations


class GroundCrew:
    """Tracks how long a vehicle has rested disarmed on the ground; renews it when due."""

    def __init__(self, service_time: float) -> None:
        self.service_time = service_time
        self._resting_since: float | None = None
        self.services = 0

    def step(self, now: float, resting: bool, needs_service: bool) -> bool:
        """True when the vehicle is due for (and gets) a service at ``now``."""
        if self.service_time <= 0 or not resting:
            self._resting_since = None
            return False
        if self._resting_since is None:
            self._resting_since = now
        if needs_service and now - self._resting_since >= self.service_time:
            self._resting_since = None
            self.services += 1
            return True
        return False
