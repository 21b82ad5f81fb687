"""The operator's commands to a running mission: pause or resume one UAV, call it home,
stop the print, emergency stop.

They only set flags the sorties read at their next decision (and, for the emergency stop, send
extruder-off and land to every vehicle at once), so they are safe to call from the front ends'
command path on the run's loop.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import TYPE_CHECKING

from ...errors import FleetError
from ..link import estop_marker
from .runtime import (
    UavRuntime,
)

if TYPE_CHECKING:
    from .runner import MissionRunner


def vehicles(self: MissionRunner) -> list[str]:
    """The connected UAVs' names, in the order they connected (none before the connection)."""
    return list(self.uavs)


def request_stop(self: MissionRunner, reason: str = "stop requested") -> None:
    """Stop printing: extruders off, everyone home and landed, log closed."""
    if not self._stop.is_set():
        self._event("warning", f"{reason}: extruders off, all UAVs return to base")
    self._stop.set()
    self._changed.set()


def emergency_stop(self: MissionRunner) -> list[str]:
    """Extruders off and every vehicle lands where it is, now; returns the vehicles."""
    names = list(self.uavs)
    if not self._estop:  # the outcome says why the print did not complete
        self.errors.append("emergency stop: extruders off, every UAV landed where it was")
    self._estop = True
    self._event("error", "EMERGENCY STOP: extruders off, landing in place: "
                + ", ".join(names))
    self._stop.set()
    self._changed.set()
    for u in self.uavs.values():  # no print leg may switch an extruder on again
        u.pilot.extruder_commanded = False
        u.pilot.abort_leg("emergency stop")
        u.pilot.hold_here()
    token = estop_marker.read_estop_request(self.run_dir)
    with contextlib.suppress(RuntimeError):  # no running loop: nothing flies either
        task = asyncio.get_running_loop().create_task(self._estop_now(token),
                                                      name="emergency-stop")
        self._estop_tasks.add(task)
        task.add_done_callback(self._estop_tasks.discard)
    return names


async def _estop_now(self: MissionRunner, token: str | None) -> None:
    """Extruder off and land, to every vehicle at once, without waiting for the sorties
    to unwind; the answers go to ``groundstation estop`` (estop_marker), which therefore
    never needs the vehicles' ports while this ground station holds them."""
    async def one(u: UavRuntime) -> dict:
        answer = {"name": u.name}
        for what, command in (("extruder off", lambda: u.link.set_extruder(False)),
                              ("land", u.link.land)):
            try:
                await asyncio.wait_for(command(), timeout=5.0)
                answer[what] = "acked"
                if what == "extruder off":
                    u.pilot.extruder_confirmed = False
                    u.pilot.emitter.reset()
            except TimeoutError:
                answer[what] = "no answer"
            except FleetError as exc:
                answer[what] = f"refused ({exc.message})"
        return answer

    answers = await asyncio.gather(*(one(u) for u in self.uavs.values()))
    with contextlib.suppress(OSError):
        estop_marker.write_estop_answer(self.run_dir, token, list(answers))
    for a in answers:
        self._event("info", f"{a['name']}: emergency stop: extruder off {a['extruder off']}, "
                            f"land {a['land']}")


def pause(self: MissionRunner, name: str) -> None:
    self.uavs[name].paused = True
    self._event("info", f"{name}: paused (no new chunks)")


def resume(self: MissionRunner, name: str) -> None:
    self.uavs[name].paused = False
    self._changed.set()
    self._event("info", f"{name}: resumed")


def return_to_base(self: MissionRunner, name: str) -> None:
    u = self.uavs[name]
    u.recall = True
    if u.pilot.leg is not None:
        u.pilot.leg.stop_at_layer_end = True
    self._event("info", f"{name}: return to base requested")
