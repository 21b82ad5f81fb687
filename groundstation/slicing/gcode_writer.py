"""Write layers of beads as standard G-code that ordinary viewers open.

The dialect (see ``docs/slicing.md``): millimetres (G21), absolute XYZ (G90), relative E (M83),
``G0`` for travel and ``G1 ... E`` for extrusion, ``;LAYER:k`` with ``k`` the index on the world
layer grid, ``;TYPE:`` with Cura's feature names, and a PrusaSlicer-style
``; filament_diameter = d`` comment so E converts back to volume. E is the length of a virtual
filament whose cross-section carries the bead's ``bead_width * layer_height``. Travel lifts
``travel_lift`` above the layer being printed, moves, and comes back down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .layer_paths import BeadPath

M_TO_MM = 1000.0


@dataclass(frozen=True)
class LayerBeads:
    """The ordered beads of one layer at tip height ``z`` (m)."""

    index: int
    z: float
    beads: list[BeadPath]


@dataclass(frozen=True)
class WriterSettings:
    """What the writer needs (SI units)."""

    bead_width: float
    layer_height: float
    print_speed: float
    travel_speed: float
    travel_lift: float
    filament_diameter: float
    short_travel: float     # hops shorter than this stay at layer height


def _num(v: float) -> str:
    text = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


class _Emitter:
    def __init__(self, s: WriterSettings) -> None:
        self.s = s
        self.lines: list[str] = []
        self.pos: np.ndarray | None = None
        area_mm2 = math.pi * (s.filament_diameter * M_TO_MM / 2.0) ** 2
        self.e_per_m = s.bead_width * s.layer_height * 1e9 / area_mm2   # filament mm per m
        self.f_print = _num(s.print_speed * 60.0 * M_TO_MM)
        self.f_travel = _num(s.travel_speed * 60.0 * M_TO_MM)

    def travel(self, xyz: np.ndarray) -> None:
        x, y, z = (xyz * M_TO_MM).tolist()
        self.lines.append(f"G0 F{self.f_travel} X{_num(x)} Y{_num(y)} Z{_num(z)}")
        self.pos = xyz

    def extrude(self, xyz: np.ndarray, first: bool) -> None:
        length = float(np.linalg.norm(xyz - self.pos))
        x, y = (xyz[:2] * M_TO_MM).tolist()
        feed = f" F{self.f_print}" if first else ""
        self.lines.append(f"G1{feed} X{_num(x)} Y{_num(y)} E{length * self.e_per_m:.5f}")
        self.pos = xyz

    def hop_to(self, target: np.ndarray, clearance_z: float) -> None:
        """Travel to ``target``: lifted unless already there or the hop is short."""
        if self.pos is None:
            above = np.array([target[0], target[1], clearance_z])
            self.travel(above)
            self.travel(target)
            return
        if np.allclose(self.pos, target, atol=1e-7):
            return
        horizontal = float(np.linalg.norm(target[:2] - self.pos[:2]))
        same_height = abs(float(target[2] - self.pos[2])) < 1e-9
        if same_height and horizontal <= self.s.short_travel:
            self.travel(target)
            return
        lift_z = max(clearance_z, float(self.pos[2]) + self.s.travel_lift, float(target[2]))
        self.travel(np.array([self.pos[0], self.pos[1], lift_z]))
        self.travel(np.array([target[0], target[1], lift_z]))
        self.travel(target)


def write_gcode(layers: list[LayerBeads], s: WriterSettings, *, name: str = "chunk") -> str:
    """The G-code text for ``layers`` (already ordered)."""
    em = _Emitter(s)
    all_pts = [b.points for layer in layers for b in layer.beads]
    header = [
        ";FLAVOR:Marlin",
        f";Generated with aerial-print built-in slicer ({name})",
        f";Layer height: {_num(s.layer_height * M_TO_MM)}",
        f";Bead width: {_num(s.bead_width * M_TO_MM)}",
        f"; filament_diameter = {_num(s.filament_diameter * M_TO_MM)}",
        f";LAYER_COUNT:{len(layers)}",
    ]
    if all_pts:
        xy = np.vstack(all_pts) * M_TO_MM
        zs = [layer.z * M_TO_MM for layer in layers]
        header += [f";MINX:{_num(xy[:, 0].min())}", f";MINY:{_num(xy[:, 1].min())}",
                   f";MINZ:{_num(min(zs))}", f";MAXX:{_num(xy[:, 0].max())}",
                   f";MAXY:{_num(xy[:, 1].max())}", f";MAXZ:{_num(max(zs))}"]
    em.lines.extend(header)
    em.lines.extend(["G21 ;millimetres", "G90 ;absolute positions", "M83 ;relative extrusion"])
    for layer in layers:
        em.lines.append(f";LAYER:{layer.index}")
        clearance = layer.z + s.travel_lift
        feature = None
        for bead in layer.beads:
            pts3 = np.column_stack([bead.points, np.full(len(bead.points), layer.z)])
            if bead.closed:
                pts3 = np.vstack([pts3, pts3[:1]])
            em.hop_to(pts3[0], clearance)
            if bead.feature != feature:
                em.lines.append(f";TYPE:{bead.feature}")
                feature = bead.feature
            for k, p in enumerate(pts3[1:]):
                em.extrude(p, first=(k == 0))
    if em.pos is not None:
        top = max(layer.z for layer in layers) + s.travel_lift
        em.travel(np.array([em.pos[0], em.pos[1], max(top, float(em.pos[2]))]))
    em.lines.append(";END")
    return "\n".join(em.lines) + "\n"
