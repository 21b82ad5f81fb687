"""The live Foxglove view during a real emulated run: a WebSocket client (the Foxglove protocol,
subprotocol ``foxglove.sdk.v1``) connected while the mission flies receives poses and deposition
markers on the channels the server advertises, and every advertised channel carries the schema
(name, encoding and bytes) that the run's MCAP log holds for the same topic.

One short run of ``tests/data/console_mission.toml`` (real RunSession: planner, slicer, emulator
subprocess, MAVSDK, NMPC), stopped once the client has seen deposition.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
from pathlib import Path

import pytest
import websockets
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from groundstation.mission import load_mission
from groundstation.recording.live import LiveView
from groundstation.session import RunSession

pytestmark = pytest.mark.slow

MISSION = Path(__file__).parent / "data" / "console_mission.toml"


class Client:
    """A minimal Foxglove WebSocket client: subscribes to every channel it is told about."""

    def __init__(self) -> None:
        self.channels: dict[int, dict] = {}  # channel id -> advertisement
        self.by_subscription: dict[int, int] = {}
        self.received: dict[str, list[tuple[int, bytes]]] = {}
        self.subprotocol: str | None = None

    async def listen(self, url: str, enough: asyncio.Event) -> None:
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"],
                                      max_size=None) as ws:
            self.subprotocol = ws.subprotocol
            while True:
                frame = await ws.recv()
                if isinstance(frame, str):
                    await self._control(ws, json.loads(frame))
                    continue
                if frame[0] != 1:  # 1: message data
                    continue
                sub, t_ns = struct.unpack_from("<IQ", frame, 1)
                topic = self.channels[self.by_subscription[sub]]["topic"]
                self.received.setdefault(topic, []).append((t_ns, bytes(frame[13:])))
                if self.count("/uav/") >= 20 and self.received.get("/deposition/markers"):
                    enough.set()

    async def _control(self, ws: object, msg: dict) -> None:
        if msg.get("op") != "advertise":
            return
        subs = []
        for c in msg["channels"]:
            self.channels[c["id"]] = c
            sub = len(self.by_subscription) + 1
            self.by_subscription[sub] = c["id"]
            subs.append({"id": sub, "channelId": c["id"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def count(self, prefix: str) -> int:
        return sum(len(v) for k, v in self.received.items() if k.startswith(prefix)
                   and k.endswith("/pose"))


async def fly_watched(out: Path) -> tuple[Client, RunSession]:
    mission = load_mission(MISSION)
    view = LiveView(port=0)  # a free port: tests never take the default 8765
    client = Client()
    enough = asyncio.Event()
    listening = asyncio.create_task(client.listen(view.url, enough))
    session = RunSession(mission, out, live=view)
    flight = asyncio.create_task(session.run())
    try:
        done, _ = await asyncio.wait({flight, asyncio.create_task(enough.wait())},
                                     timeout=240, return_when=asyncio.FIRST_COMPLETED)
        assert enough.is_set(), (f"the client saw {sorted(client.received)}; the run "
                                 f"{'ended' if flight.done() else 'is still going'}")
        session.request_stop("the live-view test has seen enough")
        await asyncio.wait_for(flight, 180)
    finally:
        listening.cancel()
        view.stop()
    return client, session


@pytest.fixture(scope="module")
def watched(tmp_path_factory: pytest.TempPathFactory) -> tuple[Client, RunSession]:
    return asyncio.run(fly_watched(tmp_path_factory.mktemp("live")))


def log_schemas(path: Path) -> dict[str, tuple[str, str, str, bytes]]:
    """topic -> (schema name, schema encoding, message encoding, schema bytes) in the log."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    out = {}
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        out[ch.topic] = (schema.name, schema.encoding, ch.message_encoding, schema.data)
    return out


def test_client_receives_poses_and_deposition(watched) -> None:
    client, _session = watched
    assert client.subprotocol == "foxglove.sdk.v1"
    poses = client.received["/uav/uav1/pose"] + client.received.get("/uav/uav2/pose", [])
    assert len(poses) >= 20
    pose = PoseInFrame.FromString(poses[-1][1])
    assert pose.frame_id == "world" and pose.HasField("pose")
    markers = SceneUpdate.FromString(client.received["/deposition/markers"][-1][1])
    assert markers.entities and markers.entities[0].spheres
    times = [t for t, _ in client.received["/uav/uav1/pose"]]
    assert times == sorted(times)
    # the scene written before the client subscribed reaches it too
    assert client.received.get("/plan/chunks"), sorted(client.received)


def test_advertised_channels_carry_the_logs_schemas(watched) -> None:
    client, session = watched
    logged = log_schemas(session.run_dir / "run.mcap")
    advertised = {c["topic"]: c for c in client.channels.values()}
    for topic in ("/uav/uav1/pose", "/uav/uav1/state", "/deposition/markers", "/events", "/tf"):
        assert topic in advertised, sorted(advertised)
    assert set(advertised) <= set(logged)
    for topic, c in advertised.items():
        name, schema_encoding, encoding, data = logged[topic]
        assert (c["schemaName"], c["schemaEncoding"], c["encoding"]) == (
            name, schema_encoding, encoding), topic
        sent = (base64.b64decode(c["schema"]) if schema_encoding == "protobuf"
                else c["schema"].encode())
        assert sent == data, topic
