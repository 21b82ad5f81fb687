"""A live, read-only picture of a run for front ends (progress bars, the Textual console).

The runner updates it; front ends poll it at their own redraw rate. It holds plain values only,
so a front end never reaches into links, pilots or the allocator. It sits at the top of the
package, outside ``fleet`` and ``recording``, because both build it (the runner live, the replay
from a log) and neither may import the other's side of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple


class PreflightCheck(NamedTuple):
    """One preflight check of one UAV, as the runner took it and the log keeps it (a tuple,
    so that ``name, passed, detail = check`` reads it as well)."""

    name: str
    passed: bool
    detail: str


def layer_progress(layer: int, layers: list[int] | tuple[int, ...], within: float = 0.0) -> float:
    """A UAV's progress through its chunk, one unit live and in replay: layers of the chunk, as
    a fraction of them: those printed before ``layer`` plus ``within`` (the fraction of the
    current layer's time flown, 0..1). 0 before the print reaches one of its layers."""
    if layer not in layers:
        return 0.0
    return (layers.index(layer) + min(max(within, 0.0), 1.0)) / len(layers)


@dataclass
class UavView:
    name: str
    state: str = "idle"
    link: str = "connecting"
    heartbeat_age: float = float("nan")
    mode: str = "UNKNOWN"
    armed: bool = False
    battery: float = float("nan")
    voltage: float = float("nan")
    material: float = float("nan")
    chunk: int | None = None
    layer: int = -1
    layers: int = 0
    progress: float = 0.0
    tracking_error: float = float("nan")
    solve_time_ms: float = float("nan")
    position: tuple[float, float, float] | None = None
    reference: tuple[float, float, float] | None = None  # body reference now (console plots)
    paused: bool = False


@dataclass
class ChunkView:
    id: int
    order: int
    volume_m3: float
    seed: bool
    depends_on: tuple[int, ...]
    layers: int = 0
    status: str = "pending"  # pending, printing, interrupted, done, failed
    uav: str | None = None
    layer: int = -1
    start: float | None = None
    end: float | None = None


@dataclass
class RunState:
    phase: str = "starting"  # starting, planning, slicing, connecting, printing, landing, done
    vehicle_time: float = 0.0
    uavs: dict[str, UavView] = field(default_factory=dict)
    chunks: dict[int, ChunkView] = field(default_factory=dict)
    events: list[tuple[float, str, str]] = field(default_factory=list)  # (t, level, text)
    # the preflight checks each UAV took before arming, as taken (live) or logged (replay)
    preflight: dict[str, list[PreflightCheck]] = field(default_factory=dict)
    markers: int = 0
    # marker centres so far, batches of (uav, (k, 3) array): the console's deposition view
    deposits: list[tuple[str, Any]] = field(default_factory=list)
    error: str = ""

    def add_event(self, t: float, level: str, text: str) -> None:
        self.events.append((t, level, text))
        del self.events[:-500]

    @property
    def chunks_done(self) -> int:
        return sum(1 for c in self.chunks.values() if c.status == "done")
