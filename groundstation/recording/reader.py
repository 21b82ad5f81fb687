"""Read our MCAP logs back, including logs whose writer was killed.

A complete log is read through its index; a truncated one (no footer: the process died) is read
record by record from the start until the first damaged record, and the reader says how much of
the file it could not use. Protobuf messages are decoded with the schemas stored in the file,
JSON messages into dicts.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from ..errors import LogError


@dataclass(frozen=True)
class LogMessage:
    """One decoded message: its topic, schema name, log time (ns) and payload."""

    topic: str
    schema: str
    log_time_ns: int
    payload: Any


@dataclass
class LogContents:
    """Everything that could be read from one log file."""

    path: Path
    messages: list[LogMessage] = field(default_factory=list)
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = True
    bytes_total: int = 0
    bytes_unread: int = 0
    problem: str = ""

    def topics(self) -> dict[str, str]:
        """Topic name -> schema name."""
        return {m.topic: m.schema for m in self.messages}

    def on(self, topic: str) -> list[LogMessage]:
        return [m for m in self.messages if m.topic == topic]

    def loss_note(self) -> str:
        if self.complete:
            return "log complete"
        return (f"log was not closed (writer killed?): recovered {len(self.messages)} messages, "
                f"{self.bytes_unread} of {self.bytes_total} bytes at the end unreadable"
                + (f" ({self.problem})" if self.problem else ""))


def read_log(path: str | Path) -> LogContents:
    """Read every message, attachment and metadata record; tolerate a missing footer."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"log not found: {path}")
    data = path.read_bytes()
    contents = LogContents(path=path, bytes_total=len(data))
    if len(data) < 8 or data[:8] != b"\x89MCAP0\r\n":
        raise LogError(f"{path} is not an MCAP file")
    decoder = _Decoder()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    consumed = 0

    class _Counting:
        """Byte stream that remembers how far the reader got, for the loss report."""

        def __init__(self, raw: bytes) -> None:
            self.raw, self.pos = raw, 0

        def read(self, n: int = -1) -> bytes:
            end = len(self.raw) if n < 0 else min(len(self.raw), self.pos + n)
            out = self.raw[self.pos:end]
            self.pos = end
            return out

    stream = _Counting(data)
    reader = StreamReader(stream, skip_magic=False, emit_chunks=False)  # type: ignore[arg-type]
    saw_footer = False
    try:
        for record in reader.records:
            consumed = stream.pos
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    continue
                schema = schemas.get(channel.schema_id)
                contents.messages.append(decoder.decode(channel, schema, record))
            elif isinstance(record, Attachment):
                contents.attachments[record.name] = bytes(record.data)
            elif isinstance(record, Metadata):
                contents.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Chunk):  # only if emit_chunks; kept for clarity
                continue
            elif type(record).__name__ == "Footer":
                saw_footer = True
    except Exception as exc:  # noqa: BLE001 - a torn file raises mcap, struct or zstd errors
        contents.problem = _describe(exc)
    contents.complete = saw_footer and not contents.problem
    contents.bytes_unread = 0 if contents.complete else max(0, len(data) - consumed)
    contents.messages.sort(key=lambda m: m.log_time_ns)
    return contents


def _describe(exc: BaseException) -> str:
    if isinstance(exc, McapError) and type(exc).__name__ == "EndOfFile":
        return "the file ends inside a record"
    return f"{type(exc).__name__}: {exc}"[:200]


class _Decoder:
    def __init__(self) -> None:
        self._proto = DecoderFactory()
        self._cache: dict[int, Callable[[bytes], Any]] = {}

    def decode(self, channel: Channel, schema: Schema | None, message: Message) -> LogMessage:
        name = schema.name if schema else ""
        if channel.message_encoding == "json":
            payload: Any = json.loads(message.data)
        elif channel.message_encoding == "protobuf" and schema is not None:
            fn = self._cache.get(schema.id)
            if fn is None:
                made = self._proto.decoder_for("protobuf", schema)
                if made is None:
                    raise McapError(f"no protobuf decoder for schema {schema.name}")
                fn = self._cache[schema.id] = made
            payload = fn(message.data)
        else:
            payload = bytes(message.data)
        return LogMessage(channel.topic, name, message.log_time, payload)


def iter_topic(contents: LogContents, topic: str) -> Iterator[LogMessage]:
    """Messages of one topic in time order."""
    return (m for m in contents.messages if m.topic == topic)
