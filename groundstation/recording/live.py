"""A run watched live in Foxglove: the log's channels, with the log's schemas, over WebSocket.

Every message the :class:`~groundstation.recording.mcap_writer.McapRecorder` writes is also
handed to a :class:`LiveView` (when the run has one), which serves it with the official
``foxglove-sdk`` WebSocket server (``ws://127.0.0.1:8765`` by default). The channel for a topic
is made from the very schema the recorder registered, so one Foxglove layout
(``docs/foxglove-layout.json``) serves a live run and a recorded one.

Why the MCAP file is still written by our recorder and not by the SDK's writer: the recorder
closes chunks on a wall-clock cadence (a ``kill -9`` loses at most about one flush interval),
and the cost per message was measured with both (``benchmarks/live_view.py``).

A client that connects late still sees the scene: the chunk meshes and tool paths (written once,
at the start) and the latest deposition cloud are sent again when a client subscribes to them.
Publishing costs almost nothing while no client is connected (the channel has no sink).
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from foxglove.websocket import ServerListener

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
# topics whose messages describe the whole scene: replayed to a client that subscribes late
LATCHED_ALL = ("/plan/chunks", "/plan/toolpaths")
LATCHED_LAST = ("/deposition/cloud",)


def live_args(parser: Any) -> None:
    """``--live-port`` and ``--no-live``, shared by ``groundstation run`` and the console."""
    parser.add_argument("--live-port", type=int, default=DEFAULT_PORT, metavar="PORT",
                        help=f"port of the live Foxglove WebSocket view on {DEFAULT_HOST} "
                             f"(default {DEFAULT_PORT}; 0: any free port)")
    parser.add_argument("--no-live", action="store_true",
                        help="no live view (the run is still logged to run.mcap)")


def open_live(args: Any, say: Any) -> LiveView | None:
    """The live view the command line asks for, or None. A busy port does not stop a print:
    ``say`` tells why there is no live view and the run goes on, logged as always."""
    from ..errors import LogError

    if getattr(args, "no_live", False):
        return None
    try:
        view = LiveView(port=args.live_port)
    except LogError as exc:
        say(f"no live view: {exc.message}")
        return None
    say(f"live view: {view.url} (Foxglove: Open connection, Foxglove WebSocket; layout "
        "docs/foxglove-layout.json)")
    return view


class LiveView:
    """A Foxglove WebSocket server carrying the run log's channels. ``stop()`` when done."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 name: str = "aerial-print") -> None:
        import foxglove

        self._foxglove = foxglove
        self._context = foxglove.Context()  # our own: nothing else logs to this server
        self._lock = threading.Lock()
        self._channels: dict[str, Any] = {}
        self._latched: dict[str, list[tuple[bytes, int]]] = {}
        self._by_id: dict[int, str] = {}
        try:
            listener = cast("ServerListener", _Listener(self))  # it has the callbacks we use
            self._server: Any = foxglove.start_server(name=name, host=host, port=port,
                                                      context=self._context,
                                                      server_listener=listener)
        except Exception as exc:  # the SDK raises its own error type for a busy port
            from ..errors import LogError

            raise LogError(f"cannot serve the live view on {host}:{port}: {exc} (another run "
                           f"may be serving it: choose --live-port or --no-live)") from None
        self.host = host
        self.port = int(self._server.port)
        self.published = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def publish(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                message_encoding: str, data: bytes, log_time_ns: int) -> None:
        """Send one message as the log writes it (``data`` already encoded)."""
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._open(topic, schema_name, schema_encoding, schema_data,
                                 message_encoding)
        if topic in LATCHED_ALL or topic in LATCHED_LAST:
            with self._lock:
                kept = self._latched.setdefault(topic, [])
                if topic in LATCHED_LAST:
                    kept.clear()
                kept.append((data, log_time_ns))
        if channel.has_sinks():
            channel.log(data, log_time=log_time_ns)
            self.published += 1

    def _open(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
              message_encoding: str) -> Any:
        fg = self._foxglove
        schema = fg.Schema(name=schema_name, encoding=schema_encoding, data=schema_data)
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                channel = fg.Channel(topic, schema=schema, message_encoding=message_encoding,
                                     context=self._context)
                self._channels[topic] = channel
                self._by_id[int(channel.id())] = topic
        return channel

    def _subscribed(self, channel_id: int) -> None:
        """A client subscribed: send it the scene written before it came."""
        topic = self._by_id.get(int(channel_id))
        if topic is None:
            return
        with self._lock:
            kept = list(self._latched.get(topic, ()))
            channel = self._channels[topic]
        for data, log_time_ns in kept:
            channel.log(data, log_time=log_time_ns)

    def stop(self) -> None:
        """Close the server (clients see the connection end). Idempotent."""
        server, self._server = getattr(self, "_server", None), None
        if server is not None:
            server.stop()


class _Listener:
    """The SDK's server callbacks we use (it calls them on its own thread)."""

    def __init__(self, view: LiveView) -> None:
        self._view = view

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._view._subscribed(channel.id)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None
