"""MAVLink 2 message signing for the emulated vehicles (https://mavlink.io/en/guide/message_signing.html).

Why not pymavlink's own incoming check: it records a stream's timestamp *before* comparing the
signature, so one forged frame with a future timestamp locks the real ground station out. Here
the signature is checked first and only a valid frame advances its stream's timestamp.
Outgoing frames are signed by pymavlink's encoder (``MAVLink.signing``).

The key is held as bytes and never formatted into any message, log or repr.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
from enum import Enum
from typing import Any

SIGNED_FLAG = 0x01  # incompat_flags bit of a signed MAVLink 2 frame
SIGNATURE_LEN = 13  # link id (1), timestamp (6), signature (6)
EPOCH_2015 = 1420070400.0  # the signing timestamp counts 10 us since 2015-01-01 UTC
NEW_STREAM_SLACK = 60 * 100_000  # a new stream may start at most 1 min behind our clock
# messages a vehicle accepts unsigned even with signing on (they cannot command it)
UNSIGNED_ALLOWED = frozenset({"HEARTBEAT", "RADIO_STATUS"})


def signing_timestamp(now: float | None = None) -> int:
    """The signing timestamp for wall time ``now`` (10 us units since 2015)."""
    t = time.time() if now is None else now
    return max(0, int((t - EPOCH_2015) * 100_000))


class Verdict(Enum):
    ACCEPTED = "accepted"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"
    REPLAYED = "old timestamp"


class SignatureCheck:
    """Checks the signature of each parsed incoming message against one secret key."""

    def __init__(self, key: bytes) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink signing key has 32 bytes")
        self._key = key
        self.timestamp = signing_timestamp()
        self.streams: dict[tuple[int, int, int], int] = {}
        self.rejected: dict[Verdict, int] = {v: 0 for v in Verdict if v is not Verdict.ACCEPTED}

    def __repr__(self) -> str:
        return f"SignatureCheck(streams={len(self.streams)}, rejected={self.total_rejected})"

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())

    def check(self, msg: Any) -> Verdict:
        """The verdict on ``msg`` (a pymavlink message parsed without a key)."""
        verdict = self._verdict(msg)
        if verdict is not Verdict.ACCEPTED:
            if verdict is Verdict.UNSIGNED and msg.get_type() in UNSIGNED_ALLOWED:
                return Verdict.ACCEPTED
            self.rejected[verdict] += 1
        return verdict

    def _verdict(self, msg: Any) -> Verdict:
        header = getattr(msg, "_header", None)
        frame = bytes(msg.get_msgbuf() or b"")
        if header is None or not (getattr(header, "incompat_flags", 0) & SIGNED_FLAG) \
                or len(frame) < 12 + SIGNATURE_LEN or frame[0] != 0xFD:
            return Verdict.UNSIGNED
        expected = hashlib.sha256(self._key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, frame[-6:]):
            return Verdict.BAD_SIGNATURE
        link_id = frame[-13]
        low, high = struct.unpack("<IH", frame[-12:-6])
        stamp = low | high << 32
        stream = (link_id, header.srcSystem, header.srcComponent)
        last = self.streams.get(stream)
        if last is not None and stamp <= last:
            return Verdict.REPLAYED
        if last is None and stamp + NEW_STREAM_SLACK < self.timestamp:
            return Verdict.REPLAYED
        self.streams[stream] = stamp
        self.timestamp = max(self.timestamp, stamp)
        return Verdict.ACCEPTED


def enable_outgoing(encoder: Any, key: bytes, link_id: int = 0) -> None:
    """Make a pymavlink ``MAVLink`` encoder sign everything it packs."""
    encoder.signing.secret_key = key
    encoder.signing.link_id = link_id
    encoder.signing.timestamp = signing_timestamp()
    encoder.signing.sign_outgoing = True


def advance_outgoing(encoder: Any) -> None:
    """Bring the encoder's signing clock up to the wall clock before it signs a frame.

    pymavlink adds one (10 us) per signed frame and never looks at the clock again, so a
    stream of fewer than 100,000 frames a second falls behind real time (232 s behind after
    234 s here), and a verifier that starts later, such as ``groundstation estop``, takes
    the stream for a replay. The spec asks for the wall clock; pymavlink's increment then
    keeps the stamps strictly increasing even within one 10 us tick.
    """
    encoder.signing.timestamp = max(encoder.signing.timestamp, signing_timestamp())
