"""CPU burner processes: load the machine the way other work does, and always end by themselves.

Each burner is a separate process spinning on arithmetic for at most ``seconds`` of wall time
(it checks the clock itself, so a crashed parent cannot leave it running), and the context
manager terminates them on exit. Used by benchmarks/load.py and by the CI's loaded re-run of
the flight tests (``python scripts/burners.py K SECONDS -- command ...``).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import subprocess
import sys
import time
from collections.abc import Iterator


def _burn(seconds: float) -> None:
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        for i in range(20000):
            x = (x * 31 + i) % 1000003


@contextlib.contextmanager
def burners(count: int, seconds: float) -> Iterator[list[mp.Process]]:
    """``count`` burner processes for at most ``seconds`` each (ended on exit anyway)."""
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_burn, args=(seconds,), daemon=True) for _ in range(count)]
    for p in procs:
        p.start()
    try:
        yield procs
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(timeout=5.0)


def main(argv: list[str]) -> int:
    """``burners.py K SECONDS -- command...``: run the command with K burners going."""
    if len(argv) < 4 or argv[2] != "--":
        print("usage: burners.py K SECONDS -- command ...", file=sys.stderr)
        return 2
    count, seconds = int(argv[0]), float(argv[1])
    with burners(count, seconds):
        return subprocess.call(argv[3:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
