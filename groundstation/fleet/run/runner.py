"""The mission runner: plan, slice, connect, print every chunk, come home, leave a full log.

One runner serves both front ends (``groundstation run`` headless and the Textual console): it
exposes a :class:`RunState` to poll and a few commands (pause, resume, return to base, land,
emergency stop) and contains all of the run's logic.

Flight of one sortie: take off from the base (if on the ground), climb to the UAV's own transit
altitude (altitudes are layered per UAV, one separation apart, so transits never cross at the
same height), cross, descend to the chunk's approach point, print, climb back, return to the
hover point above the base. A UAV that cannot carry the next chunk lands and is serviced
(battery and material renewed by the ground crew, emulated by the SITL after its service time).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import FleetError
from ...mission import Mission
from ...run_state import ChunkView, RunState, UavView
from ..flight.deposit_check import DepositCheck
from ..flight.deposition import MarkerStore
from ..flight.legs import Leg, PolylinePath
from ..flight.pilot import Pilot
from ..link import estop_marker
from ..link.vehicle_link import VehicleLink
from ..scheduling.allocation import Allocator, Assignment, Job, UavRecord, UavState
from ..scheduling.deconfliction import LiveUav, uav_distance
from ..scheduling.optimised_plan import plan_of_record
from ..scheduling.policy import (
    IDLE_HOVER_MAX,
    FleetPolicy,
    battery_drain_per_s,
    live_priority,
    print_top,
    sample_track,
    stretch,
)
from .outcome import outcome
from .resume import ResumePoint

log = logging.getLogger(__name__)

BASE_HOVER = 1.0  # m above the pad while idle in the air
MAX_SORTIE_FAILURES = 3  # a UAV whose sorties keep failing leaves the print
SERVICED = 0.95  # battery and material fractions of a serviced UAV (the crew's threshold)
MONITOR_PERIOD = 0.02  # s of wall time between link and geofence checks
DECONFLICT_PERIOD = 0.05  # s of wall time between two live deconfliction checks
INHERITED = "earlier run"  # the "uav" of a chunk event a resumed run inherited
REJECTIONS_LOGGED = 10  # implausible odometry samples logged one by one per UAV
OFF_CHUNK_TOLERANCE = 0.15  # m: a marker farther than this from its chunk's tip path is off
LINK_LOST_FLOOR = 0.75  # s of wall time: a sped-up emulator may wait 0.5 s for us (lockstep)
EMULATOR_STALL_MAX = 10.0  # s of wall time every emulated vehicle may be silent at once
WALL_BOUND = 5.0  # s of wall time a poll on the vehicle clock waits at most (no odometry)
PREFLIGHT_AT = 0.5  # s of vehicle time: preflight checks run from then (the same on any machine)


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
    path: object  # the slicer's TimedPath (UAV reference), see legs.ReferencePath
    layers: int
    material_m3: float
    top_z: float
    tip_points: np.ndarray  # extruding tip path, for the log's tool-path view
    mesh_vertices: np.ndarray
    mesh_faces: np.ndarray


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


class MissionRunner:
    """Runs one mission; see the module docstring."""

    def __init__(self, mission: Mission, chunks: list[PreparedChunk], run_dir: Path,
                 run_log: object, addresses: list[str], controller_factory: object,
                 structure_top: float, resume: ResumePoint | None = None) -> None:
        self.mission = mission
        self.chunks = {c.chunk_id: c for c in chunks}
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
        if r.allocation == "parallel":
            # the forecast's options: the space-time check before dispatch, and of the UAVs
            # that can carry a chunk the one that can start it soonest takes it
            self.allocator.conflicts = self._conflicts
            self.allocator.eta = self._eta
        # run.schedule = "optimised" (parallel): the CP-SAT schedule is the plan of record;
        # the allocator falls back on the reactive rules for a chunk whose UAV drops out
        self.allocator.plan, self.optimised = plan_of_record(mission, chunks)
        self._verdicts: dict[tuple, tuple[float, bool]] = {}
        self.min_separation = float("inf")  # smallest clearance flown between two UAVs
        self.deconflict_holds = 0
        self._deconflict_task: asyncio.Task | None = None
        self.geofence = self._geofence_box(chunks)
        self.link_events: list[dict] = []  # lost / recovered, for summary.json
        self._monitor_task: asyncio.Task | None = None
        for c in chunks:
            self.state.chunks[c.chunk_id] = ChunkView(c.chunk_id, c.order, c.material_m3,
                                                      False, c.depends_on, layers=c.layers)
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

    # -- operator commands -----------------------------------------------------------------------
    def request_stop(self, reason: str = "stop requested") -> None:
        """Stop printing: extruders off, everyone home and landed, log closed."""
        if not self._stop.is_set():
            self._event("warning", f"{reason}: extruders off, all UAVs return to base")
        self._stop.set()
        self._changed.set()

    def emergency_stop(self) -> list[str]:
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

    async def _estop_now(self, token: str | None) -> None:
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

    def pause(self, name: str) -> None:
        self.uavs[name].paused = True
        self._event("info", f"{name}: paused (no new chunks)")

    def resume(self, name: str) -> None:
        self.uavs[name].paused = False
        self._changed.set()
        self._event("info", f"{name}: resumed")

    def return_to_base(self, name: str) -> None:
        u = self.uavs[name]
        u.recall = True
        if u.pilot.leg is not None:
            u.pilot.leg.stop_at_layer_end = True
        self._event("info", f"{name}: return to base requested")

    # -- main ------------------------------------------------------------------------------------
    async def run(self) -> dict:
        """Fly the whole mission; returns the summary (also written to summary.json)."""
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

    async def _connect(self) -> None:
        uav_settings = self.mission.fleet.uavs

        async def one(i: int) -> UavRuntime:
            s = uav_settings[i]
            link = VehicleLink.for_mission(self.mission, i, s.address or self.addresses[i])
            await link.connect(timeout=30.0)
            await link.read_hover_thrust()
            pilot = Pilot(link, self.controller_factory(), self.mission, self.log, i,
                          on_markers=self._on_markers)
            record = UavRecord(s.name, material_m3=s.material_m3,
                               material_capacity_m3=s.material_m3,
                               battery_drain_per_s=battery_drain_per_s(s.battery_wh))
            link.on_status_text = lambda sev, text, n=s.name: self._event(
                "warning" if sev in ("warning", "error", "critical", "emergency", "alert")
                else "info", f"{n}: {text}")
            link.on_odometry_rejected = lambda reason, detail, n, name=s.name: (
                self._on_odometry_rejected(name, reason, detail, n))
            self.state.uavs[s.name] = UavView(s.name, link="up")
            return UavRuntime(i, s.name, np.asarray(s.base, dtype=float), link, pilot, record)

        runtimes = await asyncio.gather(*(one(i) for i in range(len(uav_settings))))
        self.uavs = {u.name: u for u in runtimes}
        self._event("info", f"connected to {len(self.uavs)} UAV(s)")

    async def _preflight(self) -> None:
        """Wait for odometry and battery, then check each vehicle is fit to fly."""
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            if all(u.link.latest is not None and np.isfinite(u.link.status.battery_fraction)
                   for u in self.uavs.values()):
                break
            await asyncio.sleep(0.05)
        # on the vehicle clock: in strict lockstep the checks pass at the same vehicle time on
        # any machine
        await asyncio.gather(*(u.pilot.wait_until(PREFLIGHT_AT) for u in self.uavs.values()))
        problems = []
        for u in self.uavs.values():
            checks = self.preflight_checks(u)
            for name, ok, detail in checks:
                self._event("info" if ok else "error",
                            f"{u.name} preflight {name}: {'pass' if ok else 'FAIL'} {detail}")
                if not ok:
                    problems.append(f"{u.name}: {name} {detail}")
        if problems:
            raise FleetError("preflight failed: " + "; ".join(problems))

    def preflight_checks(self, u: UavRuntime) -> list[tuple[str, bool, str]]:
        """(check, passed, detail) for one UAV; shown by the console before arming."""
        od, st = u.link.latest, u.link.status
        out = [("odometry", od is not None, "" if od else "no mocap odometry")]
        out.append(("battery", np.isfinite(st.battery_fraction)
                    and st.battery_fraction > self.mission.run.battery_reserve + 0.1,
                    f"{st.battery_fraction:.0%}" if np.isfinite(st.battery_fraction) else "none"))
        if od is not None:
            dist = float(np.linalg.norm(od.position[:2] - u.base[:2]))
            out.append(("on its base", dist < 0.5, f"{dist:.2f} m from the pad"))
            level = abs(od.roll) < 0.1 and abs(od.pitch) < 0.1
            out.append(("level", level, f"roll {od.roll:.2f} pitch {od.pitch:.2f} rad"))
        return out

    # -- allocation loop -------------------------------------------------------------------------
    async def _print_all(self) -> None:
        impossible = self.allocator.impossible(u.record for u in self.uavs.values())
        if impossible:
            ids = ", ".join(str(j.chunk_id) for j in impossible)
            raise FleetError(f"no UAV of this fleet can carry chunk(s) {ids}")
        while not self.allocator.finished and not self._stop.is_set():
            self._refresh_records()
            for a in self.allocator.assign([u.record for u in self.uavs.values()
                                            if not u.paused and not u.recall]):
                u = self.uavs[a.uav]
                u.task = asyncio.create_task(self._sortie(u, a), name=f"sortie-{u.name}")
            self._park_idle_hoverers()
            self._service_idle_on_pads()
            busy = [u.task for u in self.uavs.values() if u.task and not u.task.done()]
            for u in self.uavs.values():
                if u.task is not None and u.task.done():
                    done = u.task
                    exc = done.exception()
                    u.task = None
                    if exc is not None and done.get_name().startswith("recover-"):
                        u.record.state = UavState.INACTIVE  # recovery itself failed: stop
                        self.errors.append(f"{u.name}: recovery failed: {exc}")
                    elif exc is not None:  # recover in the background: others keep printing
                        u.record.state = UavState.RETURNING
                        self._start_recovery(u, exc)
            if not busy and not self.allocator.finished and self._stuck():
                raise FleetError("no UAV can take the next chunk (battery or material too "
                                 "low and no service possible)")
            self._changed.clear()
            await self._wait_changed(0.2)
        for u in self.uavs.values():  # let sorties end their legs cleanly
            if u.task is not None:
                with contextlib.suppress(Exception):
                    await u.task

    async def _wait_changed(self, wall: float) -> None:
        """Until something changed or ``wall`` s have passed, counted on the vehicle clock
        (``wall`` times the speed): in strict lockstep the allocation then runs at the same
        vehicle times on any machine."""
        clock = next((u for u in self.uavs.values() if u.link.latest is not None), None)
        waits = [asyncio.ensure_future(self._changed.wait())]
        if clock is not None:  # on a fixed grid of that clock, whatever woke the loop before
            period = wall * self.speed
            tick = (math.floor(self._t(clock) / period + 1e-6) + 1) * period
            waits.append(asyncio.ensure_future(clock.pilot.wait_until(tick, timeout=WALL_BOUND)))
        _, pending = await asyncio.wait(waits, timeout=WALL_BOUND if clock else wall,
                                        return_when=asyncio.FIRST_COMPLETED)
        for w in pending:
            w.cancel()

    async def _pause(self, u: UavRuntime, wall: float) -> None:
        """A poll interval of ``wall`` s counted on ``u``'s clock (see :meth:`_wait_changed`)."""
        await u.pilot.wait_vehicle_time(wall * self.speed, timeout=WALL_BOUND)

    def _park_idle_hoverers(self) -> None:
        """An idle UAV hovering above its pad is not given a chunk soon (another is printing,
        or what is left does not fit it): it lands instead of draining its battery in the air
        (an idle hover down to the vehicle's critical level ends in its own forced landing)."""
        for u in self.uavs.values():
            if (u.airborne and u.record.state is UavState.IDLE and u.idle_since is not None
                    and (u.task is None or u.task.done())
                    and self._t(u) - u.idle_since > IDLE_HOVER_MAX):
                u.idle_since = None
                u.record.state = UavState.RETURNING
                u.task = asyncio.create_task(self._park(u), name=f"park-{u.name}")

    async def _park(self, u: UavRuntime) -> None:
        self._event("info", f"{u.name}: no chunk for it yet, landing on its pad to wait")
        await self._land(u)
        self._refresh_records()
        nxt = self.allocator.pending()
        if nxt and self._needs_service(u):
            u.record.state = UavState.SERVICING
            await self._service(u)
        else:
            u.record.state = UavState.IDLE if nxt else UavState.INACTIVE
        self._changed.set()

    def _stuck(self) -> bool:
        return all(u.record.state in (UavState.INACTIVE,) or u.paused
                   for u in self.uavs.values()) and not any(
            u.record.state is UavState.SERVICING for u in self.uavs.values())

    def _refresh_records(self) -> None:
        for u in self.uavs.values():
            st = u.link.status
            if np.isfinite(st.battery_fraction):
                u.record.battery_fraction = st.battery_fraction
            if np.isfinite(st.material_fraction):
                u.record.material_m3 = st.material_fraction * u.record.material_capacity_m3
            if (u.takeoff_t is not None and u.battery_at_takeoff is not None
                    and u.link.latest is not None):
                air = u.link.latest.t - u.takeoff_t
                used = u.battery_at_takeoff - u.record.battery_fraction
                if air > 60.0 and used > 0.01:
                    u.record.battery_drain_per_s = used / air
            self._update_view(u)

    # -- one sortie ------------------------------------------------------------------------------
    async def _sortie(self, u: UavRuntime, a: Assignment) -> None:
        chunk = self.chunks[a.chunk_id]
        view = self.state.chunks[a.chunk_id]
        u.idle_since = None
        t = self._t(u)
        self._chunk_event(t, a.chunk_id, u.name, "assigned", a.start_layer)
        view.status, view.uav = "printing", u.name
        u.pilot.layer = -1  # no layer of this chunk printed yet
        resume = a.start_layer > 0  # world layer index where a hand-over resumes
        path = chunk.path.from_layer(a.start_layer) if resume else chunk.path
        await self._ensure_airborne(u)
        start = np.asarray(path.sample(np.array([0.0]))[0][0])
        await u.pilot.fly(Leg("transit", self._transit(u, start)))
        t = self._t(u)
        if view.start is None:
            view.start = t
        self._chunk_event(t, a.chunk_id, u.name, "started", a.start_layer)
        rec = self.chunk_records.setdefault(a.chunk_id, {"chunk": a.chunk_id, "sorties": []})
        # layers are world-grid indices: [start_layer, end_layer) is what this sortie printed
        sortie = {"uav": u.name, "start": t, "start_layer": path.layers()[0]}
        rec["sorties"].append(sortie)
        u.pilot.layer = -1
        leg = Leg("print", path, chunk_id=a.chunk_id, settle_timeout=2.0)
        fly = asyncio.create_task(u.pilot.fly(leg))
        while not fly.done():
            await asyncio.wait({fly}, timeout=0.1)
            if leg.t0 is not None:
                layer = path.layer_at(u.pilot.link.latest.t - leg.t0)
                view.layer = layer
            if self._estop:
                u.pilot.abort_leg("emergency stop")
                break
            if self._stop.is_set() or u.recall or self._battery_low(u):
                if not leg.stop_at_layer_end:
                    why = ("stop" if self._stop.is_set() else
                           "recalled" if u.recall else "battery low")
                    self._event("warning", f"{u.name}: {why}, chunk {a.chunk_id} stops at "
                                           "the end of the current layer")
                leg.stop_at_layer_end = True
        await fly
        t = self._t(u)
        sortie["end"] = t
        if leg.meta.get("safety_abort"):
            sortie["safety_abort"] = True
            self.errors.append(f"{u.name}: chunk {a.chunk_id} stopped by the safety monitor at "
                               f"layer {leg.interrupted_at_layer}")
        if leg.interrupted_at_layer is not None:
            next_layer = leg.interrupted_at_layer
            sortie["end_layer"] = next_layer
            self._hand_back(chunk, next_layer)
            view.status, view.uav = "interrupted", None
            self._chunk_event(t, a.chunk_id, u.name, "interrupted", next_layer)
        else:
            sortie["end_layer"] = chunk.path.layers()[-1] + 1
            self.allocator.complete(a.chunk_id)
            view.status, view.end = "done", t
            self._chunk_event(t, a.chunk_id, u.name, "done")
        u.record.state = UavState.RETURNING
        u.record.current_chunk = None
        await self._after_sortie(u)
        self._changed.set()

    def _hand_back(self, chunk: PreparedChunk, next_layer: int) -> None:
        """Return the rest of ``chunk`` (layers from ``next_layer`` on) to the allocator."""
        layers = chunk.path.layers()
        remaining = sum(1 for k in layers if k >= next_layer)
        self.allocator.interrupt(chunk.chunk_id, next_layer,
                                 chunk.material_m3 * remaining / max(1, len(layers)),
                                 chunk.path.from_layer(next_layer).duration)

    async def _sortie_failed(self, u: UavRuntime, exc: BaseException) -> None:
        """A sortie broke (vehicle left offboard, command refused, link lost, geofence): take
        the UAV out, give its chunk back from the layer it was on, and bring the vehicle down
        safely. A lost link keeps the chunk for this UAV for ``run.handover_after``; a healthy
        UAV that is down and disarmed again may fly again."""
        message = exc.message if isinstance(exc, FleetError) else f"{type(exc).__name__}: {exc}"
        self.errors.append(message)
        self._event("error", f"{u.name} out of the print: {message}")
        lost = isinstance(exc, LinkLost)
        if lost:
            await u.pilot.halt()  # commands cannot reach it: its own failsafe holds and lands
        held = self._give_back(u, hold=lost)
        u.failures += 1
        if lost:
            await self._await_link(u, held)
        if isinstance(exc, GeofenceBreach) and u.link_lost is False:
            with contextlib.suppress(Exception):
                await u.pilot.stop()
                await u.link.hold()
                self._event("warning", f"{u.name}: holding after the geofence breach, then "
                                       "returning to its base")
                await self._sleep_vehicle(u, 2.0)
                await u.link.return_to_launch()
        elif not u.link_lost:
            with contextlib.suppress(Exception):
                await u.pilot.stop()
                if u.link.status.armed:
                    await u.link.land()
        # the vehicle lands by itself (its failsafe, its Return) or on our command; once it is
        # down and disarmed it may fly again: a glitch must not take a healthy UAV out
        deadline = time.monotonic() + 60.0 + 120.0 / self.speed
        while (u.link.status.armed or u.link_lost) and time.monotonic() < deadline \
                and not self._stop.is_set():
            await asyncio.sleep(0.1)
        u.airborne = False
        u.breach = False
        breached = isinstance(exc, GeofenceBreach)  # not a glitch: it stays out
        if u.link.status.armed or u.link_lost or breached or u.failures >= MAX_SORTIE_FAILURES:
            u.record.state = UavState.INACTIVE
            self._event("error", f"{u.name}: out of the print after {u.failures} failure(s)")
        else:
            u.record.state = UavState.SERVICING
            self._changed.set()
            await self._service(u)
        self._changed.set()

    def _start_recovery(self, u: UavRuntime, exc: BaseException) -> None:
        """Bring ``u`` out of the print in the background (a task named ``recover-...``: if the
        recovery itself fails, the allocation loop takes the UAV out for good)."""
        u.task = asyncio.create_task(self._sortie_failed(u, exc), name=f"recover-{u.name}")

    def _give_back(self, u: UavRuntime, hold: bool = False) -> int | None:
        """Hand the UAV's unfinished chunk back at the layer in progress; with ``hold`` it stays
        reserved for this UAV (returned id) until :meth:`_release` gives it to the fleet."""
        chunk_id = u.record.current_chunk
        u.record.current_chunk = None
        if chunk_id is None:
            return None
        job = self.allocator.jobs[chunk_id]
        if job.done:
            return None
        layer = u.pilot.layer
        chunk = self.chunks[chunk_id]
        # resume at the layer in progress only if it is one of this chunk's (the pilot's layer
        # is -1 until the print leg starts) and past where this sortie began
        if layer in chunk.path.layers() and layer > max(job.next_layer, chunk.path.layers()[0]):
            self._hand_back(chunk, layer)
        else:
            job.assigned_to = None
            layer = job.next_layer
        view = self.state.chunks[chunk_id]
        view.status, view.uav = "interrupted", None
        self._chunk_event(self._t(u), chunk_id, u.name, "interrupted", layer)
        sorties = self.chunk_records.get(chunk_id, {}).get("sorties", [])
        if sorties and sorties[-1]["uav"] == u.name and "end" not in sorties[-1]:
            sorties[-1].update(end=self._t(u), end_layer=layer, failed=True)
        if not hold:
            return None
        job.assigned_to = u.name
        self._event("warning", f"chunk {chunk_id} paused at layer {layer}, kept for {u.name} "
                               f"for {self.mission.run.handover_after:g} s")
        return chunk_id

    def _release(self, chunk_id: int, why: str) -> None:
        job = self.allocator.jobs[chunk_id]
        if not job.done:
            job.assigned_to = None
            self._event("info", f"chunk {chunk_id}: {why}; it resumes at layer "
                                f"{job.next_layer} with the next UAV ready")
        self._changed.set()

    async def _await_link(self, u: UavRuntime, held: int | None) -> None:
        """Wait for a lost link to come back; the held chunk goes to the fleet after
        ``handover_after`` (vehicle time) or as soon as the link is back."""
        u.record.state = UavState.INACTIVE
        since, since_wall = self._fleet_clock(exclude=u), time.monotonic()
        while u.link_lost and not self._stop.is_set():
            now = self._fleet_clock(exclude=u)
            lost_for = (now - since if now is not None and since is not None
                        else (time.monotonic() - since_wall) * self.speed)
            if held is not None and lost_for >= self.mission.run.handover_after:
                self._release(held, f"{u.name} still lost after "
                                    f"{self.mission.run.handover_after:g} s, handed over")
                held = None
            await asyncio.sleep(0.05)
        if held is not None:
            self._release(held, f"{u.name} is back")
        # re-synchronise: wait until its mode, arming and extruder state have been reported
        await self._sleep_vehicle(u, 1.5)

    def _fleet_clock(self, exclude: UavRuntime | None = None) -> float | None:
        """Vehicle time (s) as the UAVs still heard report it; None when none is heard (the
        caller then falls back on wall time scaled by the emulator's speed)."""
        heard = [self._t(x) for x in self.uavs.values() if x is not exclude and not x.link_lost
                 and x.link.latest is not None]
        return max(heard) if heard else None

    async def _sleep_vehicle(self, u: UavRuntime, seconds: float) -> None:
        """Sleep ``seconds`` of the vehicle's clock (bounded in wall time)."""
        start, wall = self._t(u), time.monotonic()
        while self._t(u) - start < seconds and time.monotonic() - wall < seconds + 1.0:
            await asyncio.sleep(0.02)

    # -- deconfliction ---------------------------------------------------------------------------
    def _sortie_path(self, chunk_id: int, start_layer: int) -> object:
        chunk = self.chunks[chunk_id]
        first = chunk.path.layers()[0]
        return chunk.path.from_layer(start_layer) if start_layer > first else chunk.path

    def _position(self, u: UavRuntime) -> np.ndarray:
        return u.link.latest.position if u.link.latest is not None else u.base

    def _planned_pieces(self, u: UavRuntime, chunk_id: int, start_layer: int,
                        here: np.ndarray | None = None) -> list[tuple[object, float, float]]:
        """What ``u`` would fly for the chunk from ``here`` (its position): the corridor to the
        approach point, the print, the corridor home."""
        path = self._sortie_path(chunk_id, start_layer)
        here = self._position(u) if here is None else here
        start = np.asarray(path.sample(np.array([0.0]))[0][0])
        out = self._corridor(u, here, start)
        return [(out, 0.0, out.duration), (path, 0.0, path.duration),
                *self._home_piece(u, np.asarray(path.sample(np.array([path.duration]))[0][0]))]

    def _home_piece(self, u: UavRuntime, here: np.ndarray) -> list[tuple[object, float, float]]:
        home = self._corridor(u, here, u.base + [0, 0, BASE_HOVER])
        return [(home, 0.0, home.duration)]

    def _corridor(self, u: UavRuntime, a: np.ndarray, b: np.ndarray) -> PolylinePath:
        t = self.policy.transit
        return PolylinePath(self.policy.corridor_points(a, b, self._transit_altitude(u)),
                            t.speed, t.accel)

    def _flying_pieces(self, u: UavRuntime) -> list[tuple[object, float, float]]:
        """The rest of what a flying UAV will fly at the planned pace: its current leg, then
        the print of its chunk if it is on its way there, then home."""
        leg, od = u.pilot.leg, u.link.latest
        if leg is None or leg.t0 is None or od is None:
            return []
        t_rel = min(max(0.0, od.t - leg.t0), leg.path.duration)
        pieces: list[tuple[object, float, float]] = [(leg.path, t_rel, leg.path.duration)]
        end = np.asarray(leg.path.sample(np.array([leg.path.duration]))[0][0])
        chunk = u.record.current_chunk
        if chunk is not None and leg.kind != "print":
            path = self._sortie_path(chunk, self.allocator.jobs[chunk].next_layer)
            pieces.append((path, 0.0, path.duration))
            end = np.asarray(path.sample(np.array([path.duration]))[0][0])
        if chunk is not None:
            pieces += self._home_piece(u, end)
        return pieces

    def _conflicts(self, candidate: tuple[int, int, str], busy: list[tuple[int, int, str]]
                   ) -> bool:
        """The policy's pre-dispatch check (:meth:`FleetPolicy.tracks_conflict`, the same the
        forecast asks): the candidate sortie flown from now at the planned pace against every
        other UAV in the air (the rest of its legs) or just given a chunk (its planned sortie),
        either allowed to drift ``PLAN_SLACK`` s. Verdicts are kept for one second of wall
        time: the allocation loop asks far more often than the situation changes."""
        chunk_id, start_layer, name = candidate
        key = (candidate, tuple(sorted(busy)))
        now = time.monotonic()
        cached = self._verdicts.get(key)
        if cached is not None and now - cached[0] < 1.0:
            return cached[1]
        me = self.uavs[name]
        mine = sample_track(self._planned_pieces(me, chunk_id, start_layer))
        given = {o: (c, k) for c, k, o in busy}
        verdict = False
        for other in self.uavs.values():
            if other is me:
                continue
            if other.airborne and other.pilot.leg is not None:
                pieces = self._flying_pieces(other)
            elif other.name in given:
                pieces = self._planned_pieces(other, *given[other.name])
            else:
                continue
            if pieces and self.policy.tracks_conflict(mine, sample_track(pieces)):
                verdict = True
                break
        self._verdicts[key] = (now, verdict)
        return verdict

    def _eta(self, record: UavRecord, job: Job) -> float:
        """The policy's ETA of this UAV to the job's approach point (as the forecast asks)."""
        u = self.uavs[record.name]
        start = np.asarray(self._sortie_path(job.chunk_id, job.next_layer).sample(
            np.array([0.0]))[0][0])
        stage = np.array([start[0], start[1], max(self._transit_altitude(u), start[2])])
        return self.policy.eta(self._position(u), stage, start)

    async def _deconflict(self) -> None:
        """The policy's live rule (:meth:`FleetPolicy.decide_live`) on the flying UAVs' next
        stretch of reference: a UAV that would come closer than the separation holds where it
        is (its leg clock stops, extruder off), one in a higher UAV's way backs off along its
        leg (the clock runs backwards), and the policy's deadlock rule lets one UAV move when
        all hold. Also measures the clearance flown."""
        while True:
            await asyncio.sleep(DECONFLICT_PERIOD)
            self.deconflict_step()

    def deconflict_step(self) -> dict[str, str]:
        """One decision of the live rule for every flying UAV (returned, and applied to the
        pilots)."""
        flying = [u for u in self.uavs.values() if u.airborne and not u.link_lost
                  and u.link.latest is not None and u.pilot.streaming]
        if not self.policy.live_rule_applies(len(flying)):
            for u in flying:
                u.pilot.set_held(False)
            return {u.name: "go" for u in flying}
        pos = {u.name: u.link.latest.position for u in flying}
        names = sorted(pos)
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                d = float(uav_distance(pos[a], pos[b], self.shape)[0])
                self.min_separation = min(self.min_separation, d)
        acts = self.policy.decide_live([self._live_view(u) for u in flying])
        for u in flying:
            act = acts.get(u.name, "go")
            if act != "go" and not u.pilot.held:
                self.deconflict_holds += 1
                u.held_since = self._t(u)
            u.pilot.set_held(act != "go", back=act == "back")
        return acts

    def _live_view(self, u: UavRuntime) -> LiveUav:
        """The UAV as the policy's live rule sees it (the forecast builds the same view)."""
        leg, od = u.pilot.leg, u.link.latest
        here = od.position
        chunk = u.record.current_chunk
        chain = self.allocator.chain(chunk) if chunk is not None else None
        kind = "home" if chunk is None else ("print" if leg is not None and leg.kind == "print"
                                             else "transit")
        held_s = self._t(u) - u.held_since if u.pilot.held and u.held_since is not None else 0.0
        at_altitude = float(here[2]) >= self._transit_altitude(u) - 1e-3
        priority = live_priority(kind, chain, at_altitude, held_s)
        if leg is None or leg.t0 is None:
            return LiveUav(u.name, here, here[None, :], priority)
        t_rel = min(max(0.0, od.t - leg.t0), leg.path.duration)
        ahead, behind = stretch(leg.path, t_rel, leg.path.duration, self.policy.lookahead,
                                DECONFLICT_PERIOD * self.speed)
        return LiveUav(u.name, here, ahead, priority, behind)

    # -- link and geofence monitor ---------------------------------------------------------------
    def _geofence_box(self, chunks: list[PreparedChunk]) -> tuple[np.ndarray, np.ndarray]:
        r = self.mission.run
        if r.geofence_min is not None:
            return np.asarray(r.geofence_min, float), np.asarray(r.geofence_max, float)
        pts = [np.asarray(u.base, float)[None, :] for u in self.mission.fleet.uavs]
        pts += [np.asarray(c.mesh_vertices, float) for c in chunks if len(c.mesh_vertices)]
        allp = np.vstack(pts)
        top = max((float(np.max(np.asarray(c.mesh_vertices)[:, 2])) for c in chunks
                   if len(c.mesh_vertices)), default=0.0)
        # the highest transit altitude, with a body's height to spare
        ceiling = max(self._transit_altitude(len(self.mission.fleet.uavs) - 1),
                      max(top, self.structure_top) + self.mission.extruder.length) \
            + self.shape.body_radius
        lo = allp.min(axis=0) - r.geofence_margin
        hi = allp.max(axis=0) + r.geofence_margin
        lo[2] = float(allp[:, 2].min()) - 0.5
        hi[2] = max(hi[2], ceiling + r.geofence_margin)
        return lo, hi

    async def _monitor(self) -> None:
        """Link health and geofence, every ``MONITOR_PERIOD`` of wall time.

        A link is lost after ``run.link_timeout`` of vehicle time without odometry (at least
        ``LINK_LOST_FLOOR`` of wall time: a sped-up emulator pauses while it waits for our
        setpoints). A stall of this process is not blamed on the links: the silence is
        counted only from when this loop has been running smoothly again.
        """
        last = time.monotonic()
        smooth_since = last
        views_at = last
        while True:
            await asyncio.sleep(MONITOR_PERIOD)
            now = time.monotonic()
            if now - views_at >= 0.2:  # front ends poll these: keep them fresh all run long
                views_at = now
                for u in self.uavs.values():
                    self._update_view(u)
            if now - last > 5 * MONITOR_PERIOD:
                smooth_since = now
            last = now
            silent_since = self._emulator_stall(now)
            for u in self.uavs.values():
                # the last *accepted* sample: a stream of implausible ones is no link
                rx = u.link.last_accepted_rx_wall
                if rx <= 0.0:
                    continue
                if not u.link_lost and now - max(rx, smooth_since,
                                                 silent_since) > self.link_timeout_wall:
                    self._on_link_lost(u, now - rx)
                elif u.link_lost and rx > (u.lost_wall or 0.0):
                    self._on_link_back(u, now)
                if not u.link_lost and u.airborne and not u.breach:
                    self._check_geofence(u)

    def _emulator_stall(self, now: float) -> float:
        """Strict lockstep with the emulator: every vehicle silent at once is the emulator's
        process starved on a loaded machine (its clock, and so its vehicles, stand still), not
        every link lost; such silence is excused for ``EMULATOR_STALL_MAX`` of wall time.
        Returns the wall time silence is counted from (0: no excuse)."""
        s = self.mission.sitl
        if not (s.enabled and s.lockstep) or len(self.uavs) < 2:
            return 0.0
        rx = [max(u.link.last_rx_wall, u.link.status.last_odometry_wall)
              for u in self.uavs.values() if not u.link_lost]
        if len(rx) < 2 or now - max(rx) <= self.link_timeout_wall:
            return 0.0
        return min(now, max(rx) + EMULATOR_STALL_MAX)

    def _on_link_lost(self, u: UavRuntime, silent: float) -> None:
        u.link_lost, u.lost_wall, u.lost_t = True, time.monotonic(), self._t(u)
        u.link.status.extruder_on = None  # unknown until it reports again
        self.link_events.append({"uav": u.name, "event": "lost", "t": self._t(u),
                                 "silent_wall_s": round(silent, 3)})
        self._event("error", f"{u.name}: LINK LOST (no telemetry for {silent:.2f} s of wall "
                             "time); extruder state unknown, its failsafe holds and lands it")
        u.pilot.log_status()
        reason = "link lost"
        if u.task is not None and not u.task.done():
            if not u.pilot.abort_leg(reason, LinkLost) and u.record.state is UavState.IDLE:
                u.parked_lost = True
        elif u.airborne:
            self._start_recovery(u, LinkLost(f"{u.name}: {reason}"))
        else:
            u.parked_lost = True
        if u.parked_lost:
            u.record.state = UavState.INACTIVE
        self._changed.set()

    def _on_odometry_rejected(self, name: str, reason: str, detail: str, count: int) -> None:
        """An implausible odometry sample (odometry_gate): in the log, the first few in full,
        then one line per hundred so that a flood cannot flood the log too."""
        if count <= REJECTIONS_LOGGED or count % 100 == 0:
            more = "" if count <= REJECTIONS_LOGGED else f" ({count} rejected so far)"
            self._event("warning", f"{name}: odometry sample REJECTED ({reason}): {detail}; "
                                   f"the last believable state is kept{more}")

    def _on_link_back(self, u: UavRuntime, now: float) -> None:
        lost_for = now - (u.lost_wall or now)
        silent = self._t(u) - u.lost_t  # vehicle time between the last sample and this one
        u.link_lost = False
        self.link_events.append({"uav": u.name, "event": "recovered", "t": self._t(u),
                                 "declared_lost_wall_s": round(lost_for, 3),
                                 "silent_vehicle_s": round(silent, 2)})
        self._event("info", f"{u.name}: link back after {silent:.1f} s of vehicle time "
                            "without telemetry; re-synchronising")
        if u.parked_lost:
            u.parked_lost = False
            if u.task is None or u.task.done():
                u.record.state = UavState.IDLE
        self._changed.set()

    def _check_geofence(self, u: UavRuntime) -> None:
        p = u.link.latest.position if u.link.latest is not None else None
        lo, hi = self.geofence
        if p is None or (np.all(p >= lo) and np.all(p <= hi)):
            return
        u.breach = True
        where = ", ".join(f"{x:.2f}" for x in p)
        self._event("error", f"{u.name}: GEOFENCE breach at ({where}) m: hold, then return "
                             "to base")
        reason = "left the geofence"
        if not u.pilot.abort_leg(reason, GeofenceBreach) and (u.task is None or u.task.done()):
            self._start_recovery(u, GeofenceBreach(f"{u.name}: {reason}"))

    async def _after_sortie(self, u: UavRuntime) -> None:
        """Hover above the base while a chunk may come to this UAV (the allocator's
        ``needs_service`` rule), otherwise land and be serviced."""
        await u.pilot.fly(Leg("transit", self._transit(u, u.base + [0, 0, BASE_HOVER])))
        self._refresh_records()
        nxt = self.allocator.pending()
        service = self._needs_service(u)
        if nxt and not service and not self._stop.is_set() and not u.recall:
            u.record.state = UavState.IDLE
            u.idle_since = self._t(u)
            return
        await self._land(u)
        if self._stop.is_set() or not nxt or u.recall:
            u.record.state = UavState.INACTIVE
            return
        if service:
            u.record.state = UavState.SERVICING
            await self._service(u)
        else:
            u.record.state = UavState.IDLE

    def _needs_service(self, u: UavRuntime) -> bool:
        """The policy's service rule (the forecast asks the same)."""
        idle = [x.record for x in self.uavs.values()
                if x is not u and x.record.state is UavState.IDLE]
        return self.policy.needs_service(self.allocator, u.record, fleet=idle)

    def _service_idle_on_pads(self) -> None:
        """An idle UAV on its pad that no coming chunk will go to is serviced now (re-checked
        whenever something changes, not only when it lands)."""
        for u in self.uavs.values():
            if (not u.airborne and u.record.state is UavState.IDLE and not u.link_lost
                    and (u.task is None or u.task.done()) and self._needs_service(u)):
                u.record.state = UavState.SERVICING
                u.task = asyncio.create_task(self._service(u), name=f"service-{u.name}")

    async def _service(self, u: UavRuntime) -> None:
        """Wait on the pad until battery and material are renewed (the emulator's crew)."""
        self._event("info", f"{u.name}: on the pad for battery and material service")
        deadline = time.monotonic() + 30.0 + 3.0 * self.mission.run.service_time / self.speed
        # on the vehicle clock too: a loaded machine slows the emulator's crew as much as us
        t_deadline = self._t(u) + 30.0 * self.speed + 3.0 * self.mission.run.service_time
        while (time.monotonic() < deadline or self._t(u) < t_deadline) \
                and time.monotonic() < deadline + 600.0 and not self._stop.is_set():
            st = u.link.status
            if st.battery_fraction > SERVICED and (not np.isfinite(st.material_fraction)
                                                   or st.material_fraction > SERVICED):
                self._refresh_records()
                u.record.state = UavState.IDLE if not u.recall else UavState.INACTIVE
                self._event("info", f"{u.name}: serviced, ready")
                self._changed.set()
                return
            await self._pause(u, 0.1)
        u.record.state = UavState.INACTIVE
        self._event("warning", f"{u.name}: not serviced, out of the print")
        self._changed.set()

    def _battery_low(self, u: UavRuntime) -> bool:
        b = u.link.status.battery_fraction
        return bool(np.isfinite(b) and b < self.mission.run.battery_reserve)

    # -- flight primitives -----------------------------------------------------------------------
    def _transit_altitude(self, u: UavRuntime | int) -> float:
        """The policy's transit altitude of this UAV (the forecast flies the same)."""
        index = u if isinstance(u, int) else u.index
        return self.policy.transit_altitude(index, self.print_top)

    def _transit(self, u: UavRuntime, target: np.ndarray) -> PolylinePath:
        p = u.link.latest.position.copy()
        pts = self.policy.corridor_points(p, target, self._transit_altitude(u))
        t = self.policy.transit
        return PolylinePath(pts, t.speed, t.accel, hold_end=0.5)

    async def _ensure_airborne(self, u: UavRuntime) -> None:
        if u.airborne:
            return
        pilot = u.pilot
        await pilot.start_streaming()
        await u.link.arm()
        await pilot.start_offboard()
        u.airborne = True
        u.takeoff_t = self._t(u)
        u.battery_at_takeoff = u.link.status.battery_fraction
        p = u.link.latest.position.copy()
        up = p + [0, 0, self.mission.run.takeoff_height]
        self.log.event(self._t(u), "info", u.name, "take-off")
        await pilot.fly(Leg("takeoff", PolylinePath(np.array([p, up]), 0.5, 0.5, 1.0),
                            settle_tolerance=0.15))

    async def _land(self, u: UavRuntime) -> None:
        if not u.airborne:
            return
        await u.pilot.stop()
        with contextlib.suppress(FleetError):
            await u.link.land()
        deadline = time.monotonic() + 60.0
        while u.link.status.armed and time.monotonic() < deadline:
            await self._pause(u, 0.05)
        u.airborne = False
        self.log.event(self._t(u), "info", u.name, "landed")
        u.pilot.log_status()  # the log ends with the vehicle's state on the ground

    async def _all_home(self) -> None:
        """Extruders off; every airborne UAV flies home and lands. Never raises."""
        async def home(u: UavRuntime) -> None:
            try:
                if u.task is not None and not u.task.done():
                    u.task.cancel()
                    with contextlib.suppress(BaseException):
                        await u.task
                await u.pilot.set_extruder(False)
                if self._estop and u.airborne:  # land where it is, no flight home
                    await self._land(u)
                    return
                if u.airborne and u.pilot.offboard_active:
                    await asyncio.wait_for(u.pilot.fly(Leg("transit", self._transit(
                        u, u.base + [0, 0, BASE_HOVER]))), timeout=120.0)
                await self._land(u)
            except Exception as exc:  # noqa: BLE001 - keep bringing the others home
                self.errors.append(f"{u.name}: return home failed: {exc}")
                with contextlib.suppress(Exception):
                    await u.link.land()

        await asyncio.gather(*(home(u) for u in self.uavs.values()))

    # -- bookkeeping -----------------------------------------------------------------------------
    def _t(self, u: UavRuntime) -> float:
        return u.link.latest.t if u.link.latest is not None else 0.0

    def _now(self) -> float:
        return max((self._t(u) for u in self.uavs.values()), default=0.0)

    def _chunk_event(self, t: float, chunk: int, uav: str, event: str, layer: int = -1) -> None:
        """A chunk lifecycle event, in the log and in the front ends' event list alike."""
        self.log.chunk_event(t, chunk, uav, event, layer)
        text = f"chunk {chunk}: {event} ({uav}" + (f", layer {layer})" if layer >= 0 else ")")
        self.state.add_event(t, "warning" if event == "interrupted" else "info", text)

    def _event(self, level: str, text: str) -> None:
        t = self._now()
        self.state.add_event(t, level, text)
        self.log.event(t, level, "runner", text)

    def _on_markers(self, uav: str, pts: np.ndarray) -> None:
        u = self.uavs.get(uav)
        chunk = u.pilot.print_chunk if u is not None else None
        off_before = self.deposit_check.total_off
        if self.deposit_check.check(chunk, pts) and off_before == 0:
            self._event("error", f"{uav}: markers laid off chunk {chunk} (more than "
                                 f"{self.deposit_check.tolerance:.2f} m from its tip path)")
        self.deposited.add(pts)
        store = self._uav_deposits.get(uav)
        if store is None:
            store = self._uav_deposits[uav] = MarkerStore()
        store.add(pts)
        chunk = self.uavs[uav].record.current_chunk if uav in self.uavs else None
        self.chunk_deposits.setdefault(-1 if chunk is None else chunk, MarkerStore()).add(pts)
        self.state.markers += len(pts)
        t = self._now()
        if t - self._cloud_t >= self.mission.logging.snapshot_interval:
            self.log.cloud(t, self.deposited.points)
            self._cloud_t = t

    def _update_view(self, u: UavRuntime) -> None:
        v = self.state.uavs[u.name]
        st = u.link.status
        v.state = u.record.state.value
        v.mode, v.armed = st.flight_mode, st.armed
        v.battery, v.voltage, v.material = st.battery_fraction, st.battery_voltage, (
            u.record.material_m3 / max(u.record.material_capacity_m3, 1e-12))
        v.heartbeat_age = time.monotonic() - st.last_odometry_wall if st.odometry_count else float(
            "nan")
        v.link = "lost" if u.link_lost else "up"
        v.chunk = u.record.current_chunk
        v.layer = u.pilot.layer
        v.layers = self.chunks[v.chunk].layers if v.chunk in self.chunks else 0
        leg = u.pilot.leg
        printing = leg is not None and leg.kind == "print"
        v.progress = u.pilot.leg_progress if printing else 0.0
        v.tracking_error = u.pilot.tracking_error
        if u.pilot.reference is not None:
            v.reference = tuple(float(x) for x in u.pilot.reference)
        v.paused = u.paused
        if u.pilot.stats.solve_times:
            v.solve_time_ms = 1e3 * float(np.median(u.pilot.stats.solve_times.recent(40)))
        if u.link.latest is not None:
            v.position = tuple(float(x) for x in u.link.latest.position)
        self.state.vehicle_time = self._now()
        # views, not copies: the console draws every marker so far at its own rate
        self.state.deposits = [(name, s.points) for name, s in self._uav_deposits.items()]

    def summary(self) -> dict:
        """The run's metrics (summary.json)."""
        from ..flight.tracking import AxisErrors, SolveTimes

        body, tip = AxisErrors(), AxisErrors()
        solve = SolveTimes()
        per_uav = {}
        for u in self.uavs.values():
            s = u.pilot.stats
            body.merge(s.body_errors)
            tip.merge(s.tip_errors)
            solve.merge(s.solve_times)
            per_uav[u.name] = {
                "odometry_received": s.odometry_received, "odometry_lost": s.odometry_gaps,
                "odometry_reordered": s.odometry_reordered,
                "odometry_rejected": u.link.odometry_rejected,
                "odometry_rejected_by_reason": dict(u.link.gate.counters.by_reason),
                "setpoints_sent": u.link.setpoints_sent, "setpoints_logged": s.setpoints_logged,
                "control_steps": s.control_steps, "solver_failures": s.solver_failures,
                "markers": s.markers, "watchdog_trips": s.watchdog_trips,
                "safety_events": s.safety_events,
                "safety_extruder_off": s.safety_extruder_off,
                "controller_latency_s": _percentiles(s.latencies),
                "deconfliction_hold_s": round(u.pilot.hold_time, 2),
                "body_error": s.body_errors.summary(), "tip_error": s.tip_errors.summary(),
            }
        chunks = []
        for cid, view in sorted(self.state.chunks.items(), key=lambda kv: kv[1].order):
            rec = self.chunk_records.get(cid, {"sorties": []})
            chunks.append({"chunk": cid, "order": view.order, "status": view.status,
                           "start": view.start, "end": view.end, "layers": view.layers,
                           "uav": [s["uav"] for s in rec["sorties"]],
                           "sorties": rec["sorties"]})
        starts = [c["start"] for c in chunks if c["start"] is not None]
        ends = [c["end"] for c in chunks if c["end"] is not None]
        wall = time.monotonic() - self._wall_start
        sim = self._now()
        # the outcome tells the truth: material off its chunk is an error of the print, and a
        # print with material where the structure is not was not completed
        errors = list(self.errors) + self.deposit_check.errors()
        for u in self.uavs.values():  # the monitor acting is a print defect, not a footnote
            if u.pilot.stats.safety_events:
                errors.append(f"{u.name}: the safety monitor held or ended a sortie "
                              f"{u.pilot.stats.safety_events} time(s) (see the event log)")
        completed = self.allocator.finished and self.deposit_check.total_off == 0
        return {
            "mission": self.mission.name,
            "outcome": outcome(self.allocator.finished, errors),
            "completed": completed,
            "chunks_done": self.state.chunks_done, "chunks_total": len(self.state.chunks),
            "errors": errors,
            "makespan_s": (max(ends) - min(starts)) if ends and starts else None,
            "vehicle_time_s": sim, "wall_time_s": wall,
            "realtime_factor": sim / wall if wall > 0 else None,
            "chunks": chunks,
            "tracking": {"uav": body.summary(), "extruder_tip": tip.summary()},
            "nmpc_solve_time_s": {"median": solve.median(), "p95": solve.percentile(95.0),
                                  "max": solve.maximum(), "count": len(solve)},
            "markers": self.state.markers,
            "markers_off_chunk": self.deposit_check.summary(),
            "links": list(self.link_events),
            "min_separation_m": (None if not np.isfinite(self.min_separation)
                                 else round(self.min_separation, 3)),
            "separation_m": self.mission.run.separation,
            "deconfliction_holds": self.deconflict_holds,
            "resumed_from": None if self.resume_point is None else {
                "run_dir": str(self.resume_point.source),
                "done_before": sorted(self.resume_point.done),
                "continued_at_layer": {str(k): v
                                       for k, v in self.resume_point.next_layer.items()},
                "log": self.resume_point.log_note},
            "uavs": per_uav,
        }


def _percentiles(values: list[float]) -> dict:
    """p50 / p99 / max of controller latencies (odometry received -> setpoint sent), s."""
    if not values:
        return {"p50": None, "p99": None, "max": None, "count": 0}
    a = np.asarray(values, dtype=float)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "count": int(a.size)}


def write_summary(summary: dict, run_dir: Path) -> Path:
    path = Path(run_dir) / "summary.json"
    path.write_text(json.dumps(summary, indent=2, default=float))
    return path
