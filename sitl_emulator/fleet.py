"""N vehicles in one process on one shared simulation clock, paced at ``speed`` x real time.

One loop (a thread for in-process use, the main thread for the CLI) steps every vehicle at the
physics rate, sends what is due and reads the sockets between steps. The simulation clock
advances in fixed steps and never runs ahead of ``speed`` x the wall clock; when the machine
cannot keep up it runs as fast as it can and re-anchors, so it never bursts to catch up.

Two ways to keep time with the ground station (docs/sitl.md):

* strict lockstep (``lockstep = true``, what ``groundstation run`` uses for emulated runs):
  like PX4's lockstep SITL, where the simulator waits for the autopilot at every step, the
  clock waits for the ground station at every control step (sitl_emulator/lockstep.py). The
  clock also stands still at the start until every vehicle's ground station has said hello.
  The flight is then the same whatever the machine's load; only the speed reached changes. A
  ground station silent for ``lockstep_timeout`` of wall time is reported (STATUSTEXT) and the
  vehicle runs on: its offboard-loss failsafe acts as on a real vehicle.
* paced by the wall clock: while a vehicle flies in offboard, the clock runs at most
  ``lockstep_lead`` past that vehicle's last setpoint (0: real time, as a real vehicle). A
  controller that really stopped is released after ``lockstep_max_wait`` of wall time.
"""

from __future__ import annotations

import contextlib
import math
import select
import threading
import time
from collections.abc import Callable, Iterator

from .autopilot import Severity
from .config import FleetConfig
from .endpoint import VehicleEndpoint
from .errors import SitlConfigError
from .modes import FlightMode
from .vehicle import EmulatedVehicle, TrueState

POLL_EVERY = 8  # physics steps between socket polls when running flat out
MAX_LAG = 0.25  # s of wall time behind schedule before re-anchoring the clock


class EmulatedFleet:
    """The in-process API: ``EmulatedFleet(config).start()`` ... ``.stop()``.

    ``network=False`` runs the same simulation without sockets (for unit tests and
    benchmarks of the plant); ``clock`` replaces ``time.monotonic`` in pacing tests.
    """

    def __init__(self, config: FleetConfig, *, network: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        config.check()
        if not config.speed > 0:
            raise SitlConfigError(["speed: must be > 0"])
        self.config = config
        self.dt = 1.0 / config.physics_rate
        self.speed = config.speed
        self.clock = clock
        self.time = 0.0
        self.steps = 0
        self.vehicles = [EmulatedVehicle(config, i) for i in range(len(config.vehicles))]
        self.endpoints: list[VehicleEndpoint] = []
        self.network = network
        self.lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wall0 = 0.0
        self._sim0 = 0.0
        self.reanchors = 0
        self.lockstep_waits = 0  # times the clock waited for a late setpoint
        self.lockstep_wait_wall = 0.0  # s of wall time spent waiting
        self.lockstep_releases = 0  # waits that gave up (the controller had stopped)
        self._released: dict[int, float] = {}  # vehicle -> setpoint time given up on
        self._waiting_since: float | None = None
        self.verbose = False  # the CLI prints lockstep give-ups
        self.strict = bool(config.lockstep)
        self._started = not self.strict  # strict: the clock starts once everyone said hello
        self._blocked_wall: dict[int, float] = {}  # strict: vehicle -> wall time it began
        self._heartbeat_wall = 0.0
        self.error: BaseException | None = None

    # --- life cycle ------------------------------------------------------------------------------
    def open(self) -> None:
        """Open one UDP socket per vehicle (raises SitlNetworkError)."""
        if self.network and not self.endpoints:
            try:
                for i, v in enumerate(self.vehicles):
                    self.endpoints.append(VehicleEndpoint(
                        v, self.config.host, self.config.base_port + i, self.speed,
                        faults=self.config.faults, signing_key=self.config.signing_secret,
                        seed=self.config.seed,
                        lockstep_latency=(self.config.lockstep_latency if self.strict
                                          else None)))
            except Exception:
                self.close()
                raise

    def start(self) -> EmulatedFleet:
        """Open the sockets and run the simulation in a background thread."""
        self.open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run_guarded, name="sitl-emulator",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop, join the thread and close the sockets (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._thread = None
        self.close()

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()
        self.endpoints = []

    def request_stop(self) -> None:
        """Ask the loop to end (safe from signal handlers and other threads)."""
        self._stop.set()

    def __enter__(self) -> EmulatedFleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run_guarded(self) -> None:
        try:
            self.run()
        except BaseException as exc:  # noqa: BLE001 - kept for the owner to inspect
            self.error = exc
            raise

    # --- the loop ----------------------------------------------------------------------------
    def run(self, duration: float | None = None) -> None:
        """Run until stopped (or for ``duration`` simulation seconds), paced by the wall clock."""
        self.open()
        end = math.inf if duration is None else self.time + duration
        self._wall0, self._sim0 = self.clock(), self.time
        socks = [ep.sock for ep in self.endpoints]
        by_sock = {ep.sock: ep for ep in self.endpoints}
        free_running = math.isinf(self.speed)
        while not self._stop.is_set() and self.time < end - 1e-12:
            target = math.inf if free_running else (
                self._sim0 + (self.clock() - self._wall0) * self.speed)
            if self.time + self.dt > target + 1e-12:
                wait = (self.time + self.dt - target) / self.speed
                self._wait(socks, by_sock, min(wait, 0.05))
                continue
            if self._lockstep_holds():
                self._wait(socks, by_sock, 0.001)
                continue
            with self.lock, self._batched():
                n = 0
                while (self.time + self.dt <= target + 1e-12 and n < POLL_EVERY
                       and self.time < end - 1e-12):
                    if self.strict and n and any(ep.lockstep_blocks(self.time + self.dt)
                                                 for ep in self.endpoints):
                        break  # the next loop turn waits for the answer
                    self._step()
                    n += 1
            if socks:
                self._wait(socks, by_sock, 0.0)
            if not free_running and target - self.time > MAX_LAG * self.speed:
                # too slow for this speed: carry on from here instead of bursting to catch up
                self._wall0, self._sim0 = self.clock(), self.time
                self.reanchors += 1

    def _lockstep_holds(self) -> bool:
        """True while the next step would run past a late offboard setpoint (see module doc)."""
        if self.strict:
            return self._strict_holds()
        lead = self.config.lockstep_lead
        if lead <= 0 or math.isinf(self.speed):
            return False
        late = None
        for i, v in enumerate(self.vehicles):
            ap = v.autopilot
            sp = ap.offboard
            if (sp is None or not ap.armed or ap.mode is not FlightMode.OFFBOARD
                    or self._released.get(i) == sp.time):
                continue
            if self.time + self.dt > sp.time + lead:
                late = i if late is None else late
        now = self.clock()
        if late is None:
            if self._waiting_since is not None:  # resume at the set speed, no catch-up burst
                self.lockstep_wait_wall += now - self._waiting_since
                self._waiting_since = None
                self._wall0, self._sim0 = now, self.time
            return False
        if self._waiting_since is None:
            self._waiting_since = now
            self.lockstep_waits += 1
        elif now - self._waiting_since > self.config.lockstep_max_wait:
            self._released[late] = self.vehicles[late].autopilot.offboard.time
            self.lockstep_releases += 1
            if self.verbose:
                print(f"lockstep: no setpoint for vehicle {late} within "
                      f"{self.config.lockstep_max_wait:g} s of wall time at simulation time "
                      f"{self.time:.2f} s; running on without it", flush=True)
            return self._lockstep_holds()
        return True

    def _strict_holds(self) -> bool:
        """Strict lockstep: True while a vehicle's ground station has not answered the sample
        the next step would pass (or, at the start, has not said hello yet)."""
        gates = [ep.gate for ep in self.endpoints]
        if not gates:
            return False
        now = self.clock()
        if not self._started:
            if self._waiting_since is None:
                self._waiting_since = now
                self._freeze_links(True)
            if all(g.engaged for g in gates):
                self._started = True
            elif now - self._waiting_since > self.config.lockstep_start_timeout:
                self._started = True
                self._say_all(f"{self.config.lockstep_start_timeout:g} s without every ground "
                              "station's hello: clock started")
            else:
                self._wall_heartbeats(now)
                return True
            self._waiting_since = None
            self._freeze_links(False)
            self._wall0, self._sim0 = now, self.time
            return False
        t_next = self.time + self.dt
        blocked = False
        for i, g in enumerate(gates):
            if not self.endpoints[i].lockstep_blocks(t_next):
                self._blocked_wall.pop(i, None)
                continue
            since = self._blocked_wall.setdefault(i, now)
            if now - since > self.config.lockstep_timeout:
                g.release()
                self._blocked_wall.pop(i, None)
                self.lockstep_releases += 1
                text = (f"Lockstep: no answer for {self.config.lockstep_timeout:g} s of wall "
                        "time, running on")
                self.vehicles[i].autopilot.say(Severity.CRITICAL, text)
                if self.verbose:
                    print(f"lockstep: vehicle {i}: {text} at simulation time "
                          f"{self.time:.2f} s", flush=True)
                continue
            blocked = True
        if blocked:
            if self._waiting_since is None:
                self._waiting_since = now
                self.lockstep_waits += 1
            self._wall_heartbeats(now)
            return True
        if self._waiting_since is not None:
            # the short waits of strict lockstep (a millisecond or two per control step) are
            # caught up: the clock keeps its schedule, so the run keeps the set speed on
            # average instead of losing every wait for good. The flight does not depend on
            # the pace here; a long wait re-anchors the schedule (MAX_LAG in run())
            self.lockstep_wait_wall += now - self._waiting_since
            self._waiting_since = None
        return False

    def _say_all(self, text: str) -> None:
        for v in self.vehicles:
            v.autopilot.say(Severity.WARNING, f"Lockstep: {text}")
        if self.verbose:
            print(f"lockstep: {text}", flush=True)

    def _wall_heartbeats(self, now: float) -> None:
        """While the clock stands still, a heartbeat per wall second keeps clients aware."""
        if now - self._heartbeat_wall >= 1.0:
            self._heartbeat_wall = now
            with self.lock:
                self._freeze_links(True)  # sent by the wall clock: not delayed in sim time
                for ep in self.endpoints:
                    ep.vehicle.autopilot.heartbeat_due = True
                    ep.tick_heartbeat_now()
                self._freeze_links(not self._started)  # frozen only before the start

    def _freeze_links(self, frozen: bool) -> None:
        """Before the start the clock stands still: the links then delay nothing."""
        for ep in self.endpoints:
            ep.link.clock_frozen = frozen

    def _wait(self, socks: list, by_sock: dict, timeout: float) -> None:
        if not socks:
            if timeout > 0:
                time.sleep(timeout)
            return
        try:
            ready, _, _ = select.select(socks, [], [], timeout)
        except (OSError, ValueError):  # a socket closed under us by stop()
            return
        if ready:
            with self.lock:
                for s in ready:
                    by_sock[s].begin_batch()
                    by_sock[s].poll()
                for s in ready:
                    by_sock[s].tick_heartbeat_now()
                    by_sock[s].end_batch()

    def _step(self) -> None:
        self.time = (self.steps + 1) * self.dt
        self.steps += 1
        now = self.time
        dt = self.dt
        for ep in self.endpoints:
            ep.apply_lockstep(now)
        for v in self.vehicles:
            v.step(now, dt)
        for ep in self.endpoints:
            ep.tick(now)

    @contextlib.contextmanager
    def _batched(self) -> Iterator[None]:
        """What the vehicles send in a burst of steps leaves in one datagram per vehicle (see
        VehicleEndpoint.begin_batch): a burst lasts well under a millisecond of wall time, and
        the ground station reads the messages' own time stamps."""
        for ep in self.endpoints:
            ep.begin_batch()
        try:
            yield
        finally:
            for ep in self.endpoints:
                ep.end_batch()

    def step(self, count: int = 1) -> None:
        """Advance ``count`` physics steps at once, ignoring the wall clock (tests)."""
        with self.lock, self._batched():
            for _ in range(count):
                self._step()

    # --- access for tests and the ground station ---------------------------------------------
    def truth(self, index: int) -> TrueState:
        with self.lock:
            return self.vehicles[index].truth()

    @contextlib.contextmanager
    def paused(self) -> Iterator[list[EmulatedVehicle]]:
        """Hold the simulation still while the caller changes a vehicle (battery, pose...)."""
        with self.lock:
            yield self.vehicles

    def wait_until(self, sim_time: float, timeout: float = 30.0) -> bool:
        """Block until the simulation clock reaches ``sim_time`` (False on wall timeout)."""
        deadline = time.monotonic() + timeout
        while self.time < sim_time:
            if time.monotonic() > deadline or not self.running:
                return False
            time.sleep(0.005)
        return True

    # --- fault injection at run time (the config schedules the same faults in advance) ------
    def drop_link(self, index: int, duration: float) -> None:
        """Cut vehicle ``index``'s link both ways for ``duration`` simulation seconds, now."""
        with self.lock:
            if self.endpoints:
                self.endpoints[index].link.drop(self.time, duration)

    def reboot(self, index: int, duration: float | None = None) -> None:
        """Reboot vehicle ``index``'s autopilot now (motors off; see docs/sitl.md)."""
        with self.lock:
            self.vehicles[index].reboot(duration)

    def ports(self) -> list[int]:
        return [self.config.base_port + i for i in range(len(self.vehicles))]
