"""What the runner keeps and the constants its parts share: the prepared chunks, the per-UAV
runtime record, the two failures a sortie can end in, and the wall-time bounds.

Kept apart from :mod:`.runner` so that every part of the run (sortie, recovery, monitor, ...)
imports its data without importing the runner that composes them.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

import numpy as np

from ...errors import FleetError
from ..flight.legs import ChunkPath
from ..flight.pilot import Pilot
from ..link.vehicle_link import VehicleLink
from ..link.vehicle_state import Odometry
from ..scheduling.allocation import UavRecord

BASE_HOVER = 1.0  # m above the pad while idle in the air
MAX_SORTIE_FAILURES = 3  # a UAV whose sorties keep failing leaves the print
SERVICED = 0.95  # battery and material fractions of a serviced UAV (the crew's threshold)
MONITOR_PERIOD = 0.02  # s of wall time between link and geofence checks
# s of wall time the live rule waits at most for the clock's next step: a stalled clock
# (no odometry) must not stop the checks of the UAVs still flying
DECONFLICT_WALL_MAX = 0.1
HELD_REPORT_AFTER = 60.0  # s of vehicle time held by the live rule before the operator is told
INHERITED = "earlier run"  # the "uav" of a chunk event a resumed run inherited
REJECTIONS_LOGGED = 10  # implausible odometry samples logged one by one per UAV
OFF_CHUNK_TOLERANCE = 0.15  # m: a marker farther than this from its chunk's tip path is off
LINK_LOST_FLOOR = 0.75  # s of wall time: a sped-up emulator may wait 0.5 s for us (lockstep)
EMULATOR_STALL_MAX = 10.0  # s of wall time every emulated vehicle may be silent at once
WALL_BOUND = 5.0  # s of wall time a poll on the vehicle clock waits at most (no odometry)
PREFLIGHT_AT = 0.5  # s of vehicle time: preflight checks run from then (the same on any machine)
START_HOLD_WALL = 2.0  # s of wall time the clock may stand at PREFLIGHT_AT for the start


class LinkLost(FleetError):
    """No telemetry from a vehicle for longer than the link timeout."""


class GeofenceBreach(FleetError):
    """A vehicle left the mission's geofence box."""


@dataclass
class PreparedChunk:
    """What the runner needs of one sliced chunk."""

    chunk_id: int
    order: int
    depends_on: tuple[int, ...]
    path: ChunkPath  # the slicer's TimedPath (UAV reference)
    layers: int
    material_m3: float
    top_z: float
    tip_points: np.ndarray  # extruding tip path, for the log's tool-path view
    mesh_vertices: np.ndarray
    mesh_faces: np.ndarray
    seed: bool = False  # a seed chunk of the plan (prints on the ground, first)
    volume_m3: float | None = None  # the plan's volume of the chunk (None: the material's)


@dataclass
class UavRuntime:
    """Everything the runner keeps per UAV."""

    index: int
    name: str
    base: np.ndarray
    link: VehicleLink
    pilot: Pilot
    record: UavRecord
    airborne: bool = False
    task: asyncio.Task | None = None
    battery_at_takeoff: float | None = None
    takeoff_t: float | None = None
    paused: bool = False
    recall: bool = False  # return to base requested by the operator
    failures: int = 0
    stops: list[str] = field(default_factory=list)
    link_lost: bool = False
    lost_wall: float | None = None  # wall clock when the link was declared lost
    lost_t: float = 0.0  # vehicle time of the last sample before the loss
    parked_lost: bool = False  # lost while on the pad: out of the allocation until it is back
    breach: bool = False  # outside the geofence (until it has landed)
    idle_since: float | None = None  # vehicle time it began to hover idle above its pad
    held_since: float | None = None  # vehicle time the live rule began to hold it
    hold_reported: bool = False  # the operator was told of its current long hold
    step_aside: bool = False  # the live rule asked this printer to step aside (policy.step_aside)
    rejoin_wait: tuple[float, str] | None = None  # (stepped aside at, name) while waiting aside
    # set when it is given a chunk on its way home: the way home ends there (parking._fly_home)
    called_away: asyncio.Event = field(default_factory=asyncio.Event)

    @property
    def odometry(self) -> Odometry:
        """The latest odometry of a UAV the runner flies or watches (it has been heard since
        the preflight); a FleetError if there is none, rather than flying on nothing."""
        od = self.link.latest
        if od is None:
            raise FleetError(f"{self.name}: no odometry yet")
        return od
