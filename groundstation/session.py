"""A whole print, from mission file to run folder: plan (cached), slice, fly, record, report.

This is what ``groundstation run`` and the console both drive. It owns the run folder, the log,
the emulator process and the runner; the runner owns the flying.

Run folder ``<run.out_dir>/<YYYYmmdd-HHMMSS>-<mission>/``: ``run.mcap``, ``summary.json``,
``report.md``, ``plan/`` (the plan used), ``slices/`` (G-code and UAV paths), ``sitl.log``.
Plans are cached under ``<run.out_dir>/plans/<settings hash>/`` and reused when the mesh and
every planning setting are unchanged.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import FleetError
from .fleet.scheduling.plan_record_store import STORE_FILE
from .mission import Mission, NmpcSettings
from .planning import (
    SearchProgress,
    load_cached_plan,
    plan_mission,
    plan_settings_hash,
    write_plan_outputs,
)
from .planning.plan_file import PLAN_FILE_NAME, Plan
from .planning.planner import CHUNK_DIR
from .recording.run_log import RunLog
from .slicing.plan_slicing import ChunkSlice, PlanSlices, slice_plan, write_slices

if TYPE_CHECKING:  # the runner is imported when a run starts (it pulls in MAVSDK)
    from .fleet.run.runner import MissionRunner, PreparedChunk
    from .recording.live import LiveView

Phase = Callable[[str], None]


@dataclass
class Prepared:
    plan: Plan
    slices: PlanSlices
    plan_dir: Path
    cached: bool


def prepare(mission: Mission, out_root: Path, on_phase: Phase | None = None,
            search_progress: Callable[[SearchProgress], None] | None = None) -> Prepared:
    """Plan (or reuse the cached plan) and slice every chunk; ``search_progress`` hears the
    beam search after every iteration (the console's status line)."""
    say = on_phase or (lambda _msg: None)
    digest = plan_settings_hash(mission)
    plan_dir = plan_cache_dir(mission, out_root, digest)
    plan = load_cached_plan(plan_dir, digest)
    if plan is not None:
        say(f"planning: reusing the cached plan {plan_dir}")
    elif (plan := adopt_planned(mission, plan_dir, digest)) is not None:
        say(f"planning: taking the plan groundstation plan wrote in {planned_dir(mission)}")
    cached = plan is not None
    if plan is None:
        say("planning: beam search for the cuts")
        plan = write_plan_outputs(plan_mission(mission, progress=search_progress), plan_dir)
    say(f"slicing {len(plan.chunks)} chunks")
    slices = slice_plan(plan, mission)
    return Prepared(plan, slices, plan_dir, cached)


def plan_cache_dir(mission: Mission, out_root: Path | None = None,
                   digest: str | None = None) -> Path:
    """Where runs keep this mission's plan and its plan of record: ``<out_root>/plans/<hash>``
    (``out_root``: ``run.out_dir`` by default, as ``groundstation run`` without ``--out``)."""
    digest = digest or plan_settings_hash(mission)
    return Path(out_root or mission.run.out_dir) / "plans" / digest[:16]


def planned_dir(mission: Mission) -> Path:
    """Where ``groundstation plan`` writes this mission's plan without ``--out``."""
    return Path("out") / mission.name


# what adopt_planned takes: the plan, its chunk meshes and pictures, and the plan of record
PLAN_OUTPUTS = (PLAN_FILE_NAME, CHUNK_DIR, "chunks.png", "bsp_tree.png", STORE_FILE)


def adopt_planned(mission: Mission, plan_dir: Path, digest: str) -> Plan | None:
    """Take the plan ``groundstation plan`` wrote into :func:`planned_dir` into the runs' cache
    ``plan_dir`` when it was made from the mission's own settings (not ``--mesh``, ``--seed``
    or ``--units``), with the plan of record stored beside it: the run then flies the very plan
    and schedule the operator reviewed, without searching and solving again. Returns the plan
    as the cache now holds it, or None when there is none to take (or it cannot be copied: the
    run plans as before)."""
    source = planned_dir(mission)
    if source.resolve() == plan_dir.resolve() or load_cached_plan(source, digest) is None:
        return None
    try:
        plan_dir.mkdir(parents=True, exist_ok=True)
        for name in PLAN_OUTPUTS:
            if (source / name).is_dir():
                shutil.copytree(source / name, plan_dir / name, dirs_exist_ok=True)
            elif (source / name).is_file():
                shutil.copy2(source / name, plan_dir / name)
    except OSError:
        return None
    return load_cached_plan(plan_dir, digest)


class RunSession:
    """One run of a mission; ``await run()`` once. ``request_stop()`` from a signal handler."""

    def __init__(self, mission: Mission, out_root: Path | None = None,
                 on_phase: Phase | None = None, resume_from: Path | None = None,
                 live: LiveView | None = None) -> None:
        self.mission = mission
        self.live = live  # a recording.live.LiveView serving the log's channels, or None
        self.resume_from = resume_from
        self.out_root = Path(out_root or mission.run.out_dir)
        self.on_phase = on_phase or (lambda _msg: None)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.run_dir = self.out_root / f"{stamp}-{mission.name}"
        self.runner: MissionRunner | None = None
        self.prepared: Prepared | None = None
        self.summary: dict | None = None
        self._stop_requested = False

    def request_stop(self, reason: str = "stop requested") -> None:
        """Stop printing, everyone home (Ctrl-C). Asked again while the fleet is still coming
        home, it becomes the emergency stop: Ctrl-C twice always lands the fleet now."""
        again = self._stop_requested
        self._stop_requested = True
        if self.runner is None:
            return
        if again:
            self.runner.emergency_stop()
        else:
            self.runner.request_stop(reason)

    def emergency_stop(self) -> None:
        """Extruders off, every vehicle lands where it is (``groundstation estop``, SIGUSR1);
        before the fleet flies there is nothing to land, so the run just stops."""
        if self.runner is not None:
            self._stop_requested = True
            self.runner.emergency_stop()
        else:
            self.request_stop("emergency stop before take-off")

    @property
    def stop_requested(self) -> bool:
        """Whether a stop (or an emergency stop) has been asked for."""
        return self._stop_requested

    async def run(self) -> dict:
        """Plan, slice, fly and record; returns the summary (also in summary.json)."""
        from .control import NmpcController
        from .fleet.link import estop_marker
        from .fleet.link.emulator_process import EmulatorProcess
        from .fleet.run.resume import resume_point
        from .fleet.run.runner import MissionRunner, PreparedChunk, write_summary
        from .fleet.scheduling.optimised_plan import solves_a_plan
        from .fleet.scheduling.plan_record_store import (
            choice_key,
            save_choice,
            stored_plan_of_record,
        )

        mission = self.mission
        resume = None
        if self.resume_from is not None:  # fail before anything is planned or flown
            resume = resume_point(self.resume_from, mission)
            self.on_phase(f"resuming {self.resume_from}: {len(resume.done)} chunk(s) done, "
                          f"{len(resume.next_layer)} to finish from a layer ({resume.log_note})")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        loop = asyncio.get_running_loop()
        self.prepared = await loop.run_in_executor(
            None, prepare, mission, self.out_root, self.on_phase)
        shutil.copytree(self.prepared.plan_dir, self.run_dir / "plan", dirs_exist_ok=True)
        await loop.run_in_executor(None, write_slices, self.prepared.slices,
                                   self.run_dir / "slices", False)
        chunks = [self._prepared_chunk(PreparedChunk, s) for s in self.prepared.slices.slices]
        top = max(c.top_z for c in chunks)
        self.on_phase("warming up the NMPC")
        warm = NmpcController(mission.nmpc)
        await loop.run_in_executor(None, warm.warm_up)
        run_log = RunLog(self.run_dir / "run.mcap", flush_interval=mission.logging.flush_interval,
                         chunk_size=mission.logging.chunk_size,
                         compression=mission.logging.compression, live=self.live)
        self._record_static(run_log, chunks)
        # the plan of record (parallel, run.schedule optimised or best) before the emulator
        # starts: its vehicles wait at most sitl's start timeout for us, and solving takes up
        # to a minute (read back from the plan's folder when this plan was flown before)
        if solves_a_plan(mission.run):
            self.on_phase("scheduling: the plan of record")
        stored = self.prepared.plan_dir / STORE_FILE
        choice = await loop.run_in_executor(None, stored_plan_of_record, mission, chunks, stored)
        # the run folder keeps the plan of record it flies, and none when it flies without
        # one (the plan's folder may hold an earlier run's)
        flown = self.run_dir / "plan" / STORE_FILE
        if solves_a_plan(mission.run) and chunks:
            failed = save_choice(flown, choice_key(mission, chunks), choice)
            if failed:  # the runner logs the plan's source
                choice.source = f"{choice.source}; {failed}" if choice.source else failed
        else:
            flown.unlink(missing_ok=True)
        emulator = None
        try:
            addresses = [u.address for u in mission.fleet.uavs]
            if mission.sitl.enabled:
                self.on_phase(f"starting the emulator ({len(mission.fleet.uavs)} vehicles, "
                              f"x{mission.sitl.speed:g})")
                emulator = EmulatorProcess(mission, self.run_dir)
                emulator.start()
                addresses = emulator.addresses()
            elif not all(addresses):
                raise FleetError("sitl.enabled is false but not every UAV has an address")
            nmpc = _nmpc_settings(mission)
            self.runner = MissionRunner(mission, chunks, self.run_dir, run_log, addresses,
                                        lambda: NmpcController(nmpc), top, resume=resume,
                                        plan_choice=choice)
            if self._stop_requested:
                self.runner.request_stop("stop requested before take-off")
            self.on_phase("flying")
            # a full garbage collection of everything imported and prepared so far takes
            # 50-100 ms: long enough to starve a sped-up vehicle of setpoints. Freeze it.
            gc.collect()
            gc.freeze()
            estop_marker.write_live(self.run_dir, mission, addresses)  # for groundstation estop
            summary = await self.runner.run()
        finally:
            estop_marker.remove_live(self.run_dir)
            run_log.close()
            if emulator is not None:
                emulator.stop()
        summary["deposition"] = self._deposition_score()
        summary["run_dir"] = str(self.run_dir)
        summary["plan_cached"] = self.prepared.cached
        write_summary(summary, self.run_dir)
        from .reporting.markdown import write_report  # after the flight: reporting is heavy

        write_report(self.run_dir, str(summary.get("mission", self.mission.name)), summary)
        self.summary = summary
        return summary

    def _deposition_score(self) -> dict | None:
        """The markers laid scored against the G-code beads (reporting.deposition_score)."""
        from .reporting.deposition_score import extruding_segments, score_deposition

        if self.runner is None or self.prepared is None:
            return None
        targets = {s.chunk_id: extruding_segments(s.toolpath.start, s.toolpath.end,
                                                  s.toolpath.extrude)
                   for s in self.prepared.slices.slices}
        resumed = self.runner.resume_point
        if resumed is not None:  # chunks an earlier run finished were laid in its log
            targets = {c: t for c, t in targets.items() if c not in resumed.done}
        bounds = {c.id: (np.asarray(c.bounds[0]), np.asarray(c.bounds[1]))
                  for c in self.prepared.plan.chunks}
        stores = self.runner.chunk_deposits
        ids = sorted(stores)
        markers = np.vstack([stores[c].points for c in ids] or [np.zeros((0, 3))])
        chunk = np.concatenate([np.full(len(stores[c]), c) for c in ids] or [np.zeros(0, int)])
        return score_deposition(targets, bounds, markers, chunk,
                                self.mission.slicer.bead_width).as_dict()

    def _prepared_chunk(self, cls: type[PreparedChunk], s: ChunkSlice) -> PreparedChunk:
        if self.prepared is None:
            raise FleetError("the mission is not sliced yet")
        chunk = self.prepared.plan.chunk(s.chunk_id)
        import trimesh

        mesh: Any = trimesh.load(chunk.mesh_path, force="mesh")  # a Trimesh (force)
        tip = s.tip_path
        moves = np.flatnonzero(np.asarray(tip.extrude, bool))
        segments = np.stack([tip.points[moves - 1], tip.points[moves]], axis=1).reshape(-1, 3)
        return cls(chunk_id=chunk.id, order=chunk.order, depends_on=chunk.depends_on,
                   path=s.path, layers=len(s.path.layers()), material_m3=s.material_volume,
                   top_z=float(chunk.bounds[1][2]), tip_points=segments,
                   mesh_vertices=np.asarray(mesh.vertices), mesh_faces=np.asarray(mesh.faces),
                   seed=chunk.seed, volume_m3=chunk.volume_m3)

    def _record_static(self, run_log: RunLog, chunks: list) -> None:
        rec = run_log.recorder
        if self.mission.source is not None:
            with contextlib.suppress(OSError):
                rec.attach(self.mission.source.name, "application/toml",
                           self.mission.source.read_bytes())
        rec.metadata("run", {"mission": self.mission.name, "run_dir": str(self.run_dir),
                             "speed": str(self.mission.sitl.speed),
                             "link_timeout": str(self.mission.run.link_timeout)})
        from .fleet.run.resume import slicer_record

        rec.metadata("slicer", slicer_record(self.mission))  # what a resume must match
        for c in chunks:
            run_log.chunk_mesh(0.0, c.chunk_id, c.mesh_vertices, c.mesh_faces, c.order)
            if len(c.tip_points):
                run_log.toolpath(0.0, c.chunk_id, c.tip_points, c.order)


LOCKSTEP_SOLVE_BUDGET = 1.0  # s: in strict lockstep only nmpc.max_iterations bounds a solve


def _nmpc_settings(mission: Mission) -> NmpcSettings:
    """The NMPC settings the run's controllers use. In strict lockstep (emulated runs) a solve
    is bounded by its iteration count alone: a wall-time budget would let the machine's load
    change the setpoints, and so the flight, which strict lockstep promises it never does."""
    if mission.sitl.enabled and mission.sitl.lockstep:
        return replace(mission.nmpc, time_budget=LOCKSTEP_SOLVE_BUDGET)
    return mission.nmpc
