"""The typed interface the front ends drive a live run through (the Textual console).

The console runs in its own thread and must not reach into the runner's internals: it sees a
run only through :class:`RunControl` (the runner's view and operator commands) and a
:class:`RunningSession` (the run being started, its runner once the vehicles are connected, its
stop). :class:`~groundstation.fleet.run.runner.MissionRunner` and
:class:`~groundstation.session.RunSession` implement them; mypy checks that they do where the
console is given its session factory. Like :mod:`.run_state`, this sits outside ``fleet`` and
``tui`` so that neither imports the other.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from .run_state import RunState


@runtime_checkable
class RunControl(Protocol):
    """What a front end may read of a running mission and ask of it."""

    @property
    def state(self) -> RunState:
        """The run's live picture (changed by the run's loop; copy it before drawing)."""
        ...

    def vehicles(self) -> list[str]:
        """The connected UAVs' names (empty until the fleet is connected)."""
        ...

    def pause(self, name: str) -> None:
        """``name`` finishes its chunk and takes no new one."""
        ...

    def resume(self, name: str) -> None:
        """``name`` takes chunks again."""
        ...

    def return_to_base(self, name: str) -> None:
        """``name`` ends its current layer and flies home."""
        ...

    def request_stop(self, reason: str = "stop requested") -> None:
        """Stop printing: extruders off, everyone home and landed."""
        ...

    def emergency_stop(self) -> list[str]:
        """Extruders off and every vehicle lands where it is; the vehicles told."""
        ...


class RunningSession(Protocol):
    """A run being started by a front end: planned, sliced and flown by ``run()``."""

    @property
    def runner(self) -> RunControl | None:
        """The run's control once the vehicles are being connected, None before."""
        ...

    @property
    def prepared(self) -> Any:
        """The plan and slices once prepared (``session.Prepared``), None before."""
        ...

    def request_stop(self, reason: str = "stop requested") -> None:
        """Stop the run (before take-off: it never flies)."""
        ...

    async def run(self) -> dict[str, Any]:
        """Plan, slice, fly and record; the run's summary."""
        ...
