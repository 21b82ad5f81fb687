"""The PrusaSlicer command line as an optional slicer backend (Debian ``prusa-slicer``).

Millimetres, world position kept (``--dont-arrange``: original XY; ``--no-ensure-on-bed``:
original Z), first layer as thick as the others so its layers fall on the world grid, the
classic perimeter generator (Arachne varies the bead width, which a UAV extruder cannot),
relative E, no skirt, brim, support or solid top/bottom layers.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import trimesh

from ..errors import SlicingError
from ..mission.schema import SlicerSettings
from .external_tools import M_TO_MM, find_program, run_program, scratch_dir, write_mesh_mm


def prusa_config(s: SlicerSettings, mesh: trimesh.Trimesh) -> dict[str, str]:
    """The PrusaSlicer configuration we pin (mm, mm/s, percent)."""
    w = s.bead_width * M_TO_MM
    h = s.layer_height * M_TO_MM
    lo, hi = np.asarray(mesh.bounds) * M_TO_MM
    x0, y0 = lo[:2] - 10 * w
    x1, y1 = hi[:2] + 10 * w
    v_print = s.print_speed * M_TO_MM
    values: dict[str, object] = {
        "layer_height": h, "first_layer_height": h, "nozzle_diameter": w,
        "extrusion_width": w, "first_layer_extrusion_width": w, "perimeter_extrusion_width": w,
        "external_perimeter_extrusion_width": w, "infill_extrusion_width": w,
        "solid_infill_extrusion_width": w, "top_infill_extrusion_width": w,
        "perimeters": s.perimeters, "perimeter_generator": "classic",
        "fill_density": f"{s.infill_density * 100:g}%", "fill_pattern": "rectilinear",
        "fill_angle": math.degrees(s.infill_angle),
        "infill_overlap": f"{s.infill_overlap * 100:g}%",
        "top_solid_layers": 0, "bottom_solid_layers": 0, "skirts": 0, "brim_width": 0,
        "support_material": 0, "gcode_flavor": "marlin2", "use_relative_e_distances": 1,
        "gcode_comments": 0, "filament_diameter": s.filament_diameter * M_TO_MM,
        "extrusion_multiplier": 1, "retract_length": 0, "retract_lift": 0,
        "perimeter_speed": v_print, "external_perimeter_speed": v_print, "infill_speed": v_print,
        "solid_infill_speed": v_print, "top_solid_infill_speed": v_print,
        "first_layer_speed": v_print, "gap_fill_speed": v_print, "small_perimeter_speed": v_print,
        "travel_speed": s.travel_speed * M_TO_MM, "cooling": 0, "fan_always_on": 0,
        "slowdown_below_layer_time": 0, "bed_shape": f"{x0:g}x{y0:g},{x1:g}x{y0:g},"
                                                     f"{x1:g}x{y1:g},{x0:g}x{y1:g}",
        "max_print_height": hi[2] + 10 * h, "start_gcode": "G21\\nG90\\nM83",
        "end_gcode": ";END", "thin_walls": 1, "avoid_crossing_perimeters": 0,
        "complete_objects": 0, "temperature": 0, "first_layer_temperature": 0,
        "bed_temperature": 0, "first_layer_bed_temperature": 0,
    }
    return {k: (f"{v:g}" if isinstance(v, float | int) else str(v)) for k, v in values.items()}


def slice_prusa(mesh: trimesh.Trimesh, s: SlicerSettings, name: str = "chunk") -> str:
    """G-code for one chunk from the PrusaSlicer CLI."""
    exe = find_program(s.prusa_slicer, "prusa-slicer", "prusa_slicer")
    config = prusa_config(s, mesh)
    with scratch_dir() as tmp:
        folder = Path(tmp)
        stl = write_mesh_mm(mesh, folder)
        ini = folder / "config.ini"
        ini.write_text("".join(f"{k} = {v}\n" for k, v in config.items()), encoding="utf-8")
        out = folder / "chunk.gcode"
        cmd = [exe, "--export-gcode", "--dont-arrange", "--no-ensure-on-bed",
               "--load", str(ini), "--output", str(out), str(stl)]
        run_program(cmd, s.external_timeout, f"PrusaSlicer on {name}", folder)
        if not out.is_file():
            raise SlicingError(f"PrusaSlicer on {name} wrote no G-code")
        return out.read_text(encoding="utf-8", errors="replace")
