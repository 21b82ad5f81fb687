"""A recorded run as a time-indexed model: the state of everything at any vehicle time t.

The console's replay mode and ``groundstation report`` both read a log through this model, so a
seek shows exactly what the live console showed at that moment: UAV rows, chunk statuses (from
``/chunks/lifecycle``), events, and the deposition markers laid down up to t. The state at t is a
:class:`~groundstation.run_state.RunState`, the same object a live run exposes, so a front
end cannot tell a replay from a live run.

Times are vehicle seconds (the log's time minus the run's epoch, recovered from the JSON messages
that carry their own ``t``).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..run_state import ChunkView, PreflightCheck, RunState, UavView, layer_progress
from .reader import LogContents, read_log

LINK_TIMEOUT = 1.0  # s: run.link_timeout's default, for a log that does not record its own
SOLVE_WINDOW = 40  # NMPC solves in the median shown per UAV
_LEVELS = {0: "info", 1: "debug", 2: "info", 3: "warning", 4: "error", 5: "fatal"}
# logs written before the /preflight topic existed said the checks only in words
_LEGACY_PREFLIGHT = re.compile(r"^(?P<uav>\S+) preflight (?P<check>.+?): (?P<result>pass|FAIL)"
                               r"\s*(?P<detail>.*)$")


@dataclass
class UavTrack:
    """Everything one UAV logged, as arrays sorted by time."""

    name: str
    state_t: np.ndarray
    position: np.ndarray  # (n, 3) measured body position
    tip: np.ndarray  # (n, 3) measured extruder tip
    ref_t: np.ndarray
    ref_position: np.ndarray  # (m, 3) UAV reference
    ref_tip: np.ndarray  # (m, 3) extruder tip reference
    ref_extrude: np.ndarray  # (m,) bool
    ref_chunk: np.ndarray  # (m,) int, -1 outside chunks
    ref_layer: np.ndarray  # (m,) int
    ref_leg: list[str]
    nmpc_t: np.ndarray
    solve_time: np.ndarray  # s
    status_t: np.ndarray
    status: list[dict]
    _layer_spans: dict[tuple[int, int], tuple[float, float]] | None = field(
        default=None, repr=False, compare=False)

    def within_layer(self, chunk: int, layer: int, t: float) -> float:
        """The fraction of ``layer`` of ``chunk`` this UAV had flown at ``t``: from the first to
        the last reference sample it logged for that layer (0 if it logged none)."""
        spans = self._layer_spans
        if spans is None:  # once per track: (chunk, layer) -> first and last reference time
            spans = {}
            for c, k, tr in zip(self.ref_chunk.tolist(), self.ref_layer.tolist(),
                                self.ref_t.tolist()):
                if c >= 0 and k >= 0:
                    first = spans.get((c, k), (tr, tr))[0]
                    spans[(c, k)] = (first, tr)
            self._layer_spans = spans
        start, end = spans.get((chunk, layer), (0.0, 0.0))
        return (t - start) / (end - start) if end > start else 0.0

    def measured_at(self, t: np.ndarray) -> np.ndarray:
        """Measured body position interpolated at times ``t`` (n, 3)."""
        return _interp3(self.state_t, self.position, t)

    def measured_tip_at(self, t: np.ndarray) -> np.ndarray:
        return _interp3(self.state_t, self.tip, t)

    def status_series(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(t, value) of one numeric status field, missing values as NaN."""
        values = np.array([_num(s.get(key)) for s in self.status], dtype=float)
        return self.status_t, values


@dataclass(frozen=True)
class LifecycleEvent:
    t: float
    chunk: int
    uav: str
    event: str  # assigned, started, interrupted, done, failed
    layer: int


@dataclass(frozen=True)
class ChunkInfo:
    """What the plan says about a chunk (or what the log lets us guess)."""

    id: int
    order: int
    volume_m3: float
    seed: bool
    depends_on: tuple[int, ...]
    layers: tuple[int, ...]  # world layer indices the chunk's references visit


@dataclass
class AxisWindow:
    """Reference vs measured UAV and extruder positions over a time window (Fig. 5)."""

    t: np.ndarray
    reference: np.ndarray
    measured: np.ndarray
    tip_reference: np.ndarray
    tip_measured: np.ndarray
    extrude: np.ndarray


@dataclass
class ReplayModel:
    """A whole log, indexed by time. Build it with :func:`open_replay` or :meth:`from_contents`."""

    path: Path
    complete: bool
    loss_note: str
    epoch_ns: int
    t_start: float
    t_end: float
    uavs: dict[str, UavTrack]
    lifecycle: list[LifecycleEvent]
    events: list[tuple[float, str, str]]  # (t, level, text)
    marker_t: np.ndarray  # (N,) time each marker was logged
    marker_xyz: np.ndarray  # (N, 3)
    marker_uav: np.ndarray  # (N,) index into uav_names
    marker_chunk: np.ndarray  # (N,) chunk being printed by that UAV then, -1 if none
    uav_names: list[str]
    chunks: dict[int, ChunkInfo]
    chunk_meshes: dict[int, tuple[np.ndarray, np.ndarray]]  # id -> (vertices, faces)
    plan_tree: dict | None
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    # (t, uav, checks) of every /preflight message, in time order
    preflight: list[tuple[float, str, list[PreflightCheck]]] = field(default_factory=list)
    link_timeout: float = LINK_TIMEOUT  # s: the mission's run.link_timeout, from the metadata

    # -- construction ----------------------------------------------------------------------------
    @classmethod
    def from_contents(cls, contents: LogContents, plan_doc: dict | None = None) -> ReplayModel:
        """Index a log read by :func:`read_log`; ``plan_doc`` is the run's plan.json if known."""
        return _build(contents, plan_doc)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    def clamp(self, t: float) -> float:
        return float(min(max(t, self.t_start), self.t_end))

    # -- seeking ---------------------------------------------------------------------------------
    def chunk_starts(self) -> list[tuple[float, int]]:
        """(t, chunk) of every ``started`` lifecycle event, in time order."""
        return [(e.t, e.chunk) for e in self.lifecycle if e.event == "started"]

    def next_chunk_start(self, t: float) -> float | None:
        later = [s for s, _ in self.chunk_starts() if s > t + 1e-6]
        return later[0] if later else None

    def previous_chunk_start(self, t: float) -> float | None:
        earlier = [s for s, _ in self.chunk_starts() if s < t - 1e-6]
        return earlier[-1] if earlier else None

    # -- state at a time -------------------------------------------------------------------------
    def markers_until(self, t: float) -> slice:
        """Slice of the marker arrays laid down at or before ``t``."""
        return slice(0, int(np.searchsorted(self.marker_t, t, side="right")))

    def state_at(self, t: float) -> RunState:
        """The run as the console saw it at vehicle time ``t``."""
        t = self.clamp(t)
        state = RunState(vehicle_time=t)
        chunk_views = self._chunks_at(t)
        state.chunks = chunk_views
        for name, track in self.uavs.items():
            state.uavs[name] = self._uav_at(track, t, chunk_views)
        state.events = [e for e in self.events if e[0] <= t][-500:]
        upto = self.markers_until(t)
        state.markers = upto.stop
        for i, name in enumerate(self.uav_names):
            pts = self.marker_xyz[upto][self.marker_uav[upto] == i]
            if len(pts):
                state.deposits.append((name, pts))
        state.preflight = self.preflight_at(t)
        state.phase = self._phase_at(t, chunk_views)
        state.error = next((text for te, level, text in reversed(state.events)
                            if level in ("error", "fatal")), "")
        return state

    def preflight_at(self, t: float) -> dict[str, list[PreflightCheck]]:
        """Preflight checks logged up to ``t``: UAV -> its latest checks (the /preflight topic;
        a log older than that topic has them in its event text only)."""
        if not self.preflight:
            return _legacy_preflight(e for e in self.events if e[0] <= t)
        out: dict[str, list[PreflightCheck]] = {}
        for te, uav, checks in self.preflight:
            if te <= t:
                out[uav] = list(checks)
        return out

    def window(self, uav: str, t0: float, t1: float) -> AxisWindow:
        """Reference vs measured positions of one UAV between ``t0`` and ``t1``."""
        track = self.uavs[uav]
        sel = (track.ref_t >= t0) & (track.ref_t <= t1)
        t = track.ref_t[sel]
        return AxisWindow(t=t, reference=track.ref_position[sel], measured=track.measured_at(t),
                          tip_reference=track.ref_tip[sel], tip_measured=track.measured_tip_at(t),
                          extrude=track.ref_extrude[sel])

    def _chunks_at(self, t: float) -> dict[int, ChunkView]:
        views = {cid: ChunkView(cid, c.order, c.volume_m3, c.seed, c.depends_on,
                                layers=len(c.layers)) for cid, c in self.chunks.items()}
        for e in self.lifecycle:
            if e.t > t:
                break
            v = views[e.chunk]
            if e.event in ("assigned", "started"):
                v.status, v.uav = "printing", e.uav
                v.layer = -1
                if e.event == "started":
                    # a fresh chunk starts at its first layer, a hand-over at the layer logged
                    layers = self.chunks[e.chunk].layers
                    v.layer = e.layer if e.layer > 0 else (layers[0] if layers else -1)
                    if v.start is None:
                        v.start = e.t
            elif e.event == "interrupted":
                v.status, v.uav = "interrupted", None
            elif e.event == "done":
                v.status, v.end = "done", e.t
            elif e.event == "failed":
                v.status = "failed"
        return views

    def _uav_at(self, track: UavTrack, t: float, chunks: dict[int, ChunkView]) -> UavView:
        view = UavView(track.name)
        i = int(np.searchsorted(track.state_t, t, side="right")) - 1
        if i < 0:
            view.link = "no data"
            return view
        view.heartbeat_age = float(t - track.state_t[i])
        view.link = "up" if view.heartbeat_age <= self.link_timeout else "lost"
        view.position = _xyz(track.position[i])
        s = int(np.searchsorted(track.status_t, t, side="right")) - 1
        if s >= 0:
            st = track.status[s]
            view.mode = str(st.get("mode", "UNKNOWN"))
            view.armed = bool(st.get("armed", False))
            view.battery = _num(st.get("battery"))
            view.voltage = _num(st.get("voltage"))
            view.material = _num(st.get("material"))
            view.state = str(st.get("state", "idle"))
        r = int(np.searchsorted(track.ref_t, t, side="right")) - 1
        if r >= 0:
            view.reference = _xyz(track.ref_position[r])
            measured = track.measured_at(track.ref_t[r:r + 1])[0]
            view.tracking_error = float(np.linalg.norm(measured - track.ref_position[r]))
            view.layer = int(track.ref_layer[r])
        n = int(np.searchsorted(track.nmpc_t, t, side="right"))
        if n > 0:
            recent = track.solve_time[max(0, n - SOLVE_WINDOW):n]
            view.solve_time_ms = 1e3 * float(np.median(recent))
        mine = [c for c in chunks.values() if c.status == "printing" and c.uav == track.name]
        if mine:
            chunk = mine[0]
            view.chunk = chunk.id
            layers = self.chunks[chunk.id].layers
            if view.layer not in layers:  # no print reference yet: the layer it starts at
                view.layer = chunk.layer
            chunk.layer = view.layer
            view.layers = len(layers)
            view.progress = layer_progress(view.layer, layers,
                                           track.within_layer(chunk.id, view.layer, t))
        return view

    def _phase_at(self, t: float, chunks: dict[int, ChunkView]) -> str:
        if t >= self.t_end and not self.complete:
            return "log ends"
        started = [e for e in self.lifecycle if e.t <= t]
        if not started:
            return "connecting"
        if chunks and all(c.status == "done" for c in chunks.values()):
            return "done" if t >= self.t_end else "landing"
        return "printing"


def open_replay(path: str | Path) -> ReplayModel:
    """Read a run log (complete or cut short) and index it for replay.

    The plan's BSP tree comes from a ``plan.json`` attachment, or from the run folder's
    ``plan/plan.json`` next to the log; without either the console lists chunks flat.
    """
    path = Path(path)
    contents = read_log(path)
    plan_doc = None
    raw = contents.attachments.get("plan.json")
    if raw is None:
        beside = path.parent / "plan" / "plan.json"
        if beside.is_file():
            raw = beside.read_bytes()
    if raw is not None:
        try:
            plan_doc = json.loads(raw)
        except (UnicodeDecodeError, json.JSONDecodeError):
            plan_doc = None
    return ReplayModel.from_contents(contents, plan_doc)


def _legacy_preflight(events: Iterable[tuple[float, str, str]]
                      ) -> dict[str, list[PreflightCheck]]:
    """The checks of a log written before the /preflight topic, from the runner's
    ``<uav> preflight <check>: pass|FAIL <detail>`` events (such logs are still replayed, e.g.
    the fixed log of the replay tests)."""
    out: dict[str, list[PreflightCheck]] = {}
    for _t, _level, text in events:
        m = _LEGACY_PREFLIGHT.match(text)
        if m:
            rows = out.setdefault(m["uav"], [])
            rows[:] = [r for r in rows if r.name != m["check"]]
            rows.append(PreflightCheck(m["check"], m["result"] == "pass", m["detail"].strip()))
    return out


# -- building --------------------------------------------------------------------------------------
def _build(contents: LogContents, plan_doc: dict | None) -> ReplayModel:
    if not contents.messages:
        raise LogError(f"{contents.path}: no messages could be read ({contents.loss_note()})")
    epoch = _epoch(contents)

    def vt(ns: int) -> float:
        return (ns - epoch) / 1e9

    per_uav: dict[str, dict[str, list]] = {}
    lifecycle: list[LifecycleEvent] = []
    events: list[tuple[float, str, str]] = []
    preflight: list[tuple[float, str, list[PreflightCheck]]] = []
    batches: list[tuple[float, str, np.ndarray]] = []
    meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for m in contents.messages:
        topic = m.topic
        if topic.startswith("/uav/"):
            _, _, name, kind = topic.split("/", 3)
            per_uav.setdefault(name, {}).setdefault(kind, []).append(m.payload)
        elif topic == "/chunks/lifecycle":
            p = m.payload
            lifecycle.append(LifecycleEvent(float(p["t"]), int(p["chunk"]), str(p["uav"]),
                                            str(p["event"]), int(p.get("layer", -1))))
        elif topic == "/preflight":
            p = m.payload
            preflight.append((float(p["t"]), str(p["uav"]), [
                PreflightCheck(str(c["check"]), bool(c["passed"]), str(c.get("detail", "")))
                for c in p.get("checks", ())]))
        elif topic == "/events":
            p = m.payload
            level = _LEVELS.get(int(p.level), "info")
            text = p.message if p.name in ("runner", "chunks", "") else f"{p.name}: {p.message}"
            events.append((vt(m.log_time_ns), level, text))
        elif topic == "/deposition/markers":
            for entity in m.payload.entities:
                parts = entity.id.split("/")
                uav = parts[1] if len(parts) >= 2 and parts[0] == "markers" else ""
                pts = np.array([[s.pose.position.x, s.pose.position.y, s.pose.position.z]
                                for s in entity.spheres], dtype=float).reshape(-1, 3)
                batches.append((vt(m.log_time_ns), uav, pts))
        elif topic == "/plan/chunks":
            for entity in m.payload.entities:
                if entity.id.startswith("chunk/") and entity.triangles:
                    tri = np.array([[p.x, p.y, p.z] for p in entity.triangles[0].points], float)
                    meshes[int(entity.id.split("/")[1])] = (
                        tri, np.arange(len(tri)).reshape(-1, 3))
    uavs = {name: _track(name, kinds) for name, kinds in sorted(per_uav.items())}
    for name in {b[1] for b in batches} | {e.uav for e in lifecycle}:
        if name and name not in uavs:
            uavs[name] = _track(name, {})
    names = sorted(uavs)
    lifecycle.sort(key=lambda e: e.t)
    chunks = _chunk_infos(plan_doc, lifecycle, uavs, meshes)
    lifecycle = [e for e in lifecycle if e.chunk in chunks]
    times = [vt(m.log_time_ns) for m in (contents.messages[0], contents.messages[-1])]
    m_t, m_xyz, m_uav, m_chunk = _markers(batches, names, lifecycle)
    return ReplayModel(
        path=contents.path, complete=contents.complete,
        loss_note=contents.loss_note() + ("" if contents.complete else
                                          f"; the log stops at vehicle time {times[1]:.1f} s"),
        epoch_ns=epoch, t_start=min(0.0, times[0]), t_end=max(times[1], 0.0), uavs=uavs,
        lifecycle=lifecycle, events=sorted(events, key=lambda e: e[0]), marker_t=m_t,
        marker_xyz=m_xyz, marker_uav=m_uav, marker_chunk=m_chunk, uav_names=names,
        chunks=chunks, chunk_meshes=meshes,
        plan_tree=plan_doc.get("tree") if isinstance(plan_doc, dict) else None,
        metadata=contents.metadata, preflight=sorted(preflight, key=lambda p: p[0]),
        link_timeout=_link_timeout(contents.metadata))


def _link_timeout(metadata: dict[str, dict[str, str]]) -> float:
    """The run's ``run.link_timeout`` (s) as its ``run`` metadata records it; the default for a
    log written before it did."""
    try:
        value = float(metadata.get("run", {}).get("link_timeout", LINK_TIMEOUT))
    except ValueError:
        return LINK_TIMEOUT
    return value if value > 0 else LINK_TIMEOUT


def _epoch(contents: LogContents) -> int:
    """The log time of vehicle time 0, from the first JSON message that carries its own t."""
    for m in contents.messages:
        if isinstance(m.payload, dict) and isinstance(m.payload.get("t"), int | float):
            return m.log_time_ns - int(round(float(m.payload["t"]) * 1e9))
    return contents.messages[0].log_time_ns


def _track(name: str, kinds: dict[str, list]) -> UavTrack:
    states = kinds.get("state", [])
    refs = kinds.get("reference", [])
    nmpc = kinds.get("nmpc", [])
    status = kinds.get("status", [])
    return UavTrack(
        name=name,
        state_t=np.array([s["t"] for s in states], float),
        position=_vec3([s["p"] for s in states]),
        tip=_vec3([s.get("tip", s["p"]) for s in states]),
        ref_t=np.array([r["t"] for r in refs], float),
        ref_position=_vec3([r["p"] for r in refs]),
        ref_tip=_vec3([r.get("tip", r["p"]) for r in refs]),
        ref_extrude=np.array([bool(r.get("extrude", False)) for r in refs], bool),
        ref_chunk=np.array([int(r.get("chunk", -1)) for r in refs], int),
        ref_layer=np.array([int(r.get("layer", -1)) for r in refs], int),
        ref_leg=[str(r.get("leg", "")) for r in refs],
        nmpc_t=np.array([n["t"] for n in nmpc], float),
        solve_time=np.array([_num(n.get("solve_time")) for n in nmpc], float),
        status_t=np.array([s["t"] for s in status], float),
        status=list(status),
    )


def _chunk_infos(plan_doc: dict | None, lifecycle: list[LifecycleEvent],
                 uavs: dict[str, UavTrack], meshes: dict) -> dict[int, ChunkInfo]:
    layers: dict[int, set[int]] = {}
    for track in uavs.values():
        for c, layer in zip(track.ref_chunk.tolist(), track.ref_layer.tolist()):
            if c >= 0 and layer >= 0:
                layers.setdefault(c, set()).add(layer)
    infos: dict[int, ChunkInfo] = {}
    planned = plan_doc.get("chunks", []) if isinstance(plan_doc, dict) else []
    for c in planned:
        try:
            cid = int(c["id"])
            infos[cid] = ChunkInfo(cid, int(c["order"]), float(c["volume_m3"]), bool(c["seed"]),
                                   tuple(int(d) for d in c.get("depends_on", ())),
                                   tuple(sorted(layers.get(cid, ()))))
        except (KeyError, TypeError, ValueError):
            continue
    seen = [e.chunk for e in lifecycle] + sorted(meshes) + sorted(layers)
    for cid in dict.fromkeys(seen):
        if cid not in infos:
            infos[cid] = ChunkInfo(cid, len(infos), float("nan"), False, (),
                                   tuple(sorted(layers.get(cid, ()))))
    return dict(sorted(infos.items(), key=lambda kv: kv[1].order))


def _markers(batches: list[tuple[float, str, np.ndarray]], names: list[str],
             lifecycle: list[LifecycleEvent]) -> tuple[np.ndarray, ...]:
    """Flatten marker batches, tagging each marker with its UAV and the chunk it belongs to."""
    batches = sorted(batches, key=lambda b: b[0])
    spans: dict[str, list[tuple[float, float, int]]] = {}
    open_: dict[tuple[str, int], float] = {}
    for e in lifecycle:
        if e.event == "started":
            open_[(e.uav, e.chunk)] = e.t
        elif e.event in ("done", "interrupted", "failed") and (e.uav, e.chunk) in open_:
            spans.setdefault(e.uav, []).append((open_.pop((e.uav, e.chunk)), e.t, e.chunk))
    for (uav, chunk), t0 in open_.items():
        spans.setdefault(uav, []).append((t0, float("inf"), chunk))
    ts, xyz, who, which = [], [], [], []
    for t, uav, pts in batches:
        chunk = -1
        for t0, t1, c in spans.get(uav, []):
            if t0 <= t <= t1 + 1.0:  # the last batch of a chunk is flushed just after "done"
                chunk = c
                break
        ts.append(np.full(len(pts), t))
        xyz.append(pts)
        who.append(np.full(len(pts), names.index(uav) if uav in names else -1))
        which.append(np.full(len(pts), chunk))
    if not xyz:
        return np.zeros(0), np.zeros((0, 3)), np.zeros(0, int), np.zeros(0, int)
    return (np.concatenate(ts), np.vstack(xyz), np.concatenate(who).astype(int),
            np.concatenate(which).astype(int))


def _vec3(rows: list) -> np.ndarray:
    return np.asarray(rows, dtype=float).reshape(-1, 3)


def _interp3(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    if len(t_src) == 0:
        return np.full((len(t), 3), np.nan)
    return np.stack([np.interp(t, t_src, values[:, k]) for k in range(3)], axis=1)


def _num(x: object) -> float:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else float("nan")


def _xyz(p: np.ndarray) -> tuple[float, float, float]:
    """A position as the views keep it: three plain floats (ENU, m)."""
    return float(p[0]), float(p[1]), float(p[2])
