"""Errors a user of the emulator can cause; the CLI prints them without a traceback."""

from __future__ import annotations


class SitlError(Exception):
    """Base class of the emulator's user-facing errors."""

    exit_code = 2

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class SitlConfigError(SitlError):
    """The configuration file or the command line is invalid; lists every problem found."""

    def __init__(self, problems: list[str], source: str = "config") -> None:
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{source}: {len(self.problems)} problem(s):\n{lines}")


class SitlNetworkError(SitlError):
    """A UDP socket could not be opened (for example the address is unusable)."""

    exit_code = 3
