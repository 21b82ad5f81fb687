"""MAVLink 2 message signing between the ground station and its vehicles.

Why a bridge: MAVSDK 4.1 cannot sign. Its C API (``libcmavsdk.so``) exports nothing about
signing (no ``*sign*`` symbol among the ``mavsdk_*`` functions, no SETUP_SIGNING handling, no
key in ``Configuration``), and the Python wrapper has none either. What it does export is a
*raw* connection: ``add_any_connection("raw://")``, ``pass_received_raw_bytes()`` and
``subscribe_raw_bytes_to_be_sent()``. :class:`SigningBridge` owns the UDP socket instead of
MAVSDK, checks every incoming frame's signature before MAVSDK sees it (unsigned, wrongly signed
and replayed telemetry is dropped and counted) and signs every frame MAVSDK sends.

The signature (https://mavlink.io/en/guide/message_signing.html) is the first 6 bytes of
SHA-256 over key, header, payload, CRC, link id and a 48-bit timestamp (10 us since 2015).
Setting the "signed" flag changes the header, so an outgoing frame's CRC is recomputed with the
message's CRC_EXTRA. The key is kept as bytes, never formatted into a message or a log line.

``VehicleLink.connect`` calls :func:`connect_signed` instead of ``add_any_connection`` when the
mission has a key.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import all as dialect

from ...errors import FleetError

STX_V2, STX_V1 = 0xFD, 0xFE
HEADER_V2 = 10
SIGNED_FLAG = 0x01
SIGNATURE_LEN = 13
EPOCH_2015 = 1420070400.0
NEW_STREAM_SLACK = 60 * 100_000  # a new stream may start at most 1 min behind our clock
RADIO_STATUS = 109  # may come unsigned: a radio modem adds it, it commands nothing
KEY_BYTES = 32


def signing_timestamp(now: float | None = None) -> int:
    """The signing clock for wall time ``now``: 10 us units since 2015-01-01 UTC."""
    return max(0, int(((time.time() if now is None else now) - EPOCH_2015) * 100_000))


@dataclass
class SigningCounters:
    """What the bridge let through and what it refused."""

    accepted: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    malformed: int = 0
    signed_out: int = 0
    unsignable_out: int = 0  # MAVLink 1 or unknown ids from MAVSDK: cannot be signed, dropped
    streams: dict = field(default_factory=dict)

    @property
    def rejected(self) -> int:
        return self.unsigned + self.bad_signature + self.replayed


def split_frames(data: bytes) -> tuple[list[bytes], int]:
    """The MAVLink frames in one datagram and the number of bytes that belong to none."""
    frames, junk, i, n = [], 0, 0, len(data)
    while i < n:
        stx = data[i]
        if stx == STX_V2 and i + 3 <= n:
            length = HEADER_V2 + data[i + 1] + 2
            if data[i + 2] & SIGNED_FLAG:
                length += SIGNATURE_LEN
        elif stx == STX_V1 and i + 2 <= n:
            length = 6 + data[i + 1] + 2
        else:
            junk += 1
            i += 1
            continue
        if i + length > n:
            junk += n - i
            break
        frames.append(data[i:i + length])
        i += length
    return frames, junk


class FrameSigner:
    """Checks incoming and signs outgoing frames with one key (thread-safe enough: one reader
    thread checks, MAVSDK's sender thread signs, they share no state)."""

    def __init__(self, key: bytes, link_id: int = 0) -> None:
        if len(key) != KEY_BYTES:
            raise FleetError(f"signing key: must be {KEY_BYTES} bytes")
        self._key = key
        self.link_id = link_id & 0xFF
        self._out_stamp = signing_timestamp()
        self._in_stamp = self._out_stamp
        self._lock = threading.Lock()
        self.counters = SigningCounters()

    def __repr__(self) -> str:
        c = self.counters
        return f"FrameSigner(accepted={c.accepted}, rejected={c.rejected})"

    def check(self, frame: bytes) -> bool:
        """True when ``frame`` is correctly signed and newer than its stream's last frame."""
        c = self.counters
        if frame[0] != STX_V2 or len(frame) < HEADER_V2 + 2:
            c.unsigned += 1
            return False
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        if not frame[2] & SIGNED_FLAG:
            if msgid == RADIO_STATUS:
                c.accepted += 1
                return True
            c.unsigned += 1
            return False
        expected = hashlib.sha256(self._key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, frame[-6:]):
            c.bad_signature += 1
            return False
        low, high = struct.unpack_from("<IH", frame, len(frame) - 12)
        stamp = low | high << 32
        stream = (frame[-13], frame[5], frame[6])  # link id, system, component
        last = c.streams.get(stream)
        if (last is not None and stamp <= last) or (
                last is None and stamp + NEW_STREAM_SLACK < self._in_stamp):
            c.replayed += 1
            return False
        c.streams[stream] = stamp
        self._in_stamp = max(self._in_stamp, stamp)
        c.accepted += 1
        return True

    def sign(self, frame: bytes) -> bytes | None:
        """``frame`` (MAVLink 2, unsigned) signed; None when it cannot be signed."""
        if frame[0] != STX_V2 or len(frame) < HEADER_V2 + 2:
            self.counters.unsignable_out += 1
            return None
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        spec = dialect.mavlink_map.get(msgid)
        if spec is None:
            self.counters.unsignable_out += 1
            return None
        body = bytearray(frame[:HEADER_V2 + frame[1]])
        body[2] |= SIGNED_FLAG
        crc = dialect.x25crc(bytes(body[1:]))
        crc.accumulate(bytes([spec.crc_extra]))
        with self._lock:
            self._out_stamp = max(self._out_stamp + 1, signing_timestamp())
            stamp = self._out_stamp
        body += struct.pack("<H", crc.crc)
        body += bytes([self.link_id]) + struct.pack("<Q", stamp)[:6]
        body += hashlib.sha256(self._key + bytes(body)).digest()[:6]
        self.counters.signed_out += 1
        return bytes(body)


class SigningBridge:
    """A ``udpin://host:port`` endpoint for MAVSDK that only lets correctly signed frames in
    and signs everything out. Answers to whoever last sent a correctly signed frame."""

    def __init__(self, key: bytes, host: str, port: int, link_id: int = 0) -> None:
        self.signer = FrameSigner(key, link_id)
        self.remote: tuple[str, int] | None = None
        try:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            # as MAVSDK's own udpin socket: `groundstation estop` may take the port over for
            # the moment it needs to stop the vehicle and hear its acks (docs/security.md)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((host, port))
        except OSError as exc:
            raise FleetError(f"cannot listen on udp {host}:{port}: "
                             f"{exc.strerror or exc}") from None
        self.sock.settimeout(0.1)
        self._mavsdk: Any = None  # a synchronous mavsdk.Mavsdk, once attached
        self._subscription = None
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def counters(self) -> SigningCounters:
        return self.signer.counters

    def attach(self, mavsdk: Any) -> None:
        """Connect a synchronous ``mavsdk.Mavsdk`` through a raw connection and start reading."""
        result = mavsdk.add_any_connection("raw://")
        if int(result) != 0:  # ConnectionResult.SUCCESS
            raise FleetError(f"MAVSDK refused its raw connection: {result!r}")
        self._mavsdk = mavsdk
        self._subscription = mavsdk.subscribe_raw_bytes_to_be_sent(self._outgoing)
        self._thread = threading.Thread(target=self._read_loop, name="mavlink-signing",
                                        daemon=True)
        self._thread.start()

    def _outgoing(self, data: bytes) -> None:
        """MAVSDK's sender thread: sign and send (never raises into MAVSDK)."""
        remote = self.remote
        if remote is None or self._closed.is_set():
            return
        frames, _junk = split_frames(data)
        for frame in frames:
            signed = self.signer.sign(frame)
            if signed is not None:
                with contextlib.suppress(OSError):
                    self.sock.sendto(signed, remote)

    def _read_loop(self) -> None:
        signer, mavsdk = self.signer, self._mavsdk
        while not self._closed.is_set():
            try:
                data, address = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                if self._closed.is_set():
                    return
                continue
            frames, junk = split_frames(data)
            if junk:
                signer.counters.malformed += 1
            good = [f for f in frames if signer.check(f)]
            if good:
                self.remote = address
                with contextlib.suppress(Exception):
                    mavsdk.pass_received_raw_bytes(b"".join(good))

    def close(self) -> None:
        """Stop reading and release the socket (idempotent)."""
        self._closed.set()
        if self._subscription is not None and self._mavsdk is not None:
            with contextlib.suppress(Exception):
                self._mavsdk.unsubscribe_raw_bytes_to_be_sent(self._subscription)
            self._subscription = None
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None
        self.sock.close()


def parse_udpin(address: str) -> tuple[str, int]:
    """``udpin://host:port`` as (host, port); signing supports this form only."""
    prefix = "udpin://"
    if not address.startswith(prefix):
        raise FleetError(f"signing needs a udpin://HOST:PORT address, got {address!r}")
    host, _, port = address[len(prefix):].rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise FleetError(f"bad port in {address!r}") from None
    if not 0 < number < 65536:
        raise FleetError(f"bad port in {address!r}")
    return host or "0.0.0.0", number


def connect_signed(mavsdk: Any, address: str, key: bytes, link_id: int = 0) -> SigningBridge:
    """Open ``address`` (``udpin://host:port``) for ``mavsdk`` with signing; returns the bridge.

    Close the bridge *before* destroying MAVSDK: its reader thread feeds MAVSDK, and feeding a
    destroyed instance crashes the process. ``mavsdk`` is ``mavsdk.asyncio.Mavsdk`` or the
    synchronous ``mavsdk.Mavsdk``; call this instead of ``add_any_connection(address)``."""
    host, port = parse_udpin(address)
    bridge = SigningBridge(key, host, port, link_id)
    try:
        bridge.attach(getattr(mavsdk, "_mavsdk", mavsdk))
    except Exception:
        bridge.close()
        raise
    return bridge
