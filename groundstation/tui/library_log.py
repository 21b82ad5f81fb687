"""Keep the flight libraries' own log lines off the console's screen.

MAVSDK's C library prints its log to the process's stderr, which is also the terminal Textual
draws on: every "Armed by external command" line would tear the picture. While the console runs,
those lines are taken from MAVSDK's log hook instead and handed to the console's event log
(warnings and errors only; debug and info lines are dropped).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

LEVELS = ("debug", "info", "warning", "error")  # MAVSDK's LogLevel order


class LibraryLog:
    """Thread-safe buffer of (level, text) lines; MAVSDK calls in from its own threads."""

    def __init__(self, keep: int = 200) -> None:
        self._lines: deque[tuple[str, str]] = deque(maxlen=keep)
        self._lock = threading.Lock()
        self.captured = False

    def add(self, level: str, text: str) -> None:
        with self._lock:
            self._lines.append((level, text))

    def drain(self) -> list[tuple[str, str]]:
        """The lines since the last drain, oldest first."""
        with self._lock:
            out = list(self._lines)
            self._lines.clear()
        return out


def capture_mavsdk(sink: LibraryLog, min_level: str = "warning") -> Callable[[], None]:
    """Route MAVSDK's log to ``sink`` instead of stderr; returns the function that undoes it.

    Does nothing (and returns a no-op) when MAVSDK is not installed.
    """
    try:
        from mavsdk import logging as mavsdk_logging
    except ImportError:
        return lambda: None
    floor = LEVELS.index(min_level)

    def on_line(level: int, message: str, _file: str | None, _line: int) -> bool:
        index = min(max(int(level), 0), len(LEVELS) - 1)
        if index >= floor:
            sink.add(LEVELS[index], f"MAVSDK: {message}")
        return True  # True: MAVSDK does not print it

    mavsdk_logging.log_subscribe(on_line)
    sink.captured = True

    def release() -> None:
        mavsdk_logging.log_unsubscribe()
        sink.captured = False

    return release
