"""The only place that touches MAVSDK-Python's private internals, checked against the versions
it was written for.

MAVSDK-Python 4 has no public API for two things the link needs:

* the synchronous plugin objects behind the asyncio ``System`` (``System._system``,
  ``OffboardAsync._plugin``): the link calls telemetry and offboard setpoints synchronously on
  the hot path, and MAVSDK keeps the last offboard setpoint per plugin instance, so the sync
  calls must go through the async wrapper's own plugin;
* subscribing to odometry with a raw C callback (``Telemetry._lib``, ``_require_handle()``,
  ``_subscriptions``): the Python wrapper builds a dozen objects per sample on its callback
  thread and falls behind at 100 Hz times the simulation speed.

Everything else uses the public API. :func:`check_version` (called when a link connects) refuses
a MAVSDK whose major.minor was not tested with this code, naming this module, instead of failing
obscurely in the middle of a flight; ``pyproject.toml`` and ``constraints.txt`` pin it.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Any

from ...errors import FleetError

TESTED = ("4.1",)  # MAVSDK-Python major.minor versions this adapter was checked against


def check_version() -> str:
    """The installed MAVSDK-Python version; FleetError if this adapter does not know it."""
    try:
        installed = version("mavsdk")
    except PackageNotFoundError:
        raise FleetError("MAVSDK-Python is not installed (pip install -e '.[test]')") from None
    if ".".join(installed.split(".")[:2]) not in TESTED:
        raise FleetError(f"MAVSDK-Python {installed} is not one this ground station was tested "
                         f"with ({', '.join(TESTED)}); groundstation/fleet/mavsdk_private.py "
                         "uses its internals: check them and add the version there")
    return installed


def sync_system(system: Any) -> Any:
    """The synchronous system inside an asyncio ``mavsdk.System``."""
    return system._system


def sync_offboard(offboard_async: Any) -> Any:
    """The synchronous offboard plugin inside an ``OffboardAsync`` (same setpoint state)."""
    return offboard_async._plugin


def library(telemetry: Any) -> Any:
    """The ctypes handle of ``libcmavsdk`` a sync Telemetry plugin calls."""
    return telemetry._lib


def subscribe_raw(telemetry: Any, subscribe: Any, unsubscribe: Any, callback: Any) -> Any:
    """Subscribe a C callback; registered with the plugin so that it is unsubscribed (and kept
    alive) exactly as the wrapper's own subscriptions are. Returns the handle."""
    handle = subscribe(telemetry._require_handle(), callback, None)
    telemetry._subscriptions[handle] = (callback, unsubscribe)
    return handle
