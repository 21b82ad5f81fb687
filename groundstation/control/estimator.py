"""What the pilot asks of a disturbance estimator, whichever the mission's ``[nmpc] estimator``
names (the integrating observer or the Kalman filter): one typed face instead of probing the
object for optional methods."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class DisturbanceEstimator(Protocol):
    """An estimate of the additive acceleration disturbance d (ENU, m/s^2) from odometry."""

    def reset(self) -> None:
        """Forget everything (a new flight: mass, battery and material changed on the pad)."""
        ...

    def observe(self, t: float, x: np.ndarray) -> None:
        """An odometry sample between control steps (vehicle time ``t``, model state ``x``);
        an estimator that only works on control steps ignores it."""
        ...

    def estimate(self, t: float, x: np.ndarray) -> np.ndarray:
        """Update with the state of a control step; the estimate d (3,)."""
        ...

    def applied(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """The input ``u`` sent from state ``x`` at ``t`` (the next prediction starts there)."""
        ...
