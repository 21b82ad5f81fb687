"""One UAV over MAVSDK: telemetry in, commands out, frames converted at this boundary only.

Why MAVSDK's synchronous plugin calls for setpoints and subscriptions: the asyncio wrappers hop
through a thread pool for every call, which costs more than the control step itself at sped-up
simulation rates. Subscriptions arrive on MAVSDK's own thread and are handed to the event loop
with ``call_soon_threadsafe``; the link never blocks the loop.

MAVSDK traps handled here (see docs/architecture.md): ``Action.arm_force()`` force-disarms, so it
is never used; MAVSDK repeats the last setpoint forever, so the pilot's watchdog owns staleness.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import ctypes
import errno
import json
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator

from mavsdk import ComponentType, Configuration
from mavsdk.asyncio import Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.offboard import Attitude

from ...errors import FleetError
from ...mission import Mission
from . import frames, mavsdk_private
from .odometry_gate import ACCEPTED, REORDERED, OdometryGate
from .signing import SigningBridge, connect_signed, parse_udpin
from .vehicle_state import Odometry, VehicleStatus

EXTRUDER_ACTUATOR_INDEX = 1  # MAV_CMD_DO_SET_ACTUATOR param1: the extruder (see docs/sitl.md)
# ACTUATOR_OUTPUT_STATUS slots the emulator fills (docs/sitl.md)
EXTRUDER_ON_SLOT, MATERIAL_LEFT_SLOT, MATERIAL_FRACTION_SLOT = 0, 1, 2
BODY_NED_FRAME = 8  # velocity already in NED world axes (MAVSDK's Odometry.MavFrame.BODY_NED)

OdometryCallback = Callable[[Odometry, bool], None]  # (sample, newest accepted of its batch)
# strict lockstep answers (sitl_emulator/lockstep.py): a DEBUG_VECT of this name, y = the kind
LOCKSTEP_NAME = "LOCKSTEP"
LOCKSTEP_TICK, LOCKSTEP_SETPOINT, LOCKSTEP_HELLO, LOCKSTEP_BYE = 0, 1, 2, 3
RejectedCallback = Callable[[str, str, int], None]  # (reason, detail, rejections so far)
REJECTED = "rejected"  # hand-on verdict of an implausible sample (strict lockstep only)


def refuse_if_listened(name: str, address: str) -> None:
    """One ground station per fleet: a ``udpin`` port someone already listens on is refused.

    MAVSDK (and the signing bridge) bind with SO_REUSEADDR, so a second ground station on the
    same port would bind too and take the telemetry, and the first would lose its links in the
    middle of a print. A bind *without* that option fails while any other socket holds the
    port, which is exactly the test wanted.
    """
    if not address.startswith("udpin://"):
        return
    host, port = parse_udpin(address)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host, port))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise FleetError(
                f"{name}: {address} is already in use: another ground station (or a running "
                "print) listens for this vehicle. One ground station per fleet: stop the other "
                "one first") from None
        raise FleetError(f"{name}: cannot listen on {address}: {exc.strerror or exc}") from None
    finally:
        probe.close()


class VehicleLink:
    """A connection to one vehicle; create, ``await connect()``, use, ``await close()``.

    With ``signing_key`` (32 bytes) the link speaks signed MAVLink 2 through a
    :class:`~groundstation.fleet.link.signing.SigningBridge`: unsigned or wrongly signed
    telemetry is dropped before MAVSDK sees it, and every command and setpoint is signed.
    """

    def __init__(self, name: str, address: str, signing_key: bytes | None = None,
                 speed: float = 1.0, system_id: int | None = None,
                 lockstep: bool = False) -> None:
        self.name = name
        # strict lockstep with the bundled emulator: every control step is answered with the
        # odometry time stamp it was computed from (docs/sitl.md); never for real vehicles
        self.lockstep = lockstep
        self.commands_in_flight = 0  # MAVSDK calls awaiting the vehicle's answer
        self.on_idle: Callable[[], None] | None = None  # called when that falls to zero
        self.sample_rx_wall = 0.0  # wall clock the sample being handed on arrived
        # strict lockstep: while the pilot's answer to a sample is pending, newer samples wait
        # here (``latest`` included), so everything on this side sees the sample being answered
        self.holding = False
        self._held: collections.deque = collections.deque()
        self.address = address
        self.system_id = system_id  # the autopilot to connect to; None: the first one heard
        self.ignored_ids: set[int] = set()  # other autopilots heard on this address
        self._signing_key = signing_key
        self.bridge: SigningBridge | None = None
        self.status = VehicleStatus()
        self.latest: Odometry | None = None  # the newest *accepted* sample (see odometry_gate)
        self.gate = OdometryGate(speed)
        self.on_odometry: OdometryCallback | None = None
        self.on_odometry_rejected: RejectedCallback | None = None
        # strict lockstep: an implausible sample, in its turn, so the pilot can release the
        # emulator's clock for it without ever controlling on it (Pilot._on_rejected)
        self.on_rejected_sample: Callable[[Odometry], None] | None = None
        self.on_status_text: Callable[[str, str], None] | None = None
        self.setpoints_sent = 0
        self.last_rx_wall = 0.0  # wall clock of the last odometry sample MAVSDK handed us
        self.last_accepted_rx_wall = 0.0  # wall clock at which the newest accepted one came
        self._mavsdk: Mavsdk | None = None
        self._system = None
        self._plugins: dict[str, object] = {}
        self._subscriptions: list[tuple[object, str, object]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._hover_thrust = 0.5
        self._closed = False
        self.odometry_errors = 0
        self.setpoints_resent = 0
        self._last_attitude: Attitude | None = None

    @classmethod
    def for_mission(cls, mission: Mission, index: int, address: str) -> VehicleLink:
        """The link to UAV ``index`` of ``mission``, signed when the mission has a key."""
        speed = mission.sitl.speed if mission.sitl.enabled else 1.0
        uav = mission.fleet.uavs[index]
        return cls(uav.name, address, signing_key=mission.security.signing_key(), speed=speed,
                   system_id=uav.system_id or index + 1,
                   lockstep=mission.sitl.enabled and mission.sitl.lockstep)

    def __repr__(self) -> str:
        return (f"VehicleLink({self.name!r}, {self.address!r}, "
                f"signing={'on' if self.signing else 'off'})")

    @property
    def signing(self) -> bool:
        """True when this link signs and checks MAVLink 2 signatures."""
        return self._signing_key is not None

    # -- connection ------------------------------------------------------------------------------
    async def connect(self, timeout: float = 20.0) -> None:
        """Open the MAVLink connection and wait for the autopilot's heartbeat."""
        self._loop = asyncio.get_running_loop()
        mavsdk_private.check_version()  # the internals this link relies on (see that module)
        refuse_if_listened(self.name, self.address)
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self._mavsdk = Mavsdk(config)
        try:
            if self._signing_key is not None:
                self.bridge = connect_signed(self._mavsdk, self.address, self._signing_key)
            else:
                await self._mavsdk.add_any_connection(self.address)
        except FleetError as exc:
            self._release()
            raise FleetError(f"{self.name}: {exc.message}") from None
        except Exception as exc:  # noqa: BLE001 - MAVSDK raises its own connection errors
            self._release()
            raise FleetError(f"{self.name}: cannot open {self.address}: {exc}") from None
        system = await self._autopilot(timeout)
        if system is None:
            hint = self._silence_hint()
            self._release()
            raise FleetError(f"{self.name}: no autopilot heard on {self.address} within "
                             f"{timeout:.0f} s ({hint})")
        self._system = system
        from mavsdk.plugins.telemetry import Telemetry

        # one plugin instance per capability: MAVSDK keeps state (e.g. the last offboard
        # setpoint) per instance, so the sync calls go through the async wrapper's own plugin
        action, offboard = ActionAsync(system), OffboardAsync(system)
        self._plugins = {
            "telemetry": Telemetry(mavsdk_private.sync_system(system)), "action_async": action,
            "offboard_async": offboard, "offboard": mavsdk_private.sync_offboard(offboard),
            "param_async": ParamAsync(system),
        }
        if self.lockstep:
            self._plugins["direct"] = MavlinkDirect(system._system)
        self._subscribe()
        self.status.connected = True

    async def _autopilot(self, timeout: float) -> object | None:
        """The autopilot with the expected system id (any, without one); heartbeats of other
        ids on this address are noted and ignored, never connected to."""
        if self.system_id is None:
            return await self._mavsdk.first_autopilot(timeout_s=timeout)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for system in await self._mavsdk.get_systems():
                try:
                    if not system._system.has_autopilot():
                        continue
                    sid = system._system.get_system_id()
                except Exception:  # noqa: BLE001 - a system MAVSDK is still setting up
                    continue
                if sid == self.system_id:
                    return system
                self.ignored_ids.add(sid)
            await asyncio.sleep(0.05)
        return None

    def _silence_hint(self) -> str:
        """Why nothing was heard, as far as the link can tell (never shows the key)."""
        if self.ignored_ids:
            ids = ", ".join(str(i) for i in sorted(self.ignored_ids)[:8])
            more = "..." if len(self.ignored_ids) > 8 else ""
            return (f"heard only autopilots with other system ids ({ids}{more}), expected "
                    f"{self.system_id}: set [[fleet.uavs]] system_id, or check the address")
        bridge = self.bridge
        if bridge is None:
            return "is the vehicle or the emulator running?"
        c = bridge.counters
        if c.unsigned or c.bad_signature:
            return (f"signing may mismatch: {c.unsigned} unsigned and {c.bad_signature} wrongly "
                    "signed frames were rejected; does the vehicle have the mission's key?")
        return "signing is on; is the vehicle or the emulator running, with the mission's key?"

    async def close(self) -> None:
        """Unsubscribe and release MAVSDK; safe to call more than once."""
        if self.lockstep and not self._closed:
            with contextlib.suppress(Exception):  # the emulator runs on without us
                self.send_lockstep(LOCKSTEP_BYE, 0.0, 0.0)
        self._closed = True
        self.on_odometry = None
        self.on_rejected_sample = None
        self.on_status_text = None
        for plugin, name, handle in self._subscriptions:
            with contextlib.suppress(Exception):
                getattr(plugin, f"unsubscribe_{name}")(handle)
        self._subscriptions.clear()
        self._plugins.clear()
        self._release()
        self.status.connected = False

    def _release(self) -> None:
        """The signing bridge first (its reader thread feeds MAVSDK), then MAVSDK itself."""
        if self.bridge is not None:
            self.bridge.close()
        if self._mavsdk is not None:
            with contextlib.suppress(Exception):
                self._mavsdk.destroy()
            self._mavsdk = None

    # -- telemetry -------------------------------------------------------------------------------
    def _subscribe(self) -> None:
        tel = self._plugins["telemetry"]
        self._subscribe_odometry_fast(tel)
        subs = {
            "battery": self._on_battery,
            "flight_mode": self._on_flight_mode,
            "armed": self._on_armed,
            "in_air": self._on_in_air,
            "landed_state": self._on_landed_state,
            "status_text": self._on_status_text,
            "actuator_output_status": self._on_actuators,
        }
        for name, fn in subs.items():
            handle = getattr(tel, f"subscribe_{name}")(self._threadsafe(fn))
            self._subscriptions.append((tel, name, handle))

    def _threadsafe(self, fn: Callable) -> Callable:
        loop = self._loop

        def deliver(data: object) -> None:
            if not self._closed:  # a sample queued just before close() is dropped
                fn(data)

        def callback(data: object, _user: object) -> None:
            with contextlib.suppress(RuntimeError):  # loop closed during shutdown
                loop.call_soon_threadsafe(deliver, data)

        return callback

    def _subscribe_odometry_fast(self, tel: object) -> None:
        """Odometry arrives at up to 100 Hz times the simulation speed per vehicle. MAVSDK's
        Python wrapper builds a dozen objects per sample (covariance lists included) on its
        callback thread, which then falls behind and drops samples; here the C struct is read
        directly, the sample queued, and the event loop woken once per batch."""
        from mavsdk.plugins.telemetry import telemetry as tm

        queue: collections.deque = collections.deque()
        self._odometry_queue = queue
        loop = self._loop
        scheduled = threading.Event()
        lib = mavsdk_private.library(tel)
        destroy = lib.mavsdk_telemetry_odometry_destroy

        def drain() -> None:
            scheduled.clear()
            # samples arriving meanwhile wait for the next drain
            batch = [queue.popleft() for _ in range(len(queue))]
            if not self._closed:
                self._on_odometry_batch(batch)
            if queue and not scheduled.is_set():
                scheduled.set()
                loop.call_soon(drain)

        def c_callback(c, _ud: object) -> None:
            try:
                rx = self.last_rx_wall = time.monotonic()  # on MAVSDK's thread: the pulse
                pb, q, vb = c.position_body, c.q, c.velocity_body
                queue.append((c.time_usec, (pb.x_m, pb.y_m, pb.z_m), (q.w, q.x, q.y, q.z),
                              (vb.x_m_s, vb.y_m_s, vb.z_m_s), c.child_frame_id, rx))
                destroy(ctypes.byref(c))
                if not scheduled.is_set():
                    scheduled.set()
                    loop.call_soon_threadsafe(drain)
            except Exception:  # noqa: BLE001 - never raise into MAVSDK's thread
                self.odometry_errors += 1

        callback = tm.OdometryCallback(c_callback)
        handle = mavsdk_private.subscribe_raw(tel, lib.mavsdk_telemetry_subscribe_odometry,
                                              lib.mavsdk_telemetry_unsubscribe_odometry, callback)
        self._subscriptions.append((tel, "odometry", handle))

    def _on_odometry_batch(self, batch: list[tuple]) -> None:
        """Judge every sample of a batch in arrival order; hand each believable one to the
        pilot, the newest accepted one marked as the one to control on.

        A backlog (a loaded machine, network jitter) is logged sample by sample, but only its
        newest accepted sample is worth a control step. Which one that is can only be known
        once the whole batch has been judged: a late sample at the end of a batch must not
        take the control step away from the newer one before it (stamps [1.01, 1.02, 0.95]).
        """
        judged = [(self._judge(raw), raw[5]) for raw in batch]
        newest = max((i for i, ((_, v), _rx) in enumerate(judged) if v == ACCEPTED), default=-1)
        answers_rejected = self.lockstep and self.on_rejected_sample is not None
        for i, ((sample, verdict), rx) in enumerate(judged):
            if sample is None:
                continue
            if verdict in (ACCEPTED, REORDERED):
                self._hand_on(sample, i == newest, verdict, rx)
            elif answers_rejected:  # in arrival order with the others: the clock may await it
                self._hand_on(sample, False, REJECTED, rx)

    def _on_odometry(self, raw: tuple, latest: bool = True) -> None:
        """One sample on its own (a batch of one)."""
        self._on_odometry_batch([raw])

    def _judge(self, raw: tuple) -> tuple[Odometry | None, str]:
        """The sample in our frames and the gate's verdict (None: not even a sample)."""
        time_usec, pos, q_ned, vel, child_frame, rx = raw
        if not all(map(math.isfinite, q_ned)) or sum(c * c for c in q_ned) < 0.25:
            return None, "attitude"  # a sample without attitude is useless to the controller
        if not all(map(math.isfinite, pos + vel)):
            return None, "not finite"
        p, v, q, roll, pitch, yaw = frames.odometry_sample_to_enu(
            pos, q_ned, vel, vel_in_body=int(child_frame) != BODY_NED_FRAME)
        sample = Odometry(t=time_usec * 1e-6, position=p, velocity=v, q_enu_flu=q,
                          roll=roll, pitch=pitch, yaw=yaw)
        verdict, detail = self.gate.judge(sample, rx)
        if verdict == ACCEPTED:
            self.last_accepted_rx_wall = rx
            self.status.last_odometry_wall = rx
            self.status.odometry_count += 1
        elif verdict != REORDERED and self.on_odometry_rejected is not None:
            # implausible: never the state, never the clock; reported (in strict lockstep
            # also handed to on_rejected_sample, which only answers it), then forgotten
            self.on_odometry_rejected(verdict, detail, self.gate.counters.rejected)
        return sample, verdict

    @property
    def odometry_reordered(self) -> int:
        """Samples older than one already accepted (overtaken on the network)."""
        return self.gate.counters.reordered

    @property
    def odometry_rejected(self) -> int:
        """Implausible samples: a clock jump, an unreachable position or velocity."""
        return self.gate.counters.rejected

    def _hand_on(self, sample: Odometry, newest: bool, verdict: str, rx_wall: float) -> None:
        """Strict lockstep: while the pilot settles a sample (``holding``) the next ones wait,
        in order, so every sample is acted on from the same state whatever the machine load."""
        if self.holding or self._held:
            self._held.append((sample, newest, verdict, rx_wall))
            return
        self._deliver(sample, newest, verdict, rx_wall)

    def release_held(self) -> None:
        """Strict lockstep: hand on the samples that waited, until the pilot holds again."""
        while self._held and not self.holding and not self._closed:
            sample, _newest, verdict, rx_wall = self._held.popleft()
            # in lockstep every accepted sample is answered, so each one is controlled on
            self._deliver(sample, verdict == ACCEPTED, verdict, rx_wall)

    def _deliver(self, sample: Odometry, newest: bool, verdict: str, rx_wall: float) -> None:
        if verdict == REJECTED:  # never the state: only its turn in the lockstep answers
            if self.on_rejected_sample is not None:
                self.on_rejected_sample(sample)
            return
        if verdict == ACCEPTED:
            self.latest = sample  # the state is what the pilot has been handed, no further
        if self.on_odometry is not None:
            self.sample_rx_wall = rx_wall
            self.on_odometry(sample, newest)

    def _on_battery(self, b: object) -> None:
        if getattr(b, "id", 0) == 0:
            self.status.battery_fraction = float(b.remaining_percent) / 100.0
            self.status.battery_voltage = float(b.voltage_v)

    def _on_flight_mode(self, mode: object) -> None:
        self.status.flight_mode = getattr(mode, "name", str(mode))

    def _on_armed(self, armed: bool) -> None:
        self.status.armed = bool(armed)

    def _on_in_air(self, in_air: bool) -> None:
        self.status.in_air = bool(in_air)

    def _on_landed_state(self, state: object) -> None:
        self.status.landed_state = getattr(state, "name", str(state))

    def _on_status_text(self, st: object) -> None:
        severity = getattr(st.type, "name", str(st.type)).lower()
        self.status.status_texts.append((severity, st.text))
        del self.status.status_texts[:-200]
        if self.on_status_text is not None:
            self.on_status_text(severity, st.text)

    def _on_actuators(self, aos: object) -> None:
        """ACTUATOR_OUTPUT_STATUS slots: extruder on, material left (m^3), its fraction."""
        values = list(getattr(aos, "actuator", []))
        if len(values) > MATERIAL_FRACTION_SLOT:
            self.status.extruder_on = bool(values[EXTRUDER_ON_SLOT] > 0.5)
            self.status.material_m3 = float(values[MATERIAL_LEFT_SLOT])
            self.status.material_fraction = float(values[MATERIAL_FRACTION_SLOT])

    # -- commands --------------------------------------------------------------------------------
    @property
    def hover_thrust(self) -> float:
        """The normalised throttle that hovers the vehicle (MPC_THR_HOVER as read)."""
        return self._hover_thrust

    async def read_hover_thrust(self) -> float:
        """PX4's MPC_THR_HOVER: the normalised throttle that hovers the nominal vehicle."""
        try:
            value = await self._plugins["param_async"].get_param_float("MPC_THR_HOVER")
        except Exception as exc:  # noqa: BLE001
            hint = "" if self.signing else (" (a vehicle that signs MAVLink ignores unsigned "
                                            "requests: give the mission its key, [security])")
            raise FleetError(f"{self.name}: cannot read MPC_THR_HOVER: {exc}{hint}") from None
        if not 0.05 < value < 0.95:
            raise FleetError(f"{self.name}: implausible MPC_THR_HOVER {value}")
        self._hover_thrust = float(value)
        return self._hover_thrust

    def send_attitude(self, thrust: float, roll: float, pitch: float, yaw: float,
                      gravity: float) -> None:
        """Send one NMPC output: T (m/s^2) and the paper's roll/pitch (rad), ENU heading yaw."""
        r, p, y = frames.attitude_setpoint_ned(roll, pitch, yaw)
        t = frames.thrust_to_normalised(thrust, gravity, self._hover_thrust)
        self._last_attitude = Attitude(math.degrees(r), math.degrees(p), math.degrees(y), t)
        self._plugins["offboard"].set_attitude(self._last_attitude)
        self.setpoints_sent += 1

    def send_lockstep(self, kind: int, stamp: float, next_in: float) -> None:
        """Strict lockstep: answer the odometry sample of vehicle time ``stamp`` (s); the next
        sample answered is the first at or after ``stamp + next_in``. Sent right after the
        setpoint it names (``LOCKSTEP_SETPOINT``), over the same MAVLink link, so the emulator
        pairs the two; see sitl_emulator/lockstep.py for the fields."""
        direct = self._plugins.get("direct")
        if direct is None:
            return
        fields = {"name": LOCKSTEP_NAME, "time_usec": max(0, int(round(stamp * 1e6))),
                  "x": float(next_in), "y": float(kind), "z": 0.0}
        direct.send_message(MavlinkMessage("DEBUG_VECT", 0, 0, 0, 0, json.dumps(fields)))

    @contextlib.contextmanager
    def _in_flight(self) -> Iterator[None]:
        """Count a command awaiting the vehicle (strict lockstep answers wait for none)."""
        self.commands_in_flight += 1
        try:
            yield
        finally:
            self.commands_in_flight -= 1
            if self.commands_in_flight == 0 and self.on_idle is not None:
                callback, self.on_idle = self.on_idle, None
                callback()

    def resend_attitude(self) -> None:
        """Send the last setpoint again (keep-alive across a short odometry gap)."""
        if self._last_attitude is not None:
            self._plugins["offboard"].set_attitude(self._last_attitude)
            self.setpoints_resent += 1

    async def _action(self, what: str, *args: object) -> None:
        plugin = self._plugins.get("action_async")
        if plugin is None:
            raise FleetError(f"{self.name}: not connected")
        try:
            with self._in_flight():
                await getattr(plugin, what)(*args)
        except Exception as exc:  # noqa: BLE001 - MAVSDK's ActionError carries the reason
            raise FleetError(f"{self.name}: {what} refused: {exc}") from None

    async def arm(self) -> None:
        await self._action("arm")

    async def disarm(self) -> None:
        await self._action("disarm")

    async def land(self) -> None:
        await self._action("land")

    async def takeoff(self) -> None:
        """PX4 Takeoff mode to its MIS_TAKEOFF_ALT (used by tests and manual checks)."""
        await self._action("takeoff")

    async def hold(self) -> None:
        await self._action("hold")

    async def return_to_launch(self) -> None:
        """The vehicle's own Return mode: climb, fly to its home position and land."""
        await self._action("return_to_launch")

    async def set_extruder(self, on: bool) -> None:
        """Switch the extruder through MAV_CMD_DO_SET_ACTUATOR (acknowledged by the vehicle)."""
        await self._action("set_actuator", EXTRUDER_ACTUATOR_INDEX, 1.0 if on else 0.0)

    async def start_offboard(self) -> None:
        try:
            with self._in_flight():
                await self._plugins["offboard_async"].start()
        except Exception as exc:  # noqa: BLE001
            raise FleetError(f"{self.name}: offboard refused: {exc}") from None

    async def stop_offboard(self) -> None:
        with contextlib.suppress(Exception), self._in_flight():
            await self._plugins["offboard_async"].stop()
