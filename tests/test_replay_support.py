"""A deterministic recorded mission for the replay, console and report tests (no tests here).

The log is written through the real ``RunLog`` the runner uses: two UAVs print four box chunks of
two layers each (two seeds on the floor, two on top), one chunk is interrupted for a low battery
and finished by the other UAV. Measured positions lag and wobble around the reference the way a
real NMPC track does, markers are dropped at the measured tip while extruding. ``Truth`` keeps
what was scripted so tests compare the replay with the script, not with constants.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.recording.run_log import RunLog
from groundstation.run_state import PreflightCheck

RATE = 10.0  # Hz of odometry and control in the synthetic log
L_EX = 0.5
LAYER_H = 0.05
TIP_SPEED = 0.2
TRANSIT_SPEED = 0.5
EPOCH_NS = 1_700_000_000 * 10**9
UAVS = {"uav1": np.array([-1.0, -1.0, 0.0]), "uav2": np.array([1.0, -1.0, 0.0])}
# id -> (lo, hi, world layers, depends_on)
CHUNKS = {
    0: ((-0.4, -0.2, 0.0), (0.0, 0.2, 0.1), (0, 1), ()),
    1: ((0.0, -0.2, 0.0), (0.4, 0.2, 0.1), (0, 1), ()),
    2: ((-0.4, -0.2, 0.1), (0.0, 0.2, 0.2), (2, 3), (0,)),
    3: ((0.0, -0.2, 0.1), (0.4, 0.2, 0.2), (2, 3), (1,)),
}
TREE = {"plane": 0, "left": {"plane": 1, "left": {"chunk": 0}, "right": {"chunk": 1}},
        "right": {"plane": 1, "left": {"chunk": 2}, "right": {"chunk": 3}}}


@dataclass
class Truth:
    """What the script did, for the tests to compare against."""

    starts: dict[int, list[float]] = field(default_factory=dict)  # chunk -> started times
    ends: dict[int, float] = field(default_factory=dict)  # chunk -> done time
    interrupted: dict[int, float] = field(default_factory=dict)
    marker_times: list[float] = field(default_factory=list)  # log time of every marker
    marker_uav: list[str] = field(default_factory=list)
    t_end: float = 0.0
    killed_at: float = 0.0  # vehicle time of the last flush before the copy was taken


def box_mesh(lo: tuple, hi: tuple) -> tuple[np.ndarray, np.ndarray]:
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], float)
    f = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])
    return v, f


def plan_doc() -> dict:
    chunks = []
    for order, (cid, (lo, hi, _layers, deps)) in enumerate(CHUNKS.items()):
        vol = float(np.prod(np.subtract(hi, lo)))
        chunks.append({"id": cid, "mesh": f"chunks/chunk_{cid}.stl", "volume_m3": vol,
                       "seed": not deps, "positive_faces": 1, "order": order,
                       "depends_on": list(deps), "bounds": [list(lo), list(hi)]})
    return {"version": 1, "mission": "replay_fixture", "settings_hash": "x",
            "planes": [{"id": 0, "normal": [0, 0, 1], "origin": [0, 0, 0.1]},
                       {"id": 1, "normal": [1, 0, 0], "origin": [0, 0, 0]}],
            "chunks": chunks, "order": list(CHUNKS), "tree": TREE}


class _Uav:
    """One scripted vehicle: its reference path is built leg by leg and logged as it flies."""

    def __init__(self, name: str, index: int, log: RunLog, truth: Truth) -> None:
        self.name, self.index, self.log, self.truth = name, index, log, truth
        self.p = UAVS[name].copy()
        self.battery, self.material = 0.95, 1.0
        self.armed, self.mode, self.leg = False, "POSCTL", "idle"
        self.pending: list[np.ndarray] = []
        self.batch = 0
        self.last_marker_t = -1e9
        self.last_batch_t = 0.0
        self.last_status_t = -1e9

    def wobble(self, t: float) -> np.ndarray:
        ph = 1.3 * self.index
        return np.array([0.012 * np.sin(2.1 * t + ph), 0.010 * np.cos(1.7 * t + ph),
                         0.006 * np.sin(3.1 * t)])

    def step(self, t: float, ref: np.ndarray, vel: np.ndarray, extrude: bool, layer: int,
             chunk: int | None) -> None:
        measured = ref - 0.15 * vel + self.wobble(t)
        tilt = np.array([0.03 * np.sin(2.1 * t), 0.03 * np.cos(1.9 * t), 0.0])
        tip = measured - [0, 0, L_EX] + tilt
        log = self.log
        log.odometry(self.name, t, measured, vel, np.array([1.0, 0, 0, 0]), 0.01, -0.01, 0.0, tip)
        log.reference(self.name, t, ref, vel, ref - [0, 0, L_EX], extrude, layer, chunk, self.leg)
        log.nmpc(self.name, t, 12 + self.index, "converged", 4e-4 + 1e-4 * np.sin(t), 1e-6, 0.1)
        if self.armed:
            self.battery -= 1.0 / (RATE * 700.0)
        if extrude:
            self.material -= 1.0 / (RATE * 200.0)
            if t - self.last_marker_t >= 0.1 - 1e-9:
                self.pending.append(tip - [0, 0, 0.1])
                self.last_marker_t = t
        if t - self.last_batch_t >= 0.5 - 1e-9:
            self.flush_markers(t)
        if t - self.last_status_t >= 0.5 - 1e-9:
            log.status(self.name, t, mode=self.mode, armed=self.armed, battery=self.battery,
                       voltage=14.0 + 2.8 * self.battery, extruder="on" if extrude else "off",
                       material=self.material, state=self.leg)
            self.last_status_t = t
        self.p = ref

    def flush_markers(self, t: float) -> None:
        if self.pending:
            self.batch += 1
            self.log.markers(t, f"markers/{self.name}/{self.batch}", np.array(self.pending),
                             0.003, self.index)
            self.truth.marker_times += [t] * len(self.pending)
            self.truth.marker_uav += [self.name] * len(self.pending)
            self.pending = []
        self.last_batch_t = t


def _line(a: np.ndarray, b: np.ndarray, speed: float) -> list[tuple[np.ndarray, np.ndarray]]:
    n = max(1, int(np.ceil(np.linalg.norm(b - a) / speed * RATE)))
    vel = (b - a) / (n / RATE)
    return [(a + (b - a) * (k + 1) / n, vel) for k in range(n)]


def _perimeter(lo: tuple, hi: tuple, z_tip: float) -> list[np.ndarray]:
    (x0, y0, _), (x1, y1, _) = lo, hi
    m = 0.05  # half a bead inside the chunk
    pts = [(x0 + m, y0 + m), (x1 - m, y0 + m), (x1 - m, y1 - m), (x0 + m, y1 - m), (x0 + m, y0 + m)]
    return [np.array([x, y, z_tip + L_EX]) for x, y in pts]


class _Script:
    """Runs the UAVs' legs on one clock; only one UAV moves at a time (the paper's rule)."""

    def __init__(self, log: RunLog, truth: Truth) -> None:
        self.log, self.truth, self.t = log, truth, 0.0
        self.uavs = {n: _Uav(n, i, log, truth) for i, n in enumerate(UAVS)}
        self.flush_every = 5.0
        self.last_flush = 0.0
        self.kill_hook = None

    def tick(self, mover: _Uav, ref: np.ndarray, vel: np.ndarray, extrude: bool = False,
             layer: int = -1, chunk: int | None = None) -> None:
        self.t = round(self.t + 1.0 / RATE, 6)
        mover.step(self.t, ref, vel, extrude, layer, chunk)
        for other in self.uavs.values():
            if other is not mover:
                other.step(self.t, other.p, np.zeros(3), False, -1, None)
        if self.t - self.last_flush >= self.flush_every:
            self.log.recorder.flush()
            self.last_flush = self.t
            if self.kill_hook is not None:
                self.kill_hook(self.t)

    def hover(self, u: _Uav, seconds: float) -> None:
        for _ in range(int(seconds * RATE)):
            self.tick(u, u.p, np.zeros(3))

    def fly(self, u: _Uav, target: np.ndarray, speed: float = TRANSIT_SPEED, **kw: object) -> None:
        for p, v in _line(u.p, np.asarray(target, float), speed):
            self.tick(u, p, v, **kw)

    def take_off(self, u: _Uav) -> None:
        u.armed, u.mode, u.leg = True, "OFFBOARD", "takeoff"
        self.log.event(self.t, "info", u.name, "take-off")
        self.fly(u, u.p + [0, 0, 1.0])

    def print_chunk(self, u: _Uav, cid: int, layers: tuple[int, ...], stop_after: int | None
                    ) -> None:
        lo, hi, _all, _deps = CHUNKS[cid]
        self.log.chunk_event(self.t, cid, u.name, "assigned", layers[0])
        if u.mode != "OFFBOARD":
            self.take_off(u)
        u.leg = "transit"
        start = _perimeter(lo, hi, layers[0] * LAYER_H + LAYER_H / 2)[0]
        self.fly(u, [u.p[0], u.p[1], 1.6])
        self.fly(u, [start[0], start[1], 1.6])
        self.fly(u, start)
        self.log.chunk_event(self.t, cid, u.name, "started", layers[0])
        self.truth.starts.setdefault(cid, []).append(self.t)
        u.leg = "print"
        for k, layer in enumerate(layers):
            corners = _perimeter(lo, hi, layer * LAYER_H + LAYER_H / 2)
            self.fly(u, corners[0], TIP_SPEED, layer=layer, chunk=cid)
            for a, b in zip(corners[:-1], corners[1:]):
                for p, v in _line(a, b, TIP_SPEED):
                    self.tick(u, p, v, extrude=True, layer=layer, chunk=cid)
            if stop_after is not None and k + 1 == stop_after:
                u.flush_markers(self.t)
                self.log.event(self.t, "warning", "runner",
                               f"{u.name}: battery low, chunk {cid} stops at the end of the "
                               "current layer")
                self.log.chunk_event(self.t, cid, u.name, "interrupted", layers[k + 1])
                self.truth.interrupted[cid] = self.t
                break
        else:
            u.flush_markers(self.t)
            self.log.chunk_event(self.t, cid, u.name, "done")
            self.truth.ends[cid] = self.t
        u.leg = "transit"
        self.fly(u, [u.p[0], u.p[1], 1.6])
        base = UAVS[u.name]
        self.fly(u, [base[0], base[1], 1.6])
        self.fly(u, base + [0, 0, 1.0])

    def land(self, u: _Uav) -> None:
        u.leg = "land"
        self.fly(u, UAVS[u.name] + [0, 0, 0.0])
        u.armed, u.mode, u.leg = False, "POSCTL", "idle"
        self.log.event(self.t, "info", u.name, "landed")


def write_fixture_log(path: Path, killed_copy: Path | None = None, kill_after: float = 60.0
                      ) -> Truth:
    """Write the scripted mission to ``path``; optionally copy it mid-run as a killed writer."""
    truth = Truth()
    log = RunLog(path, flush_interval=1e9, chunk_size=65536, epoch_ns=EPOCH_NS)
    log.recorder.attach("plan.json", "application/json", json.dumps(plan_doc()).encode())
    log.recorder.metadata("run", {"mission": "replay_fixture"})
    for cid, (lo, hi, _layers, _deps) in CHUNKS.items():
        v, f = box_mesh(lo, hi)
        log.chunk_mesh(0.0, cid, v, f, cid)
    s = _Script(log, truth)
    if killed_copy is not None:
        def hook(t: float) -> None:
            if killed_copy is not None and t >= kill_after and not killed_copy.exists():
                truth.killed_at = t
                for u in s.uavs.values():  # write a little more that never gets flushed
                    log.status(u.name, t + 0.05, mode="OFFBOARD", armed=True, battery=0.5)
                shutil.copyfile(path, killed_copy)
        s.kill_hook = hook
    u1, u2 = s.uavs["uav1"], s.uavs["uav2"]
    log.event(0.0, "info", "runner", "connected to 2 UAV(s)")
    for u in (u1, u2):  # as the runner logs them: the topic, and in words for the operator
        checks = [PreflightCheck(check, True, detail) for check, detail in (
            ("odometry", ""), ("battery", "95%"), ("on its base", "0.00 m from the pad"),
            ("level", "roll 0.01 pitch -0.01 rad"))]
        log.preflight(0.5, u.name, checks)
        for check, _, detail in checks:
            log.event(0.5, "info", "runner", f"{u.name} preflight {check}: pass {detail}")
    s.hover(u1, 1.0)
    s.print_chunk(u1, 0, (0, 1), None)
    s.print_chunk(u2, 1, (0, 1), None)
    log.event(s.t, "warning", "uav1", "STATUSTEXT: battery 48%, plan a landing")
    s.print_chunk(u1, 2, (2, 3), stop_after=1)
    s.land(u1)
    s.print_chunk(u2, 2, (3,), None)
    s.print_chunk(u2, 3, (2, 3), None)
    s.land(u2)
    log.event(s.t, "info", "runner", "all chunks printed")
    truth.t_end = s.t
    log.close()
    return truth
