"""The mission runner: connect, print every chunk, come home, leave a full log.

One runner serves both front ends (``groundstation run`` headless and the Textual console): it
exposes a :class:`RunState` to poll and a few commands (pause, resume, return to base, land,
emergency stop). This module only composes the run; each of its jobs lives in a module of its
own, whose functions the class takes as its methods (they share the runner's state):

- :mod:`.commands`: the operator's commands (pause, resume, return to base, the stops);
- :mod:`.connect`: connecting to the vehicles and the preflight checks;
- :mod:`.allocation_loop`: the loop that gives chunks to UAVs and watches their tasks;
- :mod:`.sortie`: one sortie (transit, print, the rest of the chunk handed back);
- :mod:`.manoeuvres`: take-off, transit corridors, landing, everyone home;
- :mod:`.recovery`: a failed sortie, the hand-back of its chunk, a lost link's hand-over;
- :mod:`.live_deconfliction`: the fleet policy's pre-dispatch check, ETA and live hold rule;
- :mod:`.monitor`: link health and the geofence;
- :mod:`.parking`: idle UAVs landing, service on the pad;
- :mod:`.views`: events and the views the front ends poll;
- :mod:`.run_summary`: summary.json.

Flight of one sortie: take off from the base (if on the ground), climb to the UAV's own transit
altitude (altitudes are layered per UAV, one separation apart, so transits never cross at the
same height), cross, descend to the chunk's approach point, print, climb back, return to the
hover point above the base. A UAV that cannot carry the next chunk lands and is serviced
(battery and material renewed by the ground crew, emulated by the SITL after its service time).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from pathlib import Path

from ...control.controller import NmpcController
from ...errors import FleetError
from ...mission import Mission
from ...recording.run_log import RunLog
from ...run_state import ChunkView, RunState
from ..flight.deposit_check import DepositCheck
from ..flight.deposition import MarkerStore
from ..scheduling.allocation import Allocator, Job
from ..scheduling.optimised_plan import PlanChoice, plan_of_record
from ..scheduling.policy import FleetPolicy, print_top
from . import (
    allocation_loop,
    commands,
    connect,
    live_deconfliction,
    manoeuvres,
    monitor,
    parking,
    recovery,
    replanning,
    run_summary,
    sortie,
    views,
)
from .resume import ResumePoint
from .run_summary import write_summary
from .runtime import (
    INHERITED,
    LINK_LOST_FLOOR,
    OFF_CHUNK_TOLERANCE,
    GeofenceBreach,
    LinkLost,
    PreparedChunk,
    UavRuntime,
)

__all__ = ["GeofenceBreach", "LinkLost", "MissionRunner", "PreparedChunk", "UavRuntime",
           "write_summary"]

log = logging.getLogger(__name__)


class MissionRunner:
    """Runs one mission; see the module docstring."""

    # each job of the run is a module of its own; its functions are the runner's methods
    # commands
    vehicles = commands.vehicles
    request_stop = commands.request_stop
    emergency_stop = commands.emergency_stop
    _estop_now = commands._estop_now
    pause = commands.pause
    resume = commands.resume
    return_to_base = commands.return_to_base
    # connect
    _connect = connect._connect
    _preflight = connect._preflight
    preflight_checks = connect.preflight_checks
    # allocation_loop
    _print_all = allocation_loop._print_all
    _wait_changed = allocation_loop._wait_changed
    _pause = allocation_loop._pause
    _clock_tick = allocation_loop._clock_tick
    _fleet_clocks = allocation_loop._fleet_clocks
    _fleet_at = allocation_loop._fleet_at
    _fleet_settled = allocation_loop._fleet_settled
    _release_clocks = allocation_loop._release_clocks
    _stuck = allocation_loop._stuck
    _refresh_records = allocation_loop._refresh_records
    # replanning
    _maybe_replan = replanning._maybe_replan
    # sortie
    _sortie = sortie._sortie
    _print_leg = sortie._print_leg
    _step_aside = sortie._step_aside
    _wait_to_rejoin = sortie._wait_to_rejoin
    _stop_reason = sortie._stop_reason
    # manoeuvres
    _transit_altitude = manoeuvres._transit_altitude
    _transit = manoeuvres._transit
    _ensure_airborne = manoeuvres._ensure_airborne
    _land = manoeuvres._land
    _all_home = manoeuvres._all_home
    # recovery
    _hand_back = recovery._hand_back
    _sortie_failed = recovery._sortie_failed
    _start_recovery = recovery._start_recovery
    _give_back = recovery._give_back
    _release = recovery._release
    _await_link = recovery._await_link
    _fleet_clock = recovery._fleet_clock
    _sleep_vehicle = recovery._sleep_vehicle
    # live_deconfliction
    _sortie_path = live_deconfliction._sortie_path
    _position = live_deconfliction._position
    _planned_pieces = live_deconfliction._planned_pieces
    _home_piece = live_deconfliction._home_piece
    _corridor = live_deconfliction._corridor
    _flying_pieces = live_deconfliction._flying_pieces
    _conflicts = live_deconfliction._conflicts
    _rejoin_clear = live_deconfliction._rejoin_clear
    _eta = live_deconfliction._eta
    _deconflict = live_deconfliction._deconflict
    deconflict_step = live_deconfliction.deconflict_step
    _live_view = live_deconfliction._live_view
    _report_long_hold = live_deconfliction._report_long_hold
    # monitor
    _geofence_box = monitor._geofence_box
    _monitor = monitor._monitor
    _emulator_stall = monitor._emulator_stall
    _behind_the_fleet = monitor._behind_the_fleet
    _on_link_lost = monitor._on_link_lost
    _on_odometry_rejected = monitor._on_odometry_rejected
    _on_link_back = monitor._on_link_back
    _check_geofence = monitor._check_geofence
    # parking
    _park_idle_hoverers = parking._park_idle_hoverers
    _park = parking._park
    _after_sortie = parking._after_sortie
    _fly_home = parking._fly_home
    _needs_service = parking._needs_service
    _service_idle_on_pads = parking._service_idle_on_pads
    _service = parking._service
    _battery_low = parking._battery_low
    # views
    _t = views._t
    _now = views._now
    _chunk_event = views._chunk_event
    _event = views._event
    _on_markers = views._on_markers
    _update_view = views._update_view
    # run_summary
    summary = run_summary.summary

    def __init__(self, mission: Mission, chunks: list[PreparedChunk], run_dir: Path,
                 run_log: RunLog, addresses: list[str],
                 controller_factory: Callable[[], NmpcController],
                 structure_top: float, resume: ResumePoint | None = None,
                 plan_choice: PlanChoice | None = None) -> None:
        self.mission = mission
        self.chunks = {c.chunk_id: c for c in chunks}
        # every chunk's world-grid layers, once (the views ask several times a second)
        self.chunk_layers = {c.chunk_id: c.path.layers() for c in chunks}
        self.run_dir = Path(run_dir)
        self.log = run_log
        self.addresses = addresses
        self.controller_factory = controller_factory
        self.structure_top = structure_top
        self.state = RunState()
        self.uavs: dict[str, UavRuntime] = {}
        self.deposited = MarkerStore()
        self.deposit_check = DepositCheck(OFF_CHUNK_TOLERANCE, mission.extruder.spray_offset)
        for c in chunks:
            self.deposit_check.add_chunk(c.chunk_id, c.tip_points)
        self._uav_deposits: dict[str, MarkerStore] = {}
        # markers by the chunk being printed when they were laid (-1: none), for the score
        self.chunk_deposits: dict[int, MarkerStore] = {}
        self.chunk_records: dict[int, dict] = {}
        self.allocator = Allocator(
            {c.chunk_id: Job(c.chunk_id, c.order, c.depends_on, c.material_m3,
                             c.path.duration, c.layers) for c in chunks},
            policy=mission.run.allocation, battery_reserve=mission.run.battery_reserve)
        self._stop = asyncio.Event()
        self._estop = False
        self._estop_tasks: set[asyncio.Task] = set()
        self._changed = asyncio.Event()
        self._cloud_t = -1e9
        self._wall_start = time.monotonic()
        self.errors: list[str] = []
        self.speed = mission.sitl.speed if mission.sitl.enabled else 1.0
        self.link_timeout_wall = max(mission.run.link_timeout / self.speed, LINK_LOST_FLOOR)
        r = mission.run
        # one policy for the forecast and the flight: shape, altitudes, live rule, service
        self.policy = FleetPolicy.from_mission(mission)
        self.shape = self.policy.shape
        self.print_top = print_top([c.path for c in chunks]) if chunks else structure_top
        # the forecast's space-time check before dispatch, in both modes: in sequential mode
        # too the next UAV takes off only once its sortie clears the one flying home (a pad
        # near the structure is inside the separation of a chunk beside it, docs/fleet.md)
        self.allocator.conflicts = self._conflicts
        if r.allocation == "parallel":
            # of the UAVs that can carry a chunk the one that can start it soonest takes it
            self.allocator.eta = self._eta
        # run.schedule = "optimised" (parallel): the CP-SAT schedule is the plan of record;
        # the allocator falls back on the reactive rules for a chunk whose UAV drops out
        # made before the emulator starts (session.py, from the plan record store) or now
        choice = plan_choice if plan_choice is not None else plan_of_record(mission, chunks)
        self.allocator.plan, self.allocator.plan_lands = choice.record, choice.lands
        # not followed ("best" found the reactive forecast shorter): nothing to re-plan either
        self.optimised = choice.optimised if choice.record is not None else None
        self._plan_note = choice.note
        self._plan_source = choice.source
        self.replans: list[dict] = []  # re-optimisations of the plan of record (replanning.py)
        self._replan_task: asyncio.Future | None = None
        self._replan_key = replanning.BROKEN_NONE
        self._replan_meta: tuple[float, str, float | None] = (0.0, "", None)
        self._plan_made = 0.0  # run time the current plan of record was made
        self._drift_floor = 0.0  # lateness a drift re-plan was last kept out at (replanning.py)
        # when the current plan ends (run time): the drift re-plan must beat it
        self._plan_end = self.optimised.makespan if self.optimised is not None else 0.0
        self._verdicts: dict[tuple, tuple[float, bool]] = {}
        self.min_separation = float("inf")  # smallest clearance flown between two UAVs
        self.deconflict_holds = 0
        self.step_asides: list[dict] = []  # printers the live rule sent aside (sortie.py)
        self._deconflict_task: asyncio.Task | None = None
        self.geofence = self._geofence_box(chunks)
        self.link_events: list[dict] = []  # lost / recovered, for summary.json
        self._monitor_task: asyncio.Task | None = None
        for c in chunks:
            # as the plan has them, the same a replay shows: its volume, its seed flag
            volume = c.material_m3 if c.volume_m3 is None else c.volume_m3
            self.state.chunks[c.chunk_id] = ChunkView(c.chunk_id, c.order, volume, c.seed,
                                                      c.depends_on, layers=c.layers)
        self.resume_point = resume  # not `resume`: that is the operator command
        if resume is not None:
            self._apply_resume(resume)

    def _apply_resume(self, resume: ResumePoint) -> None:
        """Chunks an earlier run finished are done; those it started go on at their layer.
        Both are logged here again, so that resuming this run knows them too (a chain of
        resumes never reprints)."""
        for cid in resume.done:
            if cid in self.chunks:
                self.allocator.complete(cid)
                self.state.chunks[cid].status = "done"
                self.log.chunk_event(0.0, cid, INHERITED, "done", -1)
        for cid, layer in resume.next_layer.items():
            chunk = self.chunks.get(cid)
            if chunk is not None and layer in chunk.path.layers():
                self._hand_back(chunk, layer)
                self.state.chunks[cid].status = "interrupted"
                self.state.chunks[cid].layer = layer
                self.log.chunk_event(0.0, cid, INHERITED, "interrupted", layer)

    # -- main ------------------------------------------------------------------------------------
    async def run(self) -> dict:
        """Fly the whole mission; returns the summary (also written to summary.json)."""
        for line in (self._plan_source, self._plan_note):
            if line is not None:
                self._event("info", line)
        try:
            self.state.phase = "connecting"
            await self._connect()
            await self._preflight()
            self._monitor_task = asyncio.create_task(self._monitor(), name="link-monitor")
            # the live rule is for UAVs printing together; in sequential mode one prints at a
            # time and transits are kept apart by their stacked altitudes
            if len(self.uavs) > 1 and self.mission.run.allocation == "parallel":
                self._deconflict_task = asyncio.create_task(self._deconflict(),
                                                            name="deconfliction")
            self.state.phase = "printing"
            await self._print_all()
        except FleetError as exc:
            self.errors.append(exc.message)
            self.state.error = exc.message
            self._event("error", exc.message)
        finally:
            self._release_clocks()  # a run that failed before its first round, too
            self.state.phase = "landing"
            await self._all_home()
            for u in self.uavs.values():  # the views end with the vehicles on the ground
                self._update_view(u)
            for task in (self._monitor_task, self._deconflict_task):
                if task is not None:
                    task.cancel()
                    with contextlib.suppress(BaseException):
                        await task
            self.state.phase = "done"
            for task in list(self._estop_tasks):
                with contextlib.suppress(BaseException):
                    await task
            for u in self.uavs.values():
                await u.link.close()
        return self.summary()
