"""Flies one UAV: the NMPC on the vehicle clock, the extruder, emulated deposition, the log.

Control runs inside the odometry callback: each mocap sample whose vehicle time reaches the next
control instant triggers one NMPC step and one attitude setpoint, so the loop follows the vehicle
clock at any simulation speed and never runs on stale state. Between legs the pilot holds the
last point of the previous leg; it always has something to track while in offboard.

A watchdog stops offboard when the vehicle's clock has run ``stale_after`` past the last fresh
setpoint (the controller stalled while the vehicle flew on); the last setpoint is re-sent only
briefly to bridge a late odometry sample, never indefinitely.

Strict lockstep (emulated runs, docs/sitl.md): every sample due for control is answered to the
emulator with its own time stamp, right after the setpoint computed from it, once everything it
set off on this side has run (tasks woken, commands acknowledged). Samples arriving meanwhile
wait their turn. The emulator's clock waits for that answer, so what the ground station does in
response to a sample happens at the same vehicle time however loaded the machine is. A due sample
the odometry gate rejected is answered too, with a tick and no setpoint, when its stamp lies
within ``stale_after`` of the last accepted sample (see ``_on_rejected``): the clock does not
wait its timeout for a mocap glitch, and control never sees the implausible pose.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ...control.controller import NmpcController
from ...control.estimator import DisturbanceEstimator
from ...control.presets import make_estimator
from ...errors import FleetError
from ...mission import Mission
from ...recording.run_log import RunLog
from ..link import frames
from ..link.vehicle_link import LOCKSTEP_HELLO, LOCKSTEP_SETPOINT, LOCKSTEP_TICK, VehicleLink
from ..link.vehicle_state import Odometry
from .control_clock import ControlClock, to_us
from .deposition import MarkerEmitter
from .legs import Leg, PolylinePath
from .safety import SafetyLimits, SafetyMonitor, Stage
from .tracking import AxisErrors, SolveTimes

log = logging.getLogger(__name__)

STALE_AFTER_WALL = 1.5  # s; longer than the link monitor's loss floor, which acts first


@dataclass
class PilotStats:
    """What the pilot measured, for summary.json."""

    body_errors: AxisErrors = field(default_factory=AxisErrors)
    tip_errors: AxisErrors = field(default_factory=AxisErrors)
    solve_times: SolveTimes = field(default_factory=SolveTimes)
    solver_failures: int = 0
    control_steps: int = 0
    odometry_received: int = 0
    odometry_gaps: int = 0  # samples missing, judged from the odometry timestamps
    odometry_reordered: int = 0  # samples that arrived after a newer one (network jitter)
    rejected_answered: int = 0  # strict lockstep: implausible samples answered with a tick
    setpoints_logged: int = 0
    markers: int = 0
    watchdog_trips: int = 0
    safety_events: int = 0  # safety monitor holds and ended sorties
    safety_extruder_off: int = 0  # times the monitor switched the extruder off (tip error)
    latencies: list[float] = field(default_factory=list)  # odometry received -> setpoint sent, s


class Pilot:
    """One UAV's control loop; see the module docstring."""

    def __init__(self, link: VehicleLink, controller: NmpcController, mission: Mission,
                 run_log: RunLog, colour_index: int,
                 on_markers: Callable[[str, np.ndarray], None] | None = None) -> None:
        self.link = link
        self.name = link.name
        self.controller = controller
        self.mission = mission
        self.log = run_log
        self.colour_index = colour_index
        self.on_markers = on_markers
        self.stats = PilotStats()
        self.dt = 1.0 / mission.run.control_rate
        self.l_ex = mission.extruder.length
        self.gravity = mission.nmpc.gravity
        self.emitter = MarkerEmitter(mission.extruder.marker_radius, mission.extruder.spray_offset)
        self.observer: DisturbanceEstimator = make_estimator(mission.nmpc)  # [nmpc] estimator
        self.leg: Leg | None = None
        self.print_chunk: int | None = None  # the chunk of the last print leg (its deposit)
        self.safety = SafetyMonitor(SafetyLimits.from_run(mission.run), on_event=self._safety_event)
        self._tip_ref: np.ndarray | None = None  # where the tip should be, while extruding
        self.layer = -1
        self.extruder_commanded = False
        self.extruder_confirmed: bool | None = False
        self.yaw = float("nan")  # heading held during the flight (ENU), set on the first sample
        self.stale_after = 0.2  # s of vehicle time flown without a fresh setpoint
        # s of wall time without a fresh setpoint: the vehicle clock as we see it may have
        # stopped (no believable odometry), yet the vehicle flies on its last attitude
        self.stale_after_wall = STALE_AFTER_WALL
        self.resend_for = 0.2  # s of wall time the last setpoint may be repeated
        speed = mission.sitl.speed if mission.sitl.enabled else 1.0
        self.keepalive = max(0.01, 0.5 * self.dt / speed)  # s of wall time
        # s of wall time the reported mode may lag behind our offboard request (heartbeats
        # come once per second of vehicle time)
        self.mode_grace = max(0.15, 1.5 / speed)
        self.offboard_active = False
        self.streaming = False
        self.reference: np.ndarray | None = None  # body reference at the last control step
        self.tracking_error = float("nan")  # |reference - position| at the last step, m
        self.leg_progress = 0.0  # fraction of the current leg's duration flown
        self.held = False  # deconfliction: the reference stands still, the extruder is off
        self.backing = False  # held and backing off: the leg's clock runs backwards
        self.hold_time = 0.0  # s of vehicle time spent held
        self.stalled_s = 0.0  # s the current leg has gone without new ground (Leg.progress)
        self._prev_control_t: float | None = None
        self._control_clock = ControlClock(self.dt)  # integer microseconds: see its module
        self._leg_done: asyncio.Future | None = None
        self._last_setpoint_wall = 0.0
        self._last_setpoint_t: float | None = None  # vehicle time of the last fresh setpoint
        self._last_odometry_t: float | None = None
        self._pending_markers: list[np.ndarray] = []
        self._marker_batch_t = 0.0
        self._marker_batches = 0
        self._status_t = -1.0
        self._extruder_task: asyncio.Task | None = None
        self._watchdog: asyncio.Task | None = None
        self.link.on_odometry = self._on_odometry
        self.link.on_rejected_sample = self._on_rejected
        # strict lockstep: samples wait in the link while the answer to one is pending
        self.lockstep = bool(getattr(link, "lockstep", False))
        self._answer: tuple[int | None, int] | None = None  # (kind, stamp in us) pending
        self._answer_hops = 0
        self._time_waiters: list[tuple[float, asyncio.Future]] = []
        self._hold_from_us: int | None = None  # strict lockstep: the clock stops there
        if self.lockstep:
            self.link.send_lockstep(LOCKSTEP_HELLO, 0.0, 0.0)

    # -- public ----------------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray | None:
        return None if self.link.latest is None else self.link.latest.position

    async def fly(self, leg: Leg) -> Leg:
        """Track ``leg`` until it is done (end reached and settled, or its timeout passed)."""
        if self._watchdog is not None and not self.streaming:
            # offboard was lost while no leg was flying (idle hover): nothing would track
            # this leg, so the sortie must fail now rather than wait forever
            raise FleetError(f"{self.name}: not in offboard (lost while idle)")
        loop = asyncio.get_running_loop()
        self._leg_done = loop.create_future()
        leg.t0 = None  # set by the next odometry sample, on the vehicle clock
        if leg.kind == "print":
            self.print_chunk = leg.chunk_id
        self.safety.reset()
        self.leg = leg
        try:
            await self._leg_done
        finally:
            self._leg_done = None
        return leg

    def set_held(self, held: bool, back: bool = False) -> None:
        """Deconfliction: stop (True) or restart (False) the current leg where it is; with
        ``back`` the held leg's clock runs backwards, so the UAV backs off along the way it
        came (the live rule's ``"back"``; never before the leg's start)."""
        if held != self.held or (held and back != self.backing):
            text = ("way clear: going on" if not held else
                    "backing off: another UAV needs the way" if back else
                    "holding: another UAV is in the way")
            self.log.event(self._now(), "warning" if held else "info", self.name, text)
        self.held = held
        self.backing = held and back

    def hold_here(self) -> None:
        """Track the current position (used before take-off and after a leg is cancelled)."""
        if self.link.latest is None:
            return
        p = self.link.latest.position.copy()
        self.leg = Leg("hover", PolylinePath(p[None, :], 1.0, 1.0))
        self.leg.t0 = None

    async def start_streaming(self) -> None:
        """Hold the current position and stream setpoints at the control rate (PX4 refuses
        offboard unless setpoints are already arriving)."""
        self.hold_here()
        self._send_hover_setpoint()
        self.observer.reset()  # a new flight (mass, battery, material changed on the pad)
        self.streaming = True
        await self._wait_vehicle_time(3 * self.dt)

    async def start_offboard(self) -> None:
        """Switch to offboard (streaming must have started)."""
        if not self.streaming:
            await self.start_streaming()
        await self.link.start_offboard()
        self.offboard_active = True
        if self._watchdog is None:
            self._watchdog = asyncio.create_task(self._watch(), name=f"watchdog-{self.name}")

    async def wait_vehicle_time(self, seconds: float, timeout: float = 5.0) -> None:
        """Sleep ``seconds`` of this vehicle's clock (at most ``timeout`` of wall time)."""
        await self._wait_vehicle_time(seconds, timeout)

    async def wait_until(self, t: float, timeout: float = 5.0) -> None:
        """Sleep until this vehicle's clock reads ``t`` (at most ``timeout`` of wall time)."""
        await self._wait_vehicle_time(t - self._now(), timeout)

    def hold_clock_from(self, t: float, wall_max: float) -> None:
        """Strict lockstep: leave the first due sample at or after vehicle time ``t``
        unanswered, so the emulator's clock stands there, until :meth:`release_clock` (at
        most ``wall_max`` s of wall time, below the emulator's lockstep timeout).

        Why: the run's start waits on wall-time things (MAVSDK's telemetry, the preflight),
        and meanwhile the clock ran on a few hundredths of a second more on one machine than
        on another, so the first chunk took off a control step apart in two runs."""
        self._hold_from_us = to_us(t)
        asyncio.get_running_loop().call_later(wall_max, self.release_clock)

    def release_clock(self) -> None:
        """End :meth:`hold_clock_from`: the held sample is answered and the clock runs on."""
        if self._hold_from_us is None:
            return
        self._hold_from_us = None
        if self._answer is not None:
            asyncio.get_running_loop().call_soon(self._send_answer)

    def control_instant(self, t: float) -> float:
        """The first of this pilot's control instants at or after vehicle time ``t``: in strict
        lockstep the samples the emulator's clock waits for (the fleet's decisions are taken
        there, allocation_loop._fleet_at)."""
        return self._control_clock.instant_from(to_us(t)) / 1e6

    async def _wait_vehicle_time(self, seconds: float, timeout: float = 5.0) -> None:
        """Sleep until the vehicle clock has advanced by ``seconds`` (or ``timeout`` wall).

        Woken by the odometry sample that reaches the time, before it is answered in strict
        lockstep, so the caller goes on at the same vehicle time on any machine."""
        if seconds <= 0.0 and self.link.latest is not None:
            return
        future = asyncio.get_running_loop().create_future()
        self._time_waiters.append((self._now() + seconds, future))
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(future, timeout)
        self._time_waiters = [w for w in self._time_waiters if w[1] is not future]

    async def stop(self) -> None:
        """Extruder off, setpoints and offboard off; the caller lands or holds the vehicle."""
        await self.set_extruder(False)
        await self._stop_streaming()

    async def _stop_streaming(self) -> None:
        """No more setpoints, the watchdog ended, the markers so far flushed to the log."""
        self.offboard_active = False
        self.streaming = False
        if self._watchdog is not None:
            self._watchdog.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._watchdog
            self._watchdog = None
        self._flush_markers(force=True)

    async def set_extruder(self, on: bool) -> None:
        """Command the extruder and wait for the vehicle's acknowledgement."""
        self.extruder_commanded = on
        try:
            await self.link.set_extruder(on)
            self.extruder_confirmed = on
        except Exception as exc:  # noqa: BLE001 - reported, the print goes on without markers
            self.extruder_confirmed = None
            self.log.event(self._now(), "error", self.name, f"extruder command failed: {exc}")
        if not on:
            self.emitter.reset()

    # -- the loop --------------------------------------------------------------------------------
    def _on_odometry(self, od: Odometry, latest: bool = True) -> None:
        rx_wall = self.link.sample_rx_wall
        if self.lockstep:
            latest = True  # the emulator waits for us: every due sample is controlled on
        st = self.stats
        st.odometry_received += 1
        in_order = self._last_odometry_t is None or od.t > self._last_odometry_t
        if not in_order:
            # a sample overtaken on the network: it was counted as a gap when its successor
            # came, so it is one fewer lost; logged, but neither deposited nor controlled on
            st.odometry_gaps = max(0, st.odometry_gaps - 1)
            st.odometry_reordered += 1
        elif self._last_odometry_t is not None:
            expected = 1.0 / self.mission.sitl.odometry_rate
            gap = od.t - self._last_odometry_t
            if gap > 1.5 * expected:
                st.odometry_gaps += int(round(gap / expected)) - 1
        if in_order:
            self._last_odometry_t = od.t
        if not np.isfinite(self.yaw):
            self.yaw = od.yaw
        # the extruder hangs along the thrust (body z) axis; scalar math, this runs per sample
        ax, ay, az = frames.thrust_axis(od.roll, od.pitch)
        px, py, pz = od.position.tolist()
        length = self.l_ex
        tip = np.array([px - length * ax, py - length * ay, pz - length * az])
        self.log.odometry(self.name, od.t, od.position, od.velocity, od.q_enu_flu, od.roll,
                          od.pitch, od.yaw, tip)
        if not in_order:
            return
        stamp_us = to_us(od.t)
        if self.lockstep:  # the next sample waits until this side has settled on this one
            self._hold_for_answer(None, stamp_us)
        self._deposit(od, tip, (-ax, -ay, -az))
        if self.streaming:  # every sample, not only the control steps (if it can use them)
            self.observer.observe(od.t, od.model_state())
        if od.t - self._status_t >= 0.5:
            self._log_status(od.t)
        if self._time_waiters:
            for t, future in self._time_waiters:
                if od.t + 1e-9 >= t and not future.done():
                    future.set_result(None)
        if latest and self._control_clock.due(stamp_us):
            sent = self._control(od, tip, rx_wall)
            self._control_clock.advance(stamp_us)
            if self.lockstep:  # due: the emulator waits for this answer
                self._answer = (LOCKSTEP_SETPOINT if sent else LOCKSTEP_TICK, stamp_us)

    def _on_rejected(self, od: Odometry) -> None:
        """Strict lockstep: a sample the odometry gate rejected, in its turn among the others.

        Why answer it at all: the emulator may await exactly this sample (a genuine one that a
        mocap glitch made implausible), and unanswered its clock would stand still for
        ``sitl.lockstep_timeout`` of wall time. It is answered with a tick and nothing else: no
        setpoint is computed, the state, the observer, the deposit and the control schedule
        stay those of the last accepted sample, so the vehicle flies on the last setpoint.

        Which: only a due sample stamped after the last accepted one and at most
        ``stale_after`` past it, the time the vehicle may fly on one setpoint anyway. A stamp
        in the future or the past (a forger's, a clock glitch) is never answered, so it cannot
        move the emulator's clock; and the answer promises the control instant already due, so
        the emulator awaits the very next sample it sends. A glitch that lasts longer is left
        unanswered as before: the clock waits, and the failsafes act as on a vehicle.
        """
        last = self._last_odometry_t
        if not self.lockstep or last is None or not last < od.t <= last + self.stale_after:
            return
        stamp_us = to_us(od.t)
        if not self._control_clock.due(stamp_us):
            return  # the emulator awaits no sample before the next control instant
        self.stats.rejected_answered += 1
        self._hold_for_answer(LOCKSTEP_TICK, stamp_us)

    def _hold_for_answer(self, kind: int | None, stamp_us: int) -> None:
        """Strict lockstep: the link holds the next samples until :meth:`_send_answer` has
        answered this one (``kind`` None: decided once its control step has run)."""
        self._answer, self._answer_hops = (kind, stamp_us), 0
        self.link.holding = True
        asyncio.get_running_loop().call_soon(self._send_answer)

    def _send_answer(self) -> None:
        """Strict lockstep: once this side has settled on a sample (see the module
        docstring), answer it if it was due, then take the next sample that waited."""
        if self._answer is None:
            return
        if (self._hold_from_us is not None and self._answer[0] is not None
                and self._answer[1] >= self._hold_from_us):
            return  # the clock is held here: release_clock answers it
        if self.link.commands_in_flight > 0:
            self.link.on_idle = lambda: asyncio.get_running_loop().call_soon(self._send_answer)
            return
        if self._answer_hops < MAX_ANSWER_HOPS and _others_ready(asyncio.get_running_loop()):
            self._answer_hops += 1  # tasks woken by this sample run first
            asyncio.get_running_loop().call_soon(self._send_answer)
            return
        kind, stamp = self._answer
        self._answer = None
        if kind is not None:
            self.link.send_lockstep(kind, stamp / 1e6, self._control_clock.next_in(stamp))
        self.link.holding = False
        self.link.release_held()

    def _control(self, od: Odometry, tip: np.ndarray, rx_wall: float = 0.0) -> bool:
        """One NMPC step on ``od``; True when a setpoint was sent."""
        leg = self.leg
        if leg is None or not self.streaming:
            return False
        if leg.t0 is None:
            leg.t0 = od.t - leg.start_s
        elif (self.held or self.safety.holding) and self._prev_control_t is not None:
            # held (deconfliction or the safety monitor): the leg's clock stops, so the
            # reference stays where it was
            step = od.t - self._prev_control_t
            leg.t0 = min(leg.t0 + (2.0 * step if self.backing else step), od.t)
            self.hold_time += step
        self._prev_control_t = od.t
        t_rel = od.t - leg.t0
        self.stalled_s = leg.progress(t_rel, od.t)
        x = od.model_state()
        d = self.observer.estimate(od.t, x)
        out = self.controller.step(t_rel, x, leg.path, disturbance=d)
        u = np.asarray(out.u, dtype=float)
        self.observer.applied(od.t, x, u)
        self.link.send_attitude(u[0], u[1], u[2], self.yaw, self.gravity)
        self._last_setpoint_wall = time.monotonic()
        self._last_setpoint_t = od.t
        st = self.stats
        if rx_wall > 0.0:
            st.latencies.append(self._last_setpoint_wall - rx_wall)
        st.control_steps += 1
        stats = out.stats
        st.solve_times.append(float(stats.solve_time))
        if out.fallback:
            st.solver_failures += 1
        p_ref, v_ref = leg.path.sample(np.array([t_rel]))
        p_ref, v_ref = p_ref[0], v_ref[0]
        self.reference = p_ref
        self.tracking_error = float(np.linalg.norm(p_ref - od.position))
        self.leg_progress = min(1.0, t_rel / leg.path.duration) if leg.path.duration > 0 else 1.0
        tip_ref = p_ref - np.array([0.0, 0.0, self.l_ex])
        wants = (leg.kind == "print" and t_rel >= leg.extrude_from
                 and leg.path.extruding_at(t_rel))
        layer = leg.path.layer_at(t_rel) if leg.kind == "print" else -1
        stage = Stage.NORMAL
        if leg.kind == "print":
            nmpc_ok = not out.fallback and stats.exit_status == "converged"
            tip_error = float(np.linalg.norm(tip_ref - tip)) if wants else None
            stage = self.safety.step(od.t, self.tracking_error, tip_error, nmpc_ok)
        extrude = wants and not self.held and self.safety.extruder_allowed
        self._tip_ref = tip_ref if wants else None
        thrust_norm = frames.thrust_to_normalised(u[0], self.gravity, self.link.hover_thrust)
        self.log.setpoint(self.name, od.t, float(u[0]), float(u[1]), float(u[2]), thrust_norm)
        st.setpoints_logged += 1
        self.log.nmpc(self.name, od.t, stats.iterations, stats.exit_status,
                      float(stats.solve_time), float(stats.fpr), float(stats.cost), d,
                      cpu_time=float(stats.cpu_time))
        self.log.reference(self.name, od.t, p_ref, v_ref, tip_ref, extrude, layer, leg.chunk_id,
                           leg.kind)
        self.log.transform(self.name, od.t, od.position, od.q_enu_flu)
        if extrude and self.extruder_confirmed:
            st.body_errors.add(p_ref, od.position)
            st.tip_errors.add(tip_ref, tip)
        if leg.kind == "print":
            if layer != self.layer and layer >= 0:
                self.layer = layer
            if extrude != self.extruder_commanded:
                self._switch_extruder(extrude)
        if stage is Stage.ABORT and self._leg_done is not None and not self._leg_done.done():
            # not recovered: the sortie ends at this layer, the chunk is handed over from it
            leg.interrupted_at_layer = max(layer, leg.path.layers()[0])
            leg.meta["safety_abort"] = True
            self._end_leg(leg, od.position)
            return True
        self._check_leg_done(leg, t_rel, od.position, p_ref)
        return True

    def _check_leg_done(self, leg: Leg, t_rel: float, p: np.ndarray, p_ref: np.ndarray) -> None:
        if self._leg_done is None or self._leg_done.done():
            return
        if leg.stop_at_layer_end and leg.kind == "print":
            layer = leg.path.layer_at(t_rel)
            if leg.meta.get("stop_layer") is None:
                leg.meta["stop_layer"] = layer
            elif layer != leg.meta["stop_layer"]:  # the layer in progress is complete
                leg.interrupted_at_layer = layer
                self._end_leg(leg, p)
                return
        if t_rel < leg.path.duration:
            return
        settled = np.linalg.norm(p - p_ref) <= leg.settle_tolerance
        late = t_rel > leg.path.duration + leg.settle_timeout
        if settled or late:
            leg.finished_late = late and not settled
            self._end_leg(leg, p_ref)

    def _end_leg(self, leg: Leg, hold_at: np.ndarray) -> None:
        """Finish ``leg`` and keep holding ``hold_at`` until the next leg arrives."""
        if leg.kind == "print" and self.extruder_commanded:
            self._switch_extruder(False)
        self.leg = Leg("hover", PolylinePath(np.asarray(hold_at)[None, :], 1.0, 1.0))
        self._leg_done.set_result(leg)

    def _switch_extruder(self, on: bool) -> None:
        self.extruder_commanded = on
        if self._extruder_task is not None and not self._extruder_task.done():
            self._extruder_task.add_done_callback(
                lambda _t: self._switch_extruder(self.extruder_commanded)
                if self.extruder_confirmed != self.extruder_commanded else None)
            return
        self._extruder_task = asyncio.get_running_loop().create_task(self.set_extruder(on))

    def _send_hover_setpoint(self) -> None:
        od = self.link.latest
        yaw = od.yaw if od is not None else 0.0
        self.yaw = yaw
        thrust = self.mission.nmpc.u_min[0]
        self.link.send_attitude(thrust, 0.0, 0.0, yaw, self.gravity)
        self._last_setpoint_wall = time.monotonic()
        self._last_setpoint_t = od.t if od is not None else None
        # every setpoint sent is in the log, the idle one before offboard included
        self.log.setpoint(self.name, self._now(), float(thrust), 0.0, 0.0,
                          frames.thrust_to_normalised(thrust, self.gravity,
                                                      self.link.hover_thrust))
        self.stats.setpoints_logged += 1

    def _safety_event(self, t: float, level: str, text: str) -> None:
        self.log.event(t, level, self.name, text)
        if level == "error":
            self.stats.safety_events += 1
        elif "extruder off" in text:
            self.stats.safety_extruder_off += 1

    # -- deposition ------------------------------------------------------------------------------
    def _deposit(self, od: Odometry, tip: np.ndarray, down: tuple[float, float, float]) -> None:
        on = bool(self.extruder_confirmed) and self.link.status.extruder_on is not False
        if on:  # no marker while the tip is over the safety limit (checked every sample)
            ref = self._tip_ref
            error = None if ref is None else float(np.linalg.norm(tip - ref))
            on = self.safety.tip_sample(od.t, error)
            if not on and self.extruder_commanded:
                self._switch_extruder(False)
        new = self.emitter.update(tip, down, on)
        if len(new):
            self._pending_markers.append(new)
            self.stats.markers += len(new)
            if self.on_markers is not None:
                self.on_markers(self.name, new)
        if od.t - self._marker_batch_t >= 0.5:
            self._flush_markers(t=od.t)

    def _flush_markers(self, t: float | None = None, force: bool = False) -> None:
        if not self._pending_markers:
            if t is not None:
                self._marker_batch_t = t
            return
        t = self._now() if t is None else t
        pts = np.vstack(self._pending_markers)
        self._pending_markers.clear()
        self._marker_batches += 1
        self.log.markers(t, f"markers/{self.name}/{self._marker_batches}", pts,
                         self.mission.extruder.marker_radius, self.colour_index)
        self._marker_batch_t = t

    # -- status and watchdog ---------------------------------------------------------------------
    def log_status(self) -> None:
        """Record the vehicle's status now (mode, armed, battery, extruder)."""
        self._log_status(self._now())

    def _log_status(self, t: float) -> None:
        s = self.link.status
        ext = "unknown" if s.extruder_on is None else ("on" if s.extruder_on else "off")
        self.log.status(self.name, t, mode=s.flight_mode, armed=s.armed,
                        battery=_finite(s.battery_fraction), voltage=_finite(s.battery_voltage),
                        extruder=ext, material=_finite(s.material_fraction),
                        state=self.leg.kind if self.leg else "idle")
        self._status_t = t

    def _now(self) -> float:
        return self.link.latest.t if self.link.latest is not None else 0.0

    def suspend_leg(self) -> bool:
        """End the current leg where the UAV is (extruder off, hovering there), noting how far
        it got in ``Leg.suspended_at``: a blocked printer steps aside and resumes later from
        there. False when no leg had started."""
        leg, od = self.leg, self.link.latest
        if (self._leg_done is None or self._leg_done.done() or leg is None or od is None
                or leg.t0 is None):
            return False
        leg.suspended_at = min(max(0.0, od.t - leg.t0), leg.path.duration)
        self._end_leg(leg, od.position)
        return True

    def abort_leg(self, reason: str, error: type[FleetError] = FleetError) -> bool:
        """End the current leg with ``error`` (the sortie that awaits it decides what next);
        False when no leg was being flown."""
        if self._leg_done is not None and not self._leg_done.done():
            self._leg_done.set_exception(error(f"{self.name}: {reason}"))
            return True
        return False

    async def halt(self) -> None:
        """Stop streaming setpoints without commanding anything (the link is down): the
        vehicle's own failsafe takes over. Markers so far are flushed."""
        self.extruder_confirmed = None  # unknown until the vehicle reports again
        self.emitter.reset()
        await self._stop_streaming()

    async def _watch(self) -> None:
        """Keep-alive, staleness and mode watchdog.

        * A control step is due every ``dt`` of vehicle time; when odometry is briefly late
          (a loaded machine, a sped-up emulator) the last setpoint is re-sent every
          ``keepalive`` for at most ``resend_for`` of wall time, so the vehicle's own
          offboard-loss failsafe does not fire on a gap the controller will catch up with, but
          a vehicle we no longer hear from is never fed a stale attitude for long.
        * The vehicle's clock ran ``stale_after`` past the last fresh setpoint: the controller
          has stalled while the vehicle flew on; offboard is stopped and the vehicle holds.
          Judged on the vehicle clock, so a sped-up emulator that waits for us (lockstep) does
          not count as a stall, and a 10x one is not given ten times longer.
        * Also on the wall clock (``stale_after_wall``): when no believable odometry arrives
          the vehicle clock as we know it stands still, yet the vehicle flies on.
        * The vehicle left offboard by itself (failsafe, operator, disarm): the leg ends.
        """
        period = self.keepalive
        left_offboard_wall: float | None = None
        last = smooth_since = time.monotonic()
        while True:
            await asyncio.sleep(period)
            now = time.monotonic()
            if now - last > max(0.25, 10 * period):
                smooth_since = now  # this process stalled: its own stall is no one's silence
            last = now
            if not self.offboard_active:
                left_offboard_wall = None
                continue
            age = now - self._last_setpoint_wall
            if self.keepalive < age <= self.resend_for:
                self.link.resend_attitude()
            flown = (self._now() - self._last_setpoint_t
                     if self._last_setpoint_t is not None else 0.0)
            silent = now - max(self._last_setpoint_wall, smooth_since)
            if flown > self.stale_after or silent > self.stale_after_wall:
                self.stats.watchdog_trips += 1
                self.offboard_active = False
                self.streaming = False
                why = (f"{flown:.2f} s of vehicle time" if flown > self.stale_after
                       else f"{silent:.2f} s of wall time")
                self.log.event(self._now(), "error", self.name,
                               f"setpoints stale ({why} without a fresh one): offboard "
                               "stopped, vehicle holds")
                self.abort_leg("setpoints went stale (controller stalled)")
                with contextlib.suppress(Exception):
                    await self.link.stop_offboard()
                    await self.link.hold()
                continue
            # the vehicle left offboard by itself (failsafe, operator, disarm)
            if self.link.status.flight_mode != "OFFBOARD" or not self.link.status.armed:
                left_offboard_wall = left_offboard_wall or now
                if now - left_offboard_wall > self.mode_grace:
                    self.offboard_active = False
                    self.streaming = False
                    why = (f"vehicle left offboard (mode {self.link.status.flight_mode}, "
                           f"{'armed' if self.link.status.armed else 'disarmed'})")
                    self.log.event(self._now(), "error", self.name, why)
                    self.abort_leg(why)
            else:
                left_offboard_wall = None


MAX_ANSWER_HOPS = 50  # event-loop turns a lockstep answer waits for woken tasks, at most


def _others_ready(loop: asyncio.AbstractEventLoop) -> bool:
    """True when callbacks other than lockstep answers wait in the loop's ready queue.

    Reads the loop's queue (an implementation detail of asyncio's base loop); without it the
    answer waits the full MAX_ANSWER_HOPS turns, which is slower but still settled."""
    ready = getattr(loop, "_ready", None)
    if ready is None:
        return True
    try:  # MAVSDK's threads append to it (call_soon_threadsafe): take a snapshot
        handles = tuple(ready)
    except RuntimeError:
        return True
    for handle in handles:
        callback = getattr(handle, "_callback", None)
        if getattr(callback, "__func__", None) is not Pilot._send_answer:
            return True
    return False


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None
