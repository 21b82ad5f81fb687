"""A printer stepping aside, flown by the real pilot against the emulator over MAVLink.

The live rule's step aside (:meth:`FleetPolicy.step_aside`) suspends a print mid-layer, flies
the UAV straight up, over (to its pad, here 1 m aside) and back, and prints on from where it
stopped after a run-up that retraces what is printed. What must hold: the extruder is off
while aside and during the run-up, the deposited bead has no gap and nothing laid twice where
the print resumed, and the resumed leg ends as a whole print (no layer handed back).
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
from emulated_pilot import emulated_pilot
from test_safety import PrintLine

from groundstation.fleet.flight.legs import Leg, PolylinePath
from groundstation.fleet.scheduling.policy import RUN_UP, FleetPolicy
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parents[1]
SPEED = 0.1  # m/s along the print line


async def _fly(tmp_path: Path) -> dict:
    mission = load_mission(ROOT / "missions" / "quick_demo.toml")
    batches: list[tuple[str, np.ndarray]] = []
    phase = ["print"]
    out: dict = {}
    async with emulated_pilot(mission, tmp_path / "run.mcap", on_markers=lambda _n, p: (
            batches.append((phase[0], np.array(p))))) as f:
        pilot, link, up = f.pilot, f.link, f.up
        line = PrintLine(up, up + [1.2, 0.0, 0.0], SPEED)
        leg = Leg("print", line, chunk_id=0)
        flying = asyncio.create_task(pilot.fly(leg))
        await pilot.wait_vehicle_time(6.0, timeout=60.0)
        assert pilot.suspend_leg()
        await flying
        out["at"] = at = float(leg.suspended_at)
        out["extruder_after_suspend"] = pilot.extruder_commanded
        phase[0] = "aside"
        policy = FleetPolicy.from_mission(mission)
        resume_s = max(0.0, at - RUN_UP)
        resume = line.sample(np.array([resume_s]))[0][0]
        t = policy.transit
        refuge = up[:2] + [0.0, 1.0]  # over its pad, 1 m aside
        for points in policy.step_aside_points(link.latest.position, resume, up[2] + 1.5,
                                               refuge):
            await pilot.fly(Leg("transit", PolylinePath(points, t.speed, t.accel)))
            out.setdefault("tops", []).append(float(np.max(points[:, 2])))
        phase[0] = "resumed"
        resumed = await pilot.fly(Leg("print", line, chunk_id=0, start_s=resume_s,
                                      extrude_from=at))
        out["resumed"] = resumed
        await asyncio.sleep(0.3)  # the last marker batch
        await pilot.stop()
        out["start"], out["end"] = up, up + [1.2, 0.0, 0.0]
        out["spacing"] = 2.0 * pilot.emitter.radius
    out["batches"] = batches
    return out


def test_a_printer_steps_aside_and_prints_on_from_where_it_stopped(tmp_path: Path) -> None:
    out = asyncio.run(_fly(tmp_path))
    assert out["resumed"].interrupted_at_layer is None  # ended as a whole print
    assert not out["extruder_after_suspend"]
    assert out["tops"][0] >= out["start"][2] + 1.5 - 1e-9  # it went up out of the way
    phases = {ph for ph, pts in out["batches"] if len(pts)}
    assert "aside" not in phases and {"print", "resumed"} <= phases
    pts = np.vstack([pts for _, pts in out["batches"] if len(pts)])
    x = pts[:, 0] - out["start"][0]
    x_at = SPEED * out["at"]
    assert 0.3 < x_at < 0.9  # suspended mid-line
    # one bead, evenly laid: no gap where it resumed and nothing laid twice over the run-up
    # (which retraced RUN_UP s of it with the extruder off). Markers lie at a fixed spacing
    # along the tip's way, which wavers: 5 cm bins are compared with their median (laid
    # again over the run-up, the bins there come out 1.7 times the median)
    edges = np.arange(0.05, 1.15 + 1e-9, 0.05)
    bins = np.histogram(x, bins=edges)[0]
    median = float(np.median(bins))
    assert median >= 0.5 * 0.05 / out["spacing"], bins
    assert bins.min() >= 0.5 * median, bins  # no gap
    near = (edges[:-1] >= x_at - SPEED * RUN_UP - 0.05) & (edges[1:] <= x_at + 0.1)
    assert bins[near].max() <= 1.45 * median, (bins, x_at)
