"""The MAVLink side of one vehicle: a UDP socket, the parser, command handling, streams.

The vehicle sends to ``host:port`` (where the ground station listens with
``udpin://host:port``) and receives on the socket it sends from, as PX4 SITL does. Anything
that arrives is parsed defensively: random bytes, truncated frames and unknown messages are
dropped without disturbing the vehicle; commands and setpoints for other system ids are ignored.
"""

from __future__ import annotations

import contextlib
import math
import random
import socket
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from . import frames, telemetry
from .autopilot import Result, Severity
from .config import FaultConfig
from .errors import SitlNetworkError
from .link import DEBUG_VECT_ID, FROM_VEHICLE, TO_VEHICLE, LinkModel, message_id
from .lockstep import BYE, NAME, LockstepGate
from .modes import FlightMode, mode_from_px4, px4_mode_name
from .params import Parameters
from .signing import SignatureCheck, Verdict, advance_outgoing, enable_outgoing
from .vehicle import EmulatedVehicle

FORCE_MAGIC = 21196  # param2 of ARM_DISARM that forces it (PX4)
FORCE_ARM_MAGIC = 2989
ATTITUDE_IGNORE = 128  # SET_ATTITUDE_TARGET type_mask bits
THRUST_IGNORE = 64
RATES_IGNORE = 7
MAX_DATAGRAMS_PER_POLL = 256
MAX_DATAGRAM = 1400  # bytes of MAVLink per datagram in a batch (under the usual 1500 MTU)
FTP_NAK, FTP_ERROR_UNKNOWN_COMMAND = 129, 7
REBOOT_AUTOPILOT = 1  # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN param1
ODOMETRY_ID = 331  # MAVLink message id, to spot a delayed ODOMETRY datagram leaving the link

M = mavlink  # shorthand


class VehicleEndpoint:
    """Owns one vehicle's socket and speaks MAVLink 2 as system ``sysid``, component 1."""

    def __init__(self, vehicle: EmulatedVehicle, host: str, port: int, speed: float,
                 faults: FaultConfig | None = None, signing_key: bytes | None = None,
                 seed: int = 0, lockstep_latency: float | None = None) -> None:
        self.vehicle = vehicle
        self.sysid = vehicle.sysid
        self.remote = (host, port)
        try:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind((host, 0))
            self.sock.setblocking(False)
            with contextlib.suppress(OSError):  # room for bursts (parameter lists, floods)
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        except OSError as exc:
            raise SitlNetworkError(f"vehicle {self.sysid}: cannot open a UDP socket on {host}: "
                                   f"{exc.strerror or exc}") from None
        self.encoder = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.sent = 0  # messages sent
        self.datagrams_sent = 0  # datagrams they left in (several per datagram in a batch)
        self._batching = False
        self._outgoing = bytearray()
        self._from_delay_queue = False
        self.received = 0  # messages handled
        self.rejected = 0  # frames or messages dropped as malformed
        self.datagrams = 0  # datagrams read from the socket
        vc = vehicle.config
        self.link = LinkModel(faults or FaultConfig(),
                              random.Random(seed * 1000003 + vehicle.index * 7919 + 3))
        self.link.drop(vc.link_drop_at, vc.link_drop_duration)
        # signing: the key lives in the encoder and the check only, never in a message
        self.signature_check = SignatureCheck(signing_key) if signing_key else None
        if signing_key:
            enable_outgoing(self.encoder, signing_key)
        self.signing_rejections = 0
        # strict lockstep (docs/sitl.md): None when the clock is paced by the wall clock
        self.gate = None if lockstep_latency is None else LockstepGate(lockstep_latency)
        self._raw_setpoint: tuple | None = None  # last SET_ATTITUDE_TARGET, not yet answered
        self._signing_reported = False
        self._reboots_seen = vehicle.reboots
        self._reboot_requested = False
        # heartbeats at least once per wall-clock second even when the simulation runs slow
        self.intervals: dict[int, float] = {
            msg_id: 1.0 / rate for msg_id, rate in telemetry.DEFAULT_RATES.items()}
        if speed < 1.0:
            self.intervals[M.MAVLINK_MSG_ID_HEARTBEAT] = speed
        self.default_intervals = dict(self.intervals)
        self._reset_streams()

    def _reset_streams(self) -> None:
        self.intervals = dict(self.default_intervals)
        self.next_send = {msg_id: 0.0 for msg_id in self.intervals}
        self.next_any = 0.0
        self.odometry_enabled = True

    # --- sending -----------------------------------------------------------------------------
    def send(self, msg: Any) -> None:
        if self.vehicle.rebooting:
            return
        if self.signature_check is not None:
            advance_outgoing(self.encoder)
        buf = msg.pack(self.encoder)
        self.encoder.seq = (self.encoder.seq + 1) % 256
        if self.link.admit(FROM_VEHICLE, buf, self.vehicle.time):
            self._transmit(buf)

    def begin_batch(self) -> None:
        """Collect what is sent until :meth:`end_batch` into as few datagrams as fit.

        Why: one ``sendto`` per message was about 40 % of the emulator's busy time (a syscall
        and a wake-up of the receiver each). PX4's MAVLink module does the same on UDP: the
        messages of one loop iteration leave in one datagram; MAVLink parsers read a datagram
        as a byte stream, so the ground station sees the same messages at the same time."""
        self._batching = True

    def end_batch(self) -> None:
        """Send what was collected (see :meth:`begin_batch`)."""
        self._batching = False
        if self._outgoing:
            self._flush()

    def _flush(self) -> None:
        data, self._outgoing = bytes(self._outgoing), bytearray()
        try:
            self.sock.sendto(data, self.remote)
            self.datagrams_sent += 1
        except OSError:  # nobody listening yet, or the buffer is full: drop, as radios do
            pass

    def _transmit(self, buf: bytes) -> None:
        if self._batching:
            if len(self._outgoing) + len(buf) > MAX_DATAGRAM and self._outgoing:
                self._flush()
            self._outgoing += buf
            self.sent += 1
        else:
            try:
                self.sock.sendto(buf, self.remote)
                self.sent += 1
                self.datagrams_sent += 1
            except OSError:  # nobody listening yet, or the buffer is full: drop, as radios do
                return
        if self.gate is not None and len(buf) >= 18 and message_id(buf) == ODOMETRY_ID:
            # the sample's capture time is ODOMETRY's first field (time_usec)
            capture_us = int.from_bytes(buf[10:18], "little")
            self.gate.on_sample_sent(capture_us * 1e-6, self.vehicle.time)
            if self._outgoing and self.gate.awaited_us == capture_us:
                self._flush()  # the clock waits for its answer: the ground station needs it now

    def lockstep_blocks(self, t_next: float) -> bool:
        """Strict lockstep: stepping to ``t_next`` must wait for the ground station's answer.
        Not while something it waits on is delayed on the link (see LinkModel.sync_in_flight):
        the vehicle then flies on its last setpoint, as it would behind a slow network."""
        return self.gate is not None and self.gate.blocks(t_next) \
            and not self.link.sync_in_flight()

    def apply_lockstep(self, now: float) -> None:
        """Strict lockstep: the answered setpoints whose time has come reach the autopilot."""
        if self.gate is not None and self.gate.pending:
            for attitude, rates, thrust in self.gate.due(now):
                self.vehicle.autopilot.offboard_setpoint(attitude, rates, thrust)

    def tick(self, now: float) -> None:
        """Deliver what the link held back, then send whatever is due at ``now``."""
        v = self.vehicle
        link = self.link
        if link.delays:
            for buf in link.due(FROM_VEHICLE, now):
                self._transmit(buf)
            self._from_delay_queue = True  # a setpoint late on the network acts on arrival
            try:
                for data in link.due(TO_VEHICLE, now):
                    self.feed(data)
            finally:
                self._from_delay_queue = False
        if v.reboots != self._reboots_seen:
            self._on_reboot()
        if v.rebooting:
            v.mocap.due(now)  # the samples of the silent period are never sent
            return
        ap = v.autopilot
        while ap.outbox:
            severity, text = ap.outbox.popleft()
            self.send(M.MAVLink_statustext_message(int(severity), text.encode()[:50]))
        if ap.heartbeat_due:
            ap.heartbeat_due = False
            self.send(telemetry.heartbeat(v))
            self.next_send[M.MAVLINK_MSG_ID_HEARTBEAT] = now + self.intervals[
                M.MAVLINK_MSG_ID_HEARTBEAT]
        for sample in v.mocap.due(now):
            if self.odometry_enabled:
                self.send(telemetry.odometry(sample))
        if now < self.next_any:
            return
        upcoming = math.inf
        for msg_id, due in self.next_send.items():
            if due <= now:
                self.send(telemetry.BUILDERS[msg_id](v))
                due = max(due + self.intervals[msg_id], now)
                self.next_send[msg_id] = due
            upcoming = min(upcoming, due)
        self.next_any = upcoming

    # --- receiving ---------------------------------------------------------------------------
    def poll(self) -> None:
        """Read and handle every datagram waiting on the socket."""
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable reported on the socket
                continue
            self.datagrams += 1
            if self.vehicle.rebooting:
                continue
            if self.gate is not None and message_id(data) == DEBUG_VECT_ID:
                # the lockstep answers are the simulation's clock, not radio traffic (PX4's
                # lockstep runs on the simulator's own link): the link's faults spare them
                self.feed(data)
            elif self.link.admit(TO_VEHICLE, data, self.vehicle.time):
                self.feed(data)

    def _on_reboot(self) -> None:
        """The autopilot went down: everything in flight is lost, streams start afresh."""
        self._reboots_seen = self.vehicle.reboots
        self.link.forget()
        self.encoder.seq = 0
        self._reset_streams()
        self.vehicle.autopilot.outbox.clear()
        if self.gate is not None:  # setpoints for the old autopilot die with it
            self.gate.pending.clear()
            self._raw_setpoint = None

    def feed(self, data: bytes) -> None:
        """Parse raw bytes; never raises, whatever they contain."""
        parser = self.parser
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - hostile input must never stop the vehicle
            self.rejected += 1
            messages = []
        # a datagram holds whole frames: never let a truncated one swallow the next datagram
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        for msg in messages:
            try:
                self.handle(msg)
            except Exception:  # noqa: BLE001 - a malformed field: drop that message only
                self.rejected += 1

    def handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
            self.rejected += 1
            return
        check = self.signature_check
        if check is not None and check.check(msg) is not Verdict.ACCEPTED:
            self._reject_unsigned()
            return
        self.received += 1
        handler = _HANDLERS.get(kind)
        if handler is not None:
            handler(self, msg)

    def _reject_unsigned(self) -> None:
        self.signing_rejections += 1
        if not self._signing_reported:
            self._signing_reported = True
            self.vehicle.autopilot.say(Severity.WARNING,
                                       "Signing: rejected unsigned or badly signed MAVLink")

    def _for_me(self, msg: Any, exact: bool = False) -> bool:
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        if exact:
            return target == self.sysid and component in (0, 1)
        return target in (0, self.sysid) and component in (0, 1)

    # --- commands ----------------------------------------------------------------------------
    def _on_command(self, msg: Any) -> None:
        if not self._for_me(msg):
            return
        is_int = msg.get_type() == "COMMAND_INT"
        params = [msg.param1, msg.param2, msg.param3, msg.param4,
                  float(msg.x) if is_int else msg.param5,
                  float(msg.y) if is_int else msg.param6,
                  float(msg.z) if is_int else msg.param7]
        frame = msg.frame if is_int else None
        try:
            result = self._command(msg.command, params, frame)
        except (ValueError, TypeError, OverflowError):
            result = Result.FAILED
        self.send(M.MAVLink_command_ack_message(msg.command, int(result), 0, 0,
                                                msg.get_srcSystem(), msg.get_srcComponent()))
        self.tick_heartbeat_now()
        if self._reboot_requested:  # after the ack, as PX4 acknowledges before going down
            self._reboot_requested = False
            self.vehicle.reboot()

    def tick_heartbeat_now(self) -> None:
        ap = self.vehicle.autopilot
        if ap.heartbeat_due:
            ap.heartbeat_due = False
            self.send(telemetry.heartbeat(self.vehicle))

    def _command(self, command: int, p: list[float], frame: int | None) -> Result:
        v = self.vehicle
        ap = v.autopilot
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = _int(p[1]) in (FORCE_MAGIC, FORCE_ARM_MAGIC)
            if p[0] >= 0.5:
                return ap.arm(force=force)
            return ap.disarm(force=_int(p[1]) == FORCE_MAGIC)
        if command == M.MAV_CMD_NAV_TAKEOFF:
            return ap.takeoff(self._takeoff_height(p[6], frame))
        if command == M.MAV_CMD_NAV_LAND:
            return ap.land()
        if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ap.return_home()
        if command == M.MAV_CMD_NAV_LOITER_UNLIM:
            return ap.hold()
        if command == M.MAV_CMD_DO_SET_MODE:
            return self._set_mode(p)
        if command == M.MAV_CMD_DO_SET_ACTUATOR:
            return self._set_actuator(p)
        if command == M.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] >= 0.5:
                ap.disarm(force=True)
                ap.say(Severity.EMERGENCY, "Flight termination active")
            return Result.ACCEPTED
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(_int(p[0]), p[1])
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _int(p[0])
            if msg_id not in self.intervals and msg_id != M.MAVLINK_MSG_ID_ODOMETRY:
                return Result.UNSUPPORTED
            self.send(M.MAVLink_message_interval_message(msg_id, self._interval_us(msg_id)))
            return Result.ACCEPTED
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            return self._request(_int(p[0]))
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._request(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        if command == M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if _int(p[0]) != REBOOT_AUTOPILOT:
                return Result.UNSUPPORTED
            if ap.armed:
                ap.say(Severity.CRITICAL, "Reboot denied: vehicle armed")
                return Result.DENIED
            self._reboot_requested = True
            return Result.ACCEPTED
        return Result.UNSUPPORTED

    def _takeoff_height(self, altitude: float, frame: int | None) -> float | None:
        if not math.isfinite(altitude):
            return None
        relative_frames = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        if frame in relative_frames:
            return altitude
        height = frames.amsl_to_enu_z(altitude) - self.vehicle.plant.floor
        return height if height > 0.0 else None

    def _set_mode(self, p: list[float]) -> Result:
        ap = self.vehicle.autopilot
        if not _int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            ap.say(Severity.CRITICAL, "Only PX4 custom modes are supported")
            return Result.UNSUPPORTED
        main, sub = _int(p[1]), _int(p[2])
        mode = mode_from_px4(main, sub)
        if mode is None:
            ap.say(Severity.CRITICAL, f"Mode {px4_mode_name(main, sub)} not available (no RC)")
            return Result.DENIED
        return ap.set_mode(mode)

    def _set_actuator(self, p: list[float]) -> Result:
        if _int(p[6]) != 0:  # actuator sets beyond the first have nothing attached
            return Result.DENIED
        value = p[0]
        if not math.isfinite(value):  # NaN: leave actuator 1 (the extruder) as it is
            return Result.ACCEPTED
        ok = self.vehicle.set_extruder(value > 0.5)
        self.next_send[M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS] = 0.0  # report it at once
        self.next_any = 0.0
        return Result.ACCEPTED if ok else Result.DENIED

    def _interval_us(self, msg_id: int) -> int:
        if msg_id == M.MAVLINK_MSG_ID_ODOMETRY:
            return round(self.vehicle.mocap.period * 1e6) if self.odometry_enabled else -1
        interval = self.intervals[msg_id]
        return -1 if math.isinf(interval) else round(interval * 1e6)

    def _set_interval(self, msg_id: int, interval_us: float) -> Result:
        if msg_id == M.MAVLINK_MSG_ID_ODOMETRY:
            mocap = self.vehicle.mocap
            if interval_us < 0:
                self.odometry_enabled = False
            else:
                self.odometry_enabled = True
                mocap.set_period(1.0 / mocap.config.rate if interval_us == 0
                                 else max(1e-3, interval_us * 1e-6))
            return Result.ACCEPTED
        if msg_id not in self.intervals or not math.isfinite(interval_us):
            return Result.UNSUPPORTED
        if interval_us < 0:
            self.intervals[msg_id] = math.inf
        elif interval_us == 0:
            self.intervals[msg_id] = self.default_intervals[msg_id]
        else:
            self.intervals[msg_id] = max(1e-3, interval_us * 1e-6)
        self.next_send[msg_id] = self.vehicle.time + min(self.intervals[msg_id], 1e9)
        self.next_any = 0.0
        return Result.ACCEPTED

    def _request(self, msg_id: int) -> Result:
        builder = telemetry.BUILDERS.get(msg_id)
        if builder is None:
            return Result.UNSUPPORTED
        self.send(builder(self.vehicle))
        return Result.ACCEPTED

    # --- setpoints and parameters -------------------------------------------------------------
    def _on_attitude_target(self, msg: Any) -> None:
        if not self._for_me(msg, exact=True):
            return
        mask = msg.type_mask
        attitude = rates = None
        if not mask & ATTITUDE_IGNORE:
            w, x, y, z = msg.q
            n = math.sqrt(w * w + x * x + y * y + z * z)
            if not (n > 0.5 and math.isfinite(n)):
                return
            attitude = frames.attitude_ned_frd_to_enu_flu((w / n, x / n, y / n, z / n))
        elif (mask & RATES_IGNORE) != RATES_IGNORE:
            r = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
            if not all(math.isfinite(c) for c in r):
                return
            rates = frames.frd_to_flu(r)
        thrust = None if mask & THRUST_IGNORE else float(msg.thrust)
        if self.gate is not None and self.gate.engaged and not self._from_delay_queue:
            # strict lockstep: applied when the answer that names its sample says so; the
            # client's own repeats of it change nothing. One that the link delayed acts on
            # arrival, as behind a slow network (its answer may have come first)
            self._raw_setpoint = (attitude, rates, thrust)
            return
        self.vehicle.autopilot.offboard_setpoint(attitude, rates, thrust)

    def _on_debug_vect(self, msg: Any) -> None:
        """A strict-lockstep answer from the ground station (sitl_emulator/lockstep.py)."""
        name = msg.name.decode(errors="replace") if isinstance(msg.name, bytes) else msg.name
        if self.gate is None or name.rstrip("\x00") != NAME:
            return
        kind = int(round(msg.y)) if math.isfinite(msg.y) else -1
        if not 0 <= kind <= BYE or not math.isfinite(msg.x):
            return
        stamp = msg.time_usec * 1e-6
        setpoint, self._raw_setpoint = self._raw_setpoint, None
        self.gate.on_answer(kind, stamp, stamp + float(msg.x), setpoint)

    def _param_value(self, params: Parameters, name: str) -> None:
        i = params.index[name]
        self.send(M.MAVLink_param_value_message(name.encode(), params.encode(name),
                                                params.specs[i].kind, len(params), i))

    def _on_param_request_list(self, msg: Any) -> None:
        if not self._for_me(msg):
            return
        params = self.vehicle.params
        for spec in params.specs:
            self._param_value(params, spec.name)

    def _on_param_request_read(self, msg: Any) -> None:
        if not self._for_me(msg):
            return
        params = self.vehicle.params
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index >= len(params):
                return
            name = params.specs[msg.param_index].name
        if name in params.index:
            self._param_value(params, name)

    def _on_param_set(self, msg: Any) -> None:
        if not self._for_me(msg):
            return
        params = self.vehicle.params
        name = _param_name(msg.param_id)
        if name not in params.index:
            return
        if not params.set(name, params.decode(name, msg.param_value)):
            self.vehicle.autopilot.say(Severity.WARNING, f"Param {name}: value out of range")
        self._param_value(params, name)

    def _on_mission_request_list(self, msg: Any) -> None:
        if self._for_me(msg):
            self.send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                      0, getattr(msg, "mission_type", 0)))

    def _on_ftp(self, msg: Any) -> None:
        """No file system here: answer every MAVLink-FTP request with a NAK at once, so that
        clients (MAVProxy's parameter download) fall back to the plain protocols quickly."""
        if not self._for_me(msg, exact=True):
            return
        request = bytes(msg.payload)
        seq = (request[0] | request[1] << 8) + 1
        reply = bytearray(251)
        reply[0], reply[1] = seq & 0xFF, (seq >> 8) & 0xFF
        reply[2] = request[2]  # session
        reply[3] = FTP_NAK
        reply[4] = 1  # one byte of data: the error code
        reply[5] = request[3]  # the opcode being refused
        reply[12] = FTP_ERROR_UNKNOWN_COMMAND
        self.send(M.MAVLink_file_transfer_protocol_message(
            0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)))

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:
            self.send(M.MAVLink_timesync_message(int(self.vehicle.time * 1e9), msg.ts1))

    def _on_ping(self, msg: Any) -> None:
        if msg.target_system == 0:
            self.send(M.MAVLink_ping_message(int(self.vehicle.time * 1e6), msg.seq,
                                             msg.get_srcSystem(), msg.get_srcComponent()))

    def close(self) -> None:
        self.sock.close()


def _int(value: float) -> int:
    """A command parameter as an integer; NaN (\"unused\") and infinities read as 0."""
    return int(round(value)) if math.isfinite(value) else 0


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()


_HANDLERS = {
    "COMMAND_LONG": VehicleEndpoint._on_command,
    "COMMAND_INT": VehicleEndpoint._on_command,
    "SET_ATTITUDE_TARGET": VehicleEndpoint._on_attitude_target,
    "DEBUG_VECT": VehicleEndpoint._on_debug_vect,
    "PARAM_REQUEST_LIST": VehicleEndpoint._on_param_request_list,
    "PARAM_REQUEST_READ": VehicleEndpoint._on_param_request_read,
    "PARAM_SET": VehicleEndpoint._on_param_set,
    "MISSION_REQUEST_LIST": VehicleEndpoint._on_mission_request_list,
    "TIMESYNC": VehicleEndpoint._on_timesync,
    "FILE_TRANSFER_PROTOCOL": VehicleEndpoint._on_ftp,
    "PING": VehicleEndpoint._on_ping,
}

__all__ = ["VehicleEndpoint", "FlightMode"]
