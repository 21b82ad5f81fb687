"""A mission where three UAVs print at the same time (shared by the fleet-schedule flights).

Three small rings 4.3 m apart on a circle of radius 2.5 m, each cut by the planner into a chunk
on the ground and one resting on it (0.013 m^3 loads; six chunks). Each UAV's pad is 2 m
beyond its ring, so the optimised schedule gives every UAV the ring next to it: the three
bottoms print together, the UAVs land for a service, then the three tops print together.
"""

from __future__ import annotations

import math
from pathlib import Path

import trimesh

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "missions" / "quick_demo.toml"
RADIUS = 2.5  # m, centres of the rings from the origin
PAD_BEYOND = 2.0  # m, pad beyond its ring
SEPARATION = 0.8  # m


def three_rings_mission(tmp_path: Path, extra: str = "", run_extra: str = "") -> Path:
    """Write the mesh and the mission (the quick demo's search, slicer and NMPC) into
    ``tmp_path``; ``extra`` is appended (e.g. ``[faults]``), ``run_extra`` goes in ``[run]``."""
    rings, pads = [], []
    for k in range(3):
        a = math.pi / 2 + 2 * math.pi * k / 3
        ring = trimesh.creation.annulus(r_min=0.12, r_max=0.2, height=0.2, sections=32)
        ring.apply_translation((RADIUS * math.cos(a), RADIUS * math.sin(a), 0.1))
        rings.append(ring)
        r = RADIUS + PAD_BEYOND
        pads.append((round(r * math.cos(a), 3), round(r * math.sin(a), 3)))
    mesh = tmp_path / "three_rings.stl"
    trimesh.util.concatenate(rings).export(mesh)
    demo = DEMO.read_text()
    head, rest = demo.split("[fleet]")
    uavs = "".join(f'\n[[fleet.uavs]]\nname = "uav{i + 1}"\nmaterial_m3 = 0.013\n'
                   f"base = [{x}, {y}, 0.0]\n" for i, (x, y) in enumerate(pads))
    text = (head.replace("meshes/small_ring.stl", str(mesh)) + "[fleet]" + uavs + "\n"
            + rest[rest.index("[search]"):].replace("speed = 5.0", "speed = 10.0"))
    text += (f'\n[run]\nallocation = "parallel"\nschedule = "optimised"\n'
             f"separation = {SEPARATION}\noptimiser_time = 5.0\n{run_extra}\n{extra}\n")
    path = tmp_path / "three_rings.toml"
    path.write_text(text.replace('name = "quick_demo"', 'name = "three_rings"'))
    return path


def sorties(summary: dict) -> list[dict]:
    """Every sortie of the run with its chunk, in print-start order."""
    return sorted(({**so, "chunk": c["chunk"]} for c in summary["chunks"]
                   for so in c["sorties"]), key=lambda so: so["start"])


def most_printing_at_once(summary: dict) -> int:
    """The most sorties printing at the same instant."""
    spans = [(so["start"], so["end"]) for so in sorties(summary)]
    return max((sum(a <= t < b for a, b in spans) for t, _ in spans), default=0)
