"""Slice one chunk end to end: mesh -> G-code -> tool path -> tip path -> timed UAV path.

Every backend's G-code goes through the same interpreter, so the UAV path never depends on how
a slicer phrases its output, and our own G-code is checked by the same code that reads Cura's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import trimesh

from ..mission.schema import Mission
from .backends import slice_mesh
from .gcode_interpreter import Toolpath, interpret_gcode
from .path_timing import PathParams
from .timed_path import TimedPath, build_timed_path
from .tip_path import TipPath, tip_path_from_toolpath


@dataclass
class ChunkSlice:
    """Everything slicing made for one chunk."""

    chunk_id: int
    gcode: str
    toolpath: Toolpath
    tip_path: TipPath
    path: TimedPath
    chunk_volume: float
    backend: str

    @property
    def material_volume(self) -> float:
        """Volume the G-code deposits (m^3)."""
        return self.toolpath.extruded_volume

    @property
    def material_ratio(self) -> float:
        """Deposited volume over chunk volume (1 = exact)."""
        return self.material_volume / self.chunk_volume if self.chunk_volume > 0 else float("nan")

    def summary_row(self) -> dict:
        """One row of the slicing summary table."""
        layers = self.path.layers()
        return {
            "chunk": self.chunk_id, "backend": self.backend, "layers": len(layers),
            "first_layer": layers[0], "last_layer": layers[-1],
            "extruded_length_m": round(self.toolpath.extruded_length, 4),
            "uav_path_length_m": round(self.path.path_length, 4),
            "print_time_s": round(self.path.print_time, 2),
            "duration_s": round(self.path.duration, 2),
            "material_m3": round(self.material_volume, 6),
            "chunk_volume_m3": round(self.chunk_volume, 6),
            "material_ratio": round(self.material_ratio, 4),
            "warnings": len(self.toolpath.warnings),
        }


def slice_chunk(mesh: trimesh.Trimesh, mission: Mission, chunk_id: int = 0,
                backend: str | None = None) -> ChunkSlice:
    """Slice ``mesh`` with the mission's settings and time its UAV path."""
    s = mission.slicer
    name = f"chunk {chunk_id}"
    gcode = slice_mesh(mesh, s, name, backend)
    toolpath = interpret_gcode(gcode, source=name,
                               filament_diameter_mm=s.filament_diameter * 1000.0,
                               chord_tolerance=s.chord_tolerance)
    tip = tip_path_from_toolpath(toolpath, s.layer_height)
    # the spray lands ``spray_offset`` below the tip, so the tip flies that far above the bead
    tip = dataclasses.replace(tip, points=tip.points + [0.0, 0.0, mission.extruder.spray_offset])
    path = build_timed_path(tip, PathParams.from_mission(mission),
                            meta={"chunk": chunk_id, "backend": backend or s.backend})
    return ChunkSlice(chunk_id, gcode, toolpath, tip, path, float(abs(mesh.volume)),
                      backend or s.backend)
