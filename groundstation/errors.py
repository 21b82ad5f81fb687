"""User-facing errors.

Every failure a user can cause (a bad mesh, a malformed mission, a missing slicer) is raised as a
subclass of :class:`UserError`. The CLI catches exactly these, prints their message and exits with
their code; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class UserError(Exception):
    """An error caused by the user's input, reported without a traceback."""

    exit_code: int = 1

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class MissionError(UserError):
    """The mission file is missing, unreadable or invalid; carries every problem found."""

    exit_code = 2

    def __init__(self, problems: list[str], source: str = "mission") -> None:
        self.problems = list(problems)
        self.source = source
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{source}: {len(self.problems)} problem(s):\n{lines}")


class MeshError(UserError):
    """The mesh cannot be used for printing (unreadable, not watertight, empty, absurd size...)."""

    exit_code = 3


class PlanningError(UserError):
    """The planner cannot produce a plan (for example no UAV can carry any chunk)."""

    exit_code = 4


class SlicingError(UserError):
    """A chunk cannot be sliced, or an external slicer is missing or failed."""

    exit_code = 5


class GcodeError(UserError):
    """Malformed G-code; the message names the file and line."""

    exit_code = 6


class FleetError(UserError):
    """Vehicles cannot be reached, refuse to arm, or the run had to be aborted."""

    exit_code = 7


class LogError(UserError):
    """An MCAP log cannot be opened or is not one of ours."""

    exit_code = 8
