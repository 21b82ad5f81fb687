"""Tracking measured offline: the emulator's plant, the estimator and the NMPC in lockstep.

``python benchmarks/disturbance.py [MISSION] [--chunk K] [--seconds S] [--variants a,b]``
flies one chunk's real print path (sliced from the mission, plan cached under ``runs/plans``)
on one emulated vehicle (``sitl_emulator.vehicle.EmulatedVehicle``: rigid body, inner attitude
loops, motor lag, wind gusts, mass and drag mismatch, motion capture with noise and latency), with
no network and no wall clock: each odometry sample reaches the controller after the mocap latency
plus ``--latency``, its setpoint reaches the vehicle ``--latency`` later. The controller runs on
the odometry clock exactly as ``fleet/pilot.py`` does. Prints one JSON line per variant: the
extruder-tip p95 error per axis while extruding (measured tip against tip reference, as the
summary reports it), the solve time, the control rate and horizon.

Why offline: a mission through MAVLink on a loaded machine mixes controller quality with the
machine's hiccups; this isolates the controller and is deterministic for a seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections import deque
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # never let this folder shadow a standard module

import numpy as np  # noqa: E402

from groundstation.control import NmpcController  # noqa: E402
from groundstation.control.presets import make_estimator  # noqa: E402
from groundstation.fleet.link import frames  # noqa: E402
from groundstation.fleet.link.emulator_process import emulator_config  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.session import prepare  # noqa: E402
from sitl_emulator.autopilot import Result  # noqa: E402
from sitl_emulator.config import config_from_dict  # noqa: E402
from sitl_emulator.vehicle import EmulatedVehicle  # noqa: E402

# named variants: changes to [nmpc] and [run].control_rate
VARIANTS: dict[str, dict] = {
    "paper": {"preset": "paper"},
    "integrator_2.5_per_s": {"disturbance_bandwidth": 2.5},
    "kalman": {"estimator": "kalman"},
    "kalman_ff": {"estimator": "kalman", "feedforward": True},
    "kalman_ff_delay": {"estimator": "kalman", "feedforward": True, "delay": "auto"},
    "oracle": {"oracle": True},
    "oracle_ff": {"oracle": True, "feedforward": True},
    "kalman_tip": {"estimator": "kalman", "tip_length": "auto"},
    "kalman_ff_tip": {"estimator": "kalman", "feedforward": True, "tip_length": "auto"},
    "kalman_ff_tip_delay": {"estimator": "kalman", "feedforward": True, "tip_length": "auto",
                            "delay": "auto"},
    "oracle_ff_tip": {"oracle": True, "feedforward": True, "tip_length": "auto"},
    "kalman_ff_delay_N20": {"estimator": "kalman", "feedforward": True, "delay": "auto",
                            "horizon": 20},
}


def fly(mission: object, path: object, nmpc: dict, control_rate: float, latency: float,
        seconds: float | None, seed: int = 0) -> dict:
    """One closed-loop flight of ``path``; returns the tip error statistics."""
    changes = dict(nmpc)
    oracle = changes.pop("oracle", False)  # the true disturbance instead of an estimate
    mocap_latency = mission.sitl.mocap_latency
    if changes.get("delay") == "auto":  # capture to acting: mocap, down and up the link
        changes["delay"] = mocap_latency + 2.0 * latency
    if changes.get("tip_length") == "auto":
        changes["tip_length"] = mission.extruder.length
    settings = dataclasses.replace(mission.nmpc, **changes)
    sitl = dataclasses.replace(mission.sitl, seed=seed)
    cfg = config_from_dict(emulator_config(dataclasses.replace(mission, sitl=sitl)))
    v = EmulatedVehicle(cfg, 0)
    controller = NmpcController(settings)
    controller.warm_up()
    estimator = make_estimator(settings)
    observe = getattr(estimator, "observe", None)
    hover = v.config.hover_thrust
    g = settings.gravity
    l_ex = mission.extruder.length
    # airborne at the path's start, level, in offboard, motors at hover
    ap = v.autopilot
    start = path.sample(np.array([0.0]))[0][0]
    assert ap.arm() is Result.ACCEPTED
    yaw = 0.0
    q0 = frames.ned_frd_to_enu_flu(frames.euler_ned_to_quat(*frames.attitude_setpoint_ned(
        0.0, 0.0, yaw)))
    ap.offboard_setpoint(tuple(q0), None, hover)
    ap.set_mode(ap.mode.__class__.OFFBOARD)
    v.plant.place(tuple(start), tuple(q0))
    v.plant.thrust = v.plant.p.nominal_weight
    dt = 1.0 / cfg.physics_rate
    period = 1.0 / control_rate
    duration = path.duration if seconds is None else min(seconds, path.duration)
    down: deque = deque()  # (arrival time, sample)
    up: deque = deque()  # (arrival time, attitude quaternion, normalised thrust)
    next_control = None
    errors, solve, d_err = [], [], []
    last_t = -1.0
    now = 0.0
    t0 = None
    while now < duration + 1.0:
        now += dt
        v.step(now, dt)
        for s in v.mocap.due(now):
            down.append((now + latency, s))
        while up and up[0][0] <= now + 1e-9:
            _, q, thrust = up.popleft()
            ap.offboard_setpoint(q, None, thrust)
        while down and down[0][0] <= now + 1e-9:
            _, s = down.popleft()
            t = s.capture_time
            if t <= last_t:
                continue
            last_t = t
            q = np.array(s.attitude)
            roll, pitch = frames.model_roll_pitch(q)
            x = np.array([*s.position, *s.velocity, roll, pitch])
            if observe is not None:
                observe(t, x)
            if next_control is not None and t + 1e-9 < next_control:
                continue
            next_control = (t if next_control is None else next_control) + period
            next_control = max(next_control, t + 0.5 * period)
            if t0 is None:
                t0 = t
            t_rel = t - t0
            d = estimator.estimate(t, x)
            d_true = true_disturbance(v, settings, ap.offboard.thrust / hover * g)
            d_err.append(d - d_true)
            if oracle:
                d = d_true
            tic = time.perf_counter()
            out = controller.step(t_rel, x, path, disturbance=d)
            solve.append(time.perf_counter() - tic)
            u = np.asarray(out.u)
            estimator.applied(t, x, u)
            qs = frames.ned_frd_to_enu_flu(frames.euler_ned_to_quat(
                *frames.attitude_setpoint_ned(u[1], u[2], yaw)))
            up.append((now + latency, tuple(qs), frames.thrust_to_normalised(u[0], g, hover)))
            if t_rel <= duration and path.extruding_at(t_rel):
                p_ref = path.sample(np.array([t_rel]))[0][0]
                axis = np.array(frames.thrust_axis(roll, pitch))
                tip = np.asarray(s.position) - l_ex * axis
                errors.append(tip - (p_ref - np.array([0.0, 0.0, l_ex])))
    err = np.abs(np.array(errors)) if errors else np.zeros((1, 3))
    return {
        "tip_p95_cm": {a: round(100 * float(np.percentile(err[:, i], 95)), 2)
                       for i, a in enumerate("xyz")},
        "tip_mean_cm": {a: round(100 * float(err[:, i].mean()), 2) for i, a in enumerate("xyz")},
        "tip_max_cm": round(100 * float(np.max(np.linalg.norm(err, axis=1))), 2),
        "samples": len(errors),
        "d_rms_error": [round(float(e), 3) for e in np.sqrt(np.mean(np.square(d_err), axis=0))],
        "solve_median_ms": round(1e3 * float(np.median(solve)), 3) if solve else None,
        "solve_p95_ms": round(1e3 * float(np.percentile(solve, 95)), 3) if solve else None,
    }


def true_disturbance(v: EmulatedVehicle, settings: object, thrust: float) -> np.ndarray:
    """What the prediction model misses right now: the plant's acceleration minus the model's
    for the true state and the thrust in effect (an upper bound for any estimator)."""
    from groundstation.control.disturbance_kalman import model_acceleration
    from groundstation.control.model import ModelParameters

    p = v.plant
    roll, pitch = frames.model_roll_pitch(np.array(p.attitude))
    x = np.array([*p.position, *p.velocity, roll, pitch])
    a = np.array(p.acceleration) - np.array([0.0, 0.0, 9.80665])
    return a - np.array(model_acceleration(ModelParameters.from_settings(settings), x, thrust))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", nargs="?", default=str(ROOT / "missions" / "quick_demo.toml"))
    ap.add_argument("--chunk", type=int, default=0, help="index of the chunk in print order")
    ap.add_argument("--seconds", type=float, help="fly at most this long (default: all)")
    ap.add_argument("--latency", type=float, default=0.0,
                    help="extra one-way network delay (s), both ways")
    ap.add_argument("--rate", type=float, nargs="*", help="control rates to try (Hz)")
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help="comma-separated names of " + ", ".join(VARIANTS))
    ap.add_argument("--set", action="append", default=[],
                    help="extra [nmpc] KEY=VALUE (JSON value) applied to every variant")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    mission = load_mission(args.mission)
    prepared = prepare(mission, ROOT / "runs")
    ordered = sorted(prepared.slices.slices,
                     key=lambda s: prepared.plan.chunk(s.chunk_id).order)
    path = ordered[args.chunk].path
    extra = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.set)}
    rates = args.rate or [mission.run.control_rate]
    for name in args.variants.split(","):
        for rate in rates:
            nmpc = {**VARIANTS[name], **extra}
            if not math.isclose(rate, 1.0 / mission.nmpc.dt) and "dt" not in nmpc:
                # one prediction step per control period, the same horizon in seconds and the
                # same attitude rate limit per second
                scale = (1.0 / rate) / mission.nmpc.dt
                nmpc["dt"] = 1.0 / rate
                nmpc.setdefault("horizon", round(mission.nmpc.horizon / scale))
                nmpc["rate_max"] = mission.nmpc.rate_max * scale
            tic = time.monotonic()
            r = fly(mission, path, nmpc, rate, args.latency, args.seconds, args.seed)
            print(json.dumps({"variant": name, "rate_hz": rate, "latency_s": args.latency,
                              "nmpc": nmpc, **r, "wall_s": round(time.monotonic() - tic, 1)}),
                  flush=True)


if __name__ == "__main__":
    main()
