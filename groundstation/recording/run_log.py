"""The run's log: every topic we record, named and typed in one place.

Times are the vehicles' clock (seconds) plus a fixed epoch chosen when the run starts, so that
Foxglove shows wall-clock-like dates while every message keeps the simulation time base.
Topics (``{uav}`` is the UAV's name):

=============================  ==========================  ==================================
topic                          schema                      content
=============================  ==========================  ==================================
/uav/{uav}/pose                foxglove.PoseInFrame        body pose from mocap odometry
/tf                            foxglove.FrameTransform     world -> {uav} (control rate)
/uav/{uav}/state               aerial_print.UavState       t, p, v, roll, pitch, yaw, tip
/uav/{uav}/reference           aerial_print.Reference      UAV and tip reference, extrude flag
/uav/{uav}/setpoint            aerial_print.Setpoint       T, roll, pitch; MAVLink angles
/uav/{uav}/nmpc                aerial_print.NmpcStats      iterations, status, solve time
/uav/{uav}/status              aerial_print.UavStatus      mode, armed, battery, extruder
/deposition/markers            foxglove.SceneUpdate        new markers (spheres), batched
/deposition/cloud              foxglove.PointCloud         every marker so far, low rate
/plan/chunks                   foxglove.SceneUpdate        chunk meshes coloured by status
/plan/toolpaths                foxglove.SceneUpdate        tool paths per chunk
/chunks/lifecycle              aerial_print.ChunkEvent     assigned, started, layer, done...
/preflight                     aerial_print.Preflight      one UAV's checks before arming
/events                        foxglove.Log                lifecycle, STATUSTEXT, warnings
=============================  ==========================  ==================================
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..run_state import PreflightCheck
from . import foxglove as fx
from .mcap_writer import McapRecorder

if TYPE_CHECKING:
    from .live import LiveView

UAV_STATE = "aerial_print.UavState"
REFERENCE = "aerial_print.Reference"
SETPOINT = "aerial_print.Setpoint"
NMPC_STATS = "aerial_print.NmpcStats"
UAV_STATUS = "aerial_print.UavStatus"
CHUNK_EVENT = "aerial_print.ChunkEvent"
PREFLIGHT = "aerial_print.Preflight"


def _obj(**props: str) -> dict:
    return {"type": "object", "properties": {k: {"type": v} for k, v in props.items()}}


SCHEMAS = {
    UAV_STATE: _obj(t="number", p="array", v="array", roll="number", pitch="number",
                    yaw="number", tip="array"),
    REFERENCE: _obj(t="number", p="array", v="array", tip="array", extrude="boolean",
                    layer="integer", chunk="integer", leg="string"),
    SETPOINT: _obj(t="number", thrust="number", roll="number", pitch="number",
                   thrust_normalised="number"),
    NMPC_STATS: _obj(t="number", iterations="integer", status="string", solve_time="number",
                     residual="number", cost="number", disturbance="array", cpu_time="number"),
    UAV_STATUS: _obj(t="number", mode="string", armed="boolean", battery="number",
                     voltage="number", extruder="string", material="number", state="string"),
    CHUNK_EVENT: _obj(t="number", chunk="integer", uav="string", event="string",
                      layer="integer"),
    # checks: [{"check": name, "passed": bool, "detail": text}], in the order they were taken
    PREFLIGHT: _obj(t="number", uav="string", checks="array"),
}


class RunLog:
    """Typed writers over one :class:`McapRecorder`."""

    def __init__(self, path: Path, *, flush_interval: float = 1.0, chunk_size: int = 262144,
                 compression: str = "zstd", epoch_ns: int | None = None,
                 live: LiveView | None = None) -> None:
        self.recorder = McapRecorder(path, flush_interval=flush_interval, chunk_size=chunk_size,
                                     compression=compression, live=live)
        self.epoch_ns = time.time_ns() if epoch_ns is None else epoch_ns
        self.path = Path(path)

    def ns(self, t: float) -> int:
        """Vehicle time (s) to log time (ns)."""
        return self.epoch_ns + int(round(t * 1e9))

    def _json(self, topic: str, schema: str, t: float, payload: dict) -> None:
        self.recorder.write_json(topic, schema, payload, self.ns(t), SCHEMAS[schema])

    # -- per UAV ---------------------------------------------------------------------------------
    def odometry(self, uav: str, t: float, p: np.ndarray, v: np.ndarray, q_wxyz: np.ndarray,
                 roll: float, pitch: float, yaw: float, tip: np.ndarray) -> None:
        ns = self.ns(t)
        self.recorder.write_proto(f"/uav/{uav}/pose", fx.pose_in_frame(ns, p, q_wxyz), ns)
        # formatted directly: this runs for every odometry sample (1-2 kHz in a sped-up run)
        px, py, pz = p.tolist()
        vx, vy, vz = v.tolist()
        tx, ty, tz = tip.tolist()
        data = (f'{{"t":{t!r},"p":[{px:.6f},{py:.6f},{pz:.6f}],"v":[{vx:.6f},{vy:.6f},{vz:.6f}],'
                f'"roll":{roll!r},"pitch":{pitch!r},"yaw":{yaw!r},'
                f'"tip":[{tx:.6f},{ty:.6f},{tz:.6f}]}}')
        self.recorder.write_json_text(f"/uav/{uav}/state", UAV_STATE, data, ns,
                                      SCHEMAS[UAV_STATE])

    def transform(self, uav: str, t: float, p: np.ndarray, q_wxyz: np.ndarray) -> None:
        ns = self.ns(t)
        self.recorder.write_proto("/tf", fx.frame_transform(ns, uav, p, q_wxyz), ns)

    def reference(self, uav: str, t: float, p: np.ndarray, v: np.ndarray, tip: np.ndarray,
                  extrude: bool, layer: int, chunk: int | None, leg: str) -> None:
        self._json(f"/uav/{uav}/reference", REFERENCE, t, {
            "t": t, "p": _r(p), "v": _r(v), "tip": _r(tip), "extrude": bool(extrude),
            "layer": int(layer), "chunk": -1 if chunk is None else int(chunk), "leg": leg})

    def setpoint(self, uav: str, t: float, thrust: float, roll: float, pitch: float,
                 thrust_normalised: float) -> None:
        self._json(f"/uav/{uav}/setpoint", SETPOINT, t, {
            "t": t, "thrust": thrust, "roll": roll, "pitch": pitch,
            "thrust_normalised": thrust_normalised})

    def nmpc(self, uav: str, t: float, iterations: int, status: str, solve_time: float,
             residual: float, cost: float, disturbance: np.ndarray | None = None,
             cpu_time: float = float("nan")) -> None:
        """One solve's statistics and the disturbance estimate (ENU, m/s^2) it predicted with;
        ``solve_time`` is wall time, ``cpu_time`` the solving thread's CPU time (s): wall well
        above CPU means the solve waited for the core, not that it was slow."""
        payload = {"t": t, "iterations": int(iterations), "status": status,
                   "solve_time": solve_time, "residual": residual, "cost": cost,
                   "cpu_time": cpu_time}
        if disturbance is not None:
            payload["disturbance"] = _r(disturbance)
        self._json(f"/uav/{uav}/nmpc", NMPC_STATS, t, payload)

    def status(self, uav: str, t: float, **fields: object) -> None:
        self._json(f"/uav/{uav}/status", UAV_STATUS, t, {"t": t, **fields})

    # -- shared ----------------------------------------------------------------------------------
    def markers(self, t: float, entity: str, centres: np.ndarray, radius: float,
                colour_index: int) -> None:
        ns = self.ns(t)
        msg = fx.spheres(ns, entity, centres, radius, fx.color(colour_index))
        self.recorder.write_proto("/deposition/markers", msg, ns)

    def cloud(self, t: float, points: np.ndarray) -> None:
        ns = self.ns(t)
        self.recorder.write_proto("/deposition/cloud", fx.point_cloud(ns, points), ns)

    def chunk_mesh(self, t: float, chunk_id: int, vertices: np.ndarray, faces: np.ndarray,
                   colour_index: int, alpha: float = 0.35) -> None:
        ns = self.ns(t)
        msg = fx.triangle_mesh(ns, f"chunk/{chunk_id}", vertices, faces,
                               fx.color(colour_index, alpha))
        self.recorder.write_proto("/plan/chunks", msg, ns)

    def toolpath(self, t: float, chunk_id: int, segments: np.ndarray, colour_index: int) -> None:
        """Extruding moves of a chunk as point pairs (2k, 3)."""
        ns = self.ns(t)
        msg = fx.line_strip(ns, f"toolpath/{chunk_id}", segments, fx.color(colour_index, 0.8),
                            thickness=0.004, segments=True)
        self.recorder.write_proto("/plan/toolpaths", msg, ns)

    def chunk_event(self, t: float, chunk: int, uav: str, event: str, layer: int = -1) -> None:
        self._json("/chunks/lifecycle", CHUNK_EVENT, t, {
            "t": t, "chunk": int(chunk), "uav": uav, "event": event, "layer": int(layer)})
        self.event(t, "info", "chunks", f"chunk {chunk}: {event} ({uav}"
                   + (f", layer {layer})" if layer >= 0 else ")"))

    def preflight(self, t: float, uav: str, checks: list[PreflightCheck]) -> None:
        """One UAV's preflight checks, structured: replay and the console read them back
        as they were taken, not from the event text."""
        self._json("/preflight", PREFLIGHT, t, {"t": t, "uav": uav, "checks": [
            {"check": c.name, "passed": bool(c.passed), "detail": c.detail} for c in checks]})

    def event(self, t: float, level: str, source: str, message: str) -> None:
        ns = self.ns(t)
        self.recorder.write_proto("/events", fx.log(ns, level, source, message), ns)

    def close(self) -> None:
        self.recorder.close()


def _r(v: np.ndarray) -> list[float]:
    return [round(float(x), 6) for x in v]
