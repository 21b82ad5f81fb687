"""How a run ended, for ``summary.json`` and the exit code of ``groundstation run``.

Why its own rule: scripts and CI judge a print by the exit code alone, so "every chunk printed"
must not hide an error (a geofence breach, a UAV out of the print, the safety monitor acting).

| outcome | exit code | meaning |
|---------|-----------|---------|
| ``completed`` | 0 | every chunk printed, no error |
| ``completed_with_errors`` | 10 | every chunk printed, but something went wrong on the way |
| ``aborted`` | 11 | not every chunk printed (stopped, emergency stop, no UAV left) |
"""

from __future__ import annotations

COMPLETED = "completed"
COMPLETED_WITH_ERRORS = "completed_with_errors"
ABORTED = "aborted"
EXIT_CODES = {COMPLETED: 0, COMPLETED_WITH_ERRORS: 10, ABORTED: 11}


def outcome(all_printed: bool, errors: list[str]) -> str:
    """The outcome of a run that printed everything (``all_printed``) with ``errors``."""
    if not all_printed:
        return ABORTED
    return COMPLETED_WITH_ERRORS if errors else COMPLETED


def exit_code(summary: dict) -> int:
    """The exit code for a run's summary (an old summary without an outcome: judged anew)."""
    name = summary.get("outcome") or outcome(bool(summary.get("completed")),
                                              list(summary.get("errors", [])))
    return EXIT_CODES[name]
