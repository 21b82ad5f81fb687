"""Numba set-up shared by the compiled kernels: a writable cache and a monotonic clock.

Why: the kernels are compiled with ``cache=True`` so that a second process starts in well under a
second. Numba writes its cache next to the source by default; when the package directory is
read-only (an installed wheel, a read-only checkout) we point ``NUMBA_CACHE_DIR`` at a per-user
cache folder *before* numba reads its configuration. The clock lets the compiled solver honour a
wall-time budget without returning to Python between iterations.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path


def _choose_cache_dir() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    package_dir = Path(__file__).resolve().parent
    probe = package_dir / "__pycache__"
    try:
        probe.mkdir(exist_ok=True)
        if os.access(probe, os.W_OK):
            return
    except OSError:
        pass
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    target = Path(base) / "aerial-print" / "numba"
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:
        target = Path(tempfile.gettempdir()) / "aerial-print-numba"
        target.mkdir(parents=True, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(target)


def _drop_stale_cache() -> None:
    """Numba re-checks a cached function against its own file only: ``panoc.py`` keeps old
    copies of the kernels it inlined after ``kernels.py`` changes. So the whole package's
    cache is dropped whenever any of its compiled sources changes."""
    package_dir = Path(__file__).resolve().parent
    sources = sorted(package_dir.glob("*.py"))
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()[:16]
    cache = Path(os.environ.get("NUMBA_CACHE_DIR") or package_dir / "__pycache__")
    stamp = cache / "aerial_print_control.stamp"
    try:
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for stale in list(cache.rglob("*.nbi")) + list(cache.rglob("*.nbc")):
            if stale.name.split(".")[0] in {p.stem for p in sources}:
                stale.unlink(missing_ok=True)
        cache.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass  # an unwritable cache only costs compile time


_choose_cache_dir()
_drop_stale_cache()

import numba  # noqa: E402  (must come after the cache directory is chosen)
import numpy as np  # noqa: E402
from numba import types  # noqa: E402

if os.environ.get("NUMBA_CACHE_DIR") and not numba.config.CACHE_DIR:
    numba.core.config.reload_config()  # numba was imported earlier by someone else

# clock_gettime(CLOCK_MONOTONIC, &ts), linked by symbol name so cached code stays valid.
_clock_gettime = types.ExternalFunction("clock_gettime", types.intc(types.intc, types.voidptr))
_CLOCK_MONOTONIC = 1


@numba.njit(cache=True)
def monotonic_seconds() -> float:
    """The same clock as ``time.monotonic()``, callable from compiled code."""
    ts = np.zeros(2, np.int64)
    _clock_gettime(_CLOCK_MONOTONIC, ts.ctypes)
    return ts[0] + ts[1] * 1e-9
