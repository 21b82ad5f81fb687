"""The safety monitor of one UAV: a failure detector in the spirit of PX4's, for printing.

Why a module of its own: the pilot's job is to fly the reference; deciding that the flight has
gone wrong and what to do about it is a separate rule, tested on its own. The monitor is fed
every control step (vehicle time, errors, the NMPC's verdict) and answers with a stage:

1. ``EXTRUDER_OFF``: the extruder tip is further than ``extrude_error_max`` from where it should
   be. The extruder goes off at once and no marker is placed while it is over the limit; the
   print goes on and extrudes again once the tip is back within 80 % of the limit.
2. ``HOLD``: the body is further than ``hold_error_max`` from its reference, or the NMPC failed
   or ran out of time ``nmpc_failures_max`` steps in a row. The reference stops where it is
   (position hold), the extruder stays off; back within 80 % of the limit with a working NMPC,
   the print goes on.
3. ``ABORT``: held for ``recover_time`` of vehicle time without recovering. The sortie ends at
   its layer and the chunk is handed over (the runner's interruption path).

Every change of stage is reported once through ``on_event`` (the log's event list): the extruder
going off as a warning (the print goes on with a gap, counted in summary.json), a hold and an
ended sortie as errors (the run then counts as completed with errors, fleet/run/outcome.py).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

from ...mission.schema import RunSettings

RECOVER_FRACTION = 0.8  # errors must fall below this fraction of a limit to count as recovered


class Stage(enum.IntEnum):
    NORMAL = 0
    EXTRUDER_OFF = 1
    HOLD = 2
    ABORT = 3


@dataclass(frozen=True)
class SafetyLimits:
    """The monitor's thresholds (the mission's ``[run]`` keys of the same names)."""

    extrude_error_max: float = 0.05  # m, extruder tip
    hold_error_max: float = 0.3  # m, body
    nmpc_failures_max: int = 5  # NMPC steps in a row that failed or ran out of time
    recover_time: float = 3.0  # s of vehicle time held before the sortie is ended

    @classmethod
    def from_run(cls, run: RunSettings) -> SafetyLimits:
        return cls(run.extrude_error_max, run.hold_error_max, run.nmpc_failures_max,
                   run.recover_time)


class SafetyMonitor:
    """See the module docstring. ``on_event(t, level, text)`` receives each change of stage."""

    def __init__(self, limits: SafetyLimits,
                 on_event: Callable[[float, str, str], None] | None = None) -> None:
        self.limits = limits
        self.on_event = on_event
        self.tip_over = False  # the tip error is over extrude_error_max
        self.hold_since: float | None = None  # vehicle time the hold began
        self.failures_in_row = 0
        self.aborted = False
        self.events = 0
        self._hold_reason = ""

    @property
    def stage(self) -> Stage:
        if self.aborted:
            return Stage.ABORT
        if self.hold_since is not None:
            return Stage.HOLD
        return Stage.EXTRUDER_OFF if self.tip_over else Stage.NORMAL

    @property
    def extruder_allowed(self) -> bool:
        return not self.tip_over and self.hold_since is None and not self.aborted

    @property
    def holding(self) -> bool:
        return self.hold_since is not None and not self.aborted

    def reset(self) -> None:
        """A new leg: the monitor starts afresh (a previous abort has been dealt with)."""
        self.tip_over = False
        self.hold_since = None
        self.failures_in_row = 0
        self.aborted = False

    def tip_sample(self, t: float, tip_error: float | None) -> bool:
        """Check the tip between control steps (every odometry sample while extruding);
        True when a marker may be placed."""
        if tip_error is not None and tip_error > self.limits.extrude_error_max \
                and not self.tip_over:
            self._tip(t, tip_error, True)
        return self.extruder_allowed

    def step(self, t: float, body_error: float, tip_error: float | None,
             nmpc_ok: bool) -> Stage:
        """One control step: errors in metres (``tip_error`` None when not printing)."""
        lim = self.limits
        if self.aborted:
            return Stage.ABORT
        if tip_error is not None:
            if tip_error > lim.extrude_error_max and not self.tip_over:
                self._tip(t, tip_error, True)
            elif self.tip_over and tip_error < RECOVER_FRACTION * lim.extrude_error_max:
                self._tip(t, tip_error, False)
        elif self.tip_over:
            self._tip(t, float("nan"), False)
        self.failures_in_row = 0 if nmpc_ok else self.failures_in_row + 1
        failing = self.failures_in_row >= lim.nmpc_failures_max
        if self.hold_since is None:
            if body_error > lim.hold_error_max or failing:
                self.hold_since = t
                self._hold_reason = (f"body error {body_error:.2f} m over "
                                     f"{lim.hold_error_max:g} m" if body_error > lim.hold_error_max
                                     else f"NMPC failed {self.failures_in_row} steps in a row")
                self._say(t, "error", f"safety: position hold ({self._hold_reason}), "
                                      "extruder off")
        else:
            recovered = (body_error < RECOVER_FRACTION * lim.hold_error_max
                         and self.failures_in_row == 0)
            if recovered:
                self._say(t, "warning", f"safety: recovered after {t - self.hold_since:.2f} s "
                                        "of hold, going on")
                self.hold_since = None
            elif t - self.hold_since > lim.recover_time:
                self.aborted = True
                self._say(t, "error", f"safety: not recovered within {lim.recover_time:g} s "
                                      f"({self._hold_reason}): sortie ends, chunk handed over")
        return self.stage

    def _tip(self, t: float, error: float, over: bool) -> None:
        self.tip_over = over
        if over:
            self._say(t, "warning", f"safety: extruder off, tip error {100 * error:.1f} cm over "
                                  f"{100 * self.limits.extrude_error_max:g} cm")
        else:
            self._say(t, "info", "safety: tip back on its path, extruder allowed again")

    def _say(self, t: float, level: str, text: str) -> None:
        self.events += 1
        if self.on_event is not None:
            self.on_event(t, level, text)
