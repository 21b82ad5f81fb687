"""Append-only MCAP recorder with a bounded loss window.

Why its own class: the run must survive ``kill -9`` losing at most about one flush interval, so
chunks are closed and written on a wall-clock cadence (not only when they fill), and every write
goes through one lock so telemetry callbacks and the control loop can share the recorder.
Foxglove's well-known schemas are written as protobuf; our own structured messages as JSON with
a JSON schema, so Foxglove can plot any field.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from ..errors import LogError

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}


class McapRecorder:
    """Writes protobuf and JSON messages, attachments and metadata to one MCAP file."""

    def __init__(
        self,
        path: str | Path,
        *,
        flush_interval: float = 1.0,
        chunk_size: int = 262144,
        compression: str = "zstd",
        wall_clock: Any = time.monotonic,
        live: Any = None,
    ) -> None:
        self.path = Path(path)
        self.live = live  # a LiveView (recording/live.py) also sends every message, or None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise LogError(f"cannot create log {self.path}: {exc}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=_COMPRESSION[compression])
        self._writer.start(profile="", library="aerial-print")
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._schema_data: dict[str, tuple[str, bytes]] = {}  # name -> (encoding, data)
        self._channels: dict[str, tuple[int, str, str]] = {}  # topic -> (id, schema, encoding)
        self._sequence: dict[str, int] = {}
        self._flush_interval = flush_interval
        self._clock = wall_clock
        self._last_flush = wall_clock()
        self._closed = False
        self.message_counts: dict[str, int] = {}

    # -- writing ---------------------------------------------------------------------------------
    def write_proto(self, topic: str, message: Any, log_time_ns: int) -> None:
        """Write a protobuf message (e.g. a foxglove schema) on ``topic``."""
        name = type(message).DESCRIPTOR.full_name
        with self._lock:
            channel = self._channel(topic, name, MessageEncoding.Protobuf,
                                    lambda: self._proto_schema(type(message)))
            self._add(topic, channel, message.SerializeToString(), log_time_ns)

    def write_json(self, topic: str, schema_name: str, payload: dict, log_time_ns: int,
                   json_schema: dict | None = None) -> None:
        """Write a JSON object on ``topic`` under a named JSON schema."""
        text = json.dumps(payload, separators=(",", ":"), default=_json_default)
        self.write_json_text(topic, schema_name, text, log_time_ns, json_schema)

    def write_json_text(self, topic: str, schema_name: str, text: str, log_time_ns: int,
                        json_schema: dict | None = None) -> None:
        """Write an already formatted JSON object (the hot odometry path formats its own)."""
        with self._lock:
            channel = self._channel(
                topic, schema_name, MessageEncoding.JSON,
                lambda: self._json_schema(schema_name, json_schema or {"type": "object"}))
            self._add(topic, channel, text.encode(), log_time_ns)

    def attach(self, name: str, media_type: str, data: bytes, log_time_ns: int = 0) -> None:
        """Store a file (the mission, a chunk mesh...) inside the log."""
        with self._lock:
            self._ensure_open()
            self._writer.add_attachment(create_time=time.time_ns(), log_time=log_time_ns,
                                        name=name, media_type=media_type, data=data)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """Store string key/values (run id, versions, mission name...)."""
        with self._lock:
            self._ensure_open()
            self._writer.add_metadata(name, {k: str(v) for k, v in values.items()})

    def flush(self) -> None:
        """Close the open chunk and push everything to the OS now."""
        with self._lock:
            self._flush_locked()

    def close(self) -> None:
        """Write the summary and footer; the file is complete afterwards. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------------
    def _ensure_open(self) -> None:
        if self._closed:
            raise LogError(f"log {self.path} is already closed")

    def _add(self, topic: str, channel: tuple[int, str, str], data: bytes,
             log_time_ns: int) -> None:
        self._ensure_open()
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self._writer.add_message(channel_id=channel[0], log_time=int(log_time_ns), data=data,
                                 publish_time=int(log_time_ns), sequence=seq)
        self.message_counts[topic] = seq + 1
        if self.live is not None:  # the same bytes, channel and schema, to the live view
            encoding, schema = self._schema_data[channel[1]]
            self.live.publish(topic, channel[1], encoding, schema, channel[2], data,
                              int(log_time_ns))
        if self._clock() - self._last_flush >= self._flush_interval:
            self._flush_locked()

    def _flush_locked(self) -> None:
        if self._closed:
            return
        self._writer.flush()
        self._last_flush = self._clock()

    def _channel(self, topic: str, schema_name: str, encoding: str, make_schema: Any
                 ) -> tuple[int, str, str]:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != schema_name:
                raise ValueError(f"topic {topic} carries {known[1]}, not {schema_name}")
            return known
        if schema_name not in self._schemas:
            self._schemas[schema_name] = make_schema()
        channel_id = self._writer.register_channel(topic=topic, message_encoding=encoding,
                                                   schema_id=self._schemas[schema_name])
        self._channels[topic] = (channel_id, schema_name, encoding)
        return self._channels[topic]

    def _proto_schema(self, message_class: Any) -> int:
        name = message_class.DESCRIPTOR.full_name
        data = build_file_descriptor_set(message_class).SerializeToString()
        self._schema_data[name] = (SchemaEncoding.Protobuf, data)
        return self._writer.register_schema(name=name, encoding=SchemaEncoding.Protobuf,
                                            data=data)

    def _json_schema(self, name: str, schema: dict) -> int:
        data = json.dumps(schema).encode()
        self._schema_data[name] = (SchemaEncoding.JSONSchema, data)
        return self._writer.register_schema(name=name, encoding=SchemaEncoding.JSONSchema,
                                            data=data)


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot log {type(value).__name__} as JSON")
