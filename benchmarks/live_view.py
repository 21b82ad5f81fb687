"""Cost per logged message of the run log, with and without the live Foxglove view, and of the
SDK's own MCAP writer, to decide who writes run.mcap (recording/live.py says why).

Writes a pose (foxglove.PoseInFrame, the hottest topic) N times through each path and prints
microseconds per message. Run: ``.venv/bin/python benchmarks/live_view.py``.
"""

from __future__ import annotations

import asyncio
import json
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

N = 20000


def per_message(fn, n: int = N) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - t0) / n * 1e6


def recorder_only(d: Path) -> float:
    from groundstation.recording.run_log import RunLog

    log = RunLog(d / "a.mcap")
    p, q = np.zeros(3), np.array([1.0, 0, 0, 0])
    us = per_message(lambda i: log.transform("uav1", i * 1e-3, p, q))
    log.close()
    return us


def recorder_live(d: Path, client: bool) -> float:
    from groundstation.recording.live import LiveView
    from groundstation.recording.run_log import RunLog

    view = LiveView(port=0)
    log = RunLog(d / "b.mcap", live=view)
    p, q = np.zeros(3), np.array([1.0, 0, 0, 0])
    log.transform("uav1", 0.0, p, q)
    stop = threading.Event()
    if client:
        ready = threading.Event()
        threading.Thread(target=lambda: asyncio.run(_drain(view.url, ready, stop)),
                         daemon=True).start()
        ready.wait(10)
        time.sleep(0.5)
    us = per_message(lambda i: log.transform("uav1", i * 1e-3, p, q))
    stop.set()
    log.close()
    view.stop()
    return us


async def _drain(url: str, ready: threading.Event, stop: threading.Event) -> None:
    import websockets

    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        while not stop.is_set():
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    subs = [{"id": c["id"], "channelId": c["id"]} for c in msg["channels"]]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    ready.set()


def sdk_writer(d: Path) -> float:
    import foxglove
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from mcap_protobuf.schema import build_file_descriptor_set

    from groundstation.recording import foxglove as fx

    ctx = foxglove.Context()
    writer = foxglove.open_mcap(d / "c.mcap", context=ctx)
    schema = foxglove.Schema(name="foxglove.FrameTransform", encoding="protobuf",
                             data=build_file_descriptor_set(FrameTransform).SerializeToString())
    channel = foxglove.Channel("/tf", schema=schema, message_encoding="protobuf", context=ctx)
    p, q = np.zeros(3), np.array([1.0, 0, 0, 0])

    def write(i: int) -> None:
        ns = int(i * 1e6)
        channel.log(fx.frame_transform(ns, "uav1", p, q).SerializeToString(), log_time=ns)

    us = per_message(write)
    writer.close()
    return us


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        rows = [("our recorder (run.mcap as today)", recorder_only(d)),
                ("our recorder + live view, no client", recorder_live(d, client=False)),
                ("our recorder + live view, one subscribed client", recorder_live(d, True)),
                ("SDK's MCAP writer alone (message built the same way)", sdk_writer(d))]
    for name, us in rows:
        print(f"{us:8.1f} us/message  {name}")


if __name__ == "__main__":
    main()
