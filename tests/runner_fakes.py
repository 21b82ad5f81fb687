"""Fakes of what the runner reads of its vehicles (link, pilot, reference path), for the unit
tests of the runner's decisions: each fake holds only what a test sets, on a clock the test moves.
The runner, its allocator, policy and recorder are the real ones."""

from __future__ import annotations

import asyncio
import dataclasses
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from groundstation.fleet.flight.legs import Leg
from groundstation.fleet.run.runner import MissionRunner, PreparedChunk, UavRuntime
from groundstation.fleet.scheduling.allocation import UavRecord, UavState
from groundstation.mission import load_mission
from groundstation.recording.run_log import RunLog


class FakePath:
    """A straight, timed reference from ``a`` to ``b`` over ``duration`` s, ``layers`` layers."""

    def __init__(self, a, b, duration: float = 10.0, layers: int = 4) -> None:
        self.a, self.b = np.asarray(a, float), np.asarray(b, float)
        self.duration = duration
        self._layers = list(range(layers))
        self.p = np.array([self.a, self.b])

    def sample(self, t):
        s = np.clip(np.asarray(t, float) / self.duration, 0.0, 1.0)[:, None]
        return self.a + s * (self.b - self.a), np.repeat(
            ((self.b - self.a) / self.duration)[None, :], len(s), axis=0)

    def layers(self) -> list[int]:
        return self._layers

    def layer_span(self, layer: int) -> tuple[float, float]:
        """Each layer takes an equal share of the duration."""
        k = self._layers.index(layer)
        share = self.duration / len(self._layers)
        return k * share, (k + 1) * share

    def layer_at(self, t: float) -> int:
        return self._layers[min(len(self._layers) - 1, int(t / self.duration * len(self._layers)))]

    def extruding_at(self, t: float) -> bool:
        return True

    def from_layer(self, layer: int) -> FakePath:
        return FakePath(self.a, self.b, self.duration * (1 - layer / len(self._layers)),
                        len(self._layers) - layer)


class FakeLink:
    """What the runner reads of a vehicle link: latest odometry and status, on our clock."""

    def __init__(self, position, t: float = 0.0) -> None:
        self.latest = SimpleNamespace(t=t, position=np.asarray(position, float), roll=0.0,
                                      pitch=0.0)
        self.status = SimpleNamespace(battery_fraction=1.0, material_fraction=1.0, armed=False,
                                      flight_mode="HOLD", battery_voltage=16.0,
                                      last_odometry_wall=time.monotonic(), odometry_count=1,
                                      extruder_on=False)
        self.last_rx_wall = time.monotonic()
        self.setpoints_sent = 0
        self.commands: list[str] = []

    def move(self, position=None, dt: float = 0.0) -> None:
        if position is not None:
            self.latest.position = np.asarray(position, float)
        self.latest.t += dt

    async def land(self) -> None:
        self.commands.append("land")
        self.status.armed = False


class FakePilot:
    """The pilot's face to the runner: its leg, hold state and statistics."""

    def __init__(self, link: FakeLink) -> None:
        self.link = link
        self.leg = None
        self.held = False
        self.backing = False
        self.streaming = True
        self.layer = -1
        self.reference = None
        self.tracking_error = 0.0
        self.leg_progress = 0.0
        self.hold_time = 0.0
        self.stalled_s = 0.0  # s the leg has gone without new ground (a test sets it)
        self.stats = SimpleNamespace(solve_times=[])
        self.stopped = False
        self.flown: list[Leg] = []
        self._printing: asyncio.Event | None = None

    async def wait_until(self, t: float, timeout: float | None = None) -> None:
        """As the pilot's: returns once the vehicle clock reached ``t``. A test moves the clock
        where the time matters; a wait it does not move the clock for passes at once, so this
        vehicle's clock stands at ``t`` afterwards (what the fleet's checks then read)."""
        await asyncio.sleep(0)
        if self.link.latest is not None and self.link.latest.t < t:
            self.link.latest.t = t

    def release_clock(self) -> None:
        """As the pilot's: the fake clock is never held."""

    def control_instant(self, t: float) -> float:
        """As the pilot's: a control instant at every time (a test moves the clock)."""
        return t

    async def wait_vehicle_time(self, seconds: float, timeout: float | None = None) -> None:
        """As the pilot's: a poll interval; the test moves the clock, so this only yields
        (briefly, so that a polling loop does not spin)."""
        await asyncio.sleep(0.01)

    def abort_leg(self, reason: str, error: type = Exception) -> bool:
        """As the pilot's: ends the leg being flown (a test flies none), False if none."""
        self.aborted = reason
        return False

    def set_held(self, held: bool, back: bool = False) -> None:
        self.held, self.backing = held, held and back

    async def fly(self, leg: Leg) -> Leg:
        """As the pilot's, flown at once, except a print leg: that one flies until a test
        calls :meth:`finish` or the runner :meth:`suspend_leg` (a test moves the clock)."""
        self.flown.append(leg)
        self.leg = leg
        leg.t0 = self.link.latest.t - leg.start_s
        if leg.kind == "print":
            self._printing = asyncio.Event()
            await self._printing.wait()
        return leg

    def finish(self) -> None:
        self._printing.set()

    def suspend_leg(self) -> bool:
        """As the pilot's: ends the print leg where it is, noting how far it got."""
        if self._printing is None or self._printing.is_set():
            return False
        self.leg.suspended_at = self.link.latest.t - self.leg.t0
        self._printing.set()
        return True

    async def stop(self) -> None:
        self.stopped = True

    def log_status(self) -> None:
        pass


def flying_leg(kind: str, path: FakePath, t0: float = 0.0) -> Leg:
    return Leg(kind, path, t0=t0)


def airborne(runner: MissionRunner, name: str, leg: Leg, chunk: int | None) -> None:
    u = runner.uavs[name]
    u.airborne = True
    u.pilot.leg = leg
    u.record.current_chunk = chunk
    u.record.state = UavState.PRINTING if chunk is not None else UavState.IDLE


def fake_runner(mission_path: Path, run_dir: Path, log: RunLog, positions,
                allocation: str = "parallel", spacing: float = 3.0,
                **run_changes) -> MissionRunner:
    """A runner over two square chunks ``spacing`` m apart, with fake UAVs ``uav1``/``uav2``
    at ``positions``."""
    mission = load_mission(mission_path)
    mission = dataclasses.replace(mission, run=dataclasses.replace(
        mission.run, allocation=allocation, **run_changes))
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0.2]], float)
    chunks = [PreparedChunk(i, i, (), FakePath([spacing * i, 0, 1.0],
                                               [spacing * i + 1, 0, 1.0]),
                            4, 0.005, 0.2, np.zeros((0, 3)), verts + [spacing * i, 0, 0],
                            np.array([[0, 1, 2]]))
              for i in range(2)]
    runner = MissionRunner(mission, chunks, run_dir, log, [], lambda: None, 0.2)
    for i, (s, p) in enumerate(zip(mission.fleet.uavs, positions)):
        link = FakeLink(p)
        record = UavRecord(s.name, material_m3=s.material_m3,
                           material_capacity_m3=s.material_m3)
        runner.uavs[s.name] = UavRuntime(i, s.name, np.asarray(s.base, float), link,
                                         FakePilot(link), record)
        runner.state.uavs[s.name] = SimpleNamespace()
    return runner
