"""CuraEngine as an optional slicer backend (Debian ``cura-engine``).

CuraEngine's command line does not evaluate the formulas in ``fdmprinter.def.json``: every
setting that normally follows from another (line widths from the nozzle, infill distance from the
density...) is set explicitly here. Units are millimetres; the mesh keeps its world position
(``machine_center_is_zero``, no centring) and its height (``remove_empty_first_layers = false``,
first layer as thick as the others), so Cura's ``;LAYER:k`` is the world layer grid index.
``fdmprinter.def.json`` ships in Debian's ``cura`` package; ``scripts/install-system-deps.sh``
unpacks it into ``/opt/aerial-print/cura-definitions``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import trimesh

from ..errors import SlicingError
from ..mission.schema import SlicerSettings
from .external_tools import M_TO_MM, find_program, run_program, scratch_dir, write_mesh_mm

DEFINITIONS_ENV = "AERIAL_PRINT_CURA_DEFINITIONS"
_CANDIDATES = (
    Path("/opt/aerial-print/cura-definitions"),
    Path(__file__).resolve().parents[2] / ".venv" / "share" / "cura-definitions",
    Path("/usr/share/cura/resources/definitions"),
)


def find_definitions(configured: str = "") -> Path:
    """The folder holding ``fdmprinter.def.json`` and ``fdmextruder.def.json``."""
    candidates = [Path(configured).expanduser()] if configured else []
    if os.environ.get(DEFINITIONS_ENV):
        candidates.append(Path(os.environ[DEFINITIONS_ENV]))
    candidates.extend(_CANDIDATES)
    for folder in candidates:
        needed = (folder / "fdmprinter.def.json", folder / "fdmextruder.def.json")
        if all(f.is_file() for f in needed):
            return folder
    where = ", ".join(str(c) for c in candidates)
    raise SlicingError("CuraEngine's settings file fdmprinter.def.json was not found (looked in "
                       f"{where}); it ships in Debian's package 'cura': run "
                       "scripts/install-system-deps.sh (apt-get download cura + dpkg -x), or set "
                       f"slicer.cura_definitions or ${DEFINITIONS_ENV}")


def cura_settings(s: SlicerSettings, mesh: trimesh.Trimesh) -> dict[str, str]:
    """Every CuraEngine setting we pin (mm, mm/s, percent)."""
    w = s.bead_width * M_TO_MM
    h = s.layer_height * M_TO_MM
    lo, hi = np.asarray(mesh.bounds) * M_TO_MM
    half_bed = float(max(abs(lo[:2]).max(), abs(hi[:2]).max())) + 10 * w
    density = s.infill_density * 100.0
    angle = math.degrees(s.infill_angle)
    angles = f"[{angle:g},{angle + 90:g}]" if s.infill_alternate else f"[{angle:g}]"
    v_print = s.print_speed * M_TO_MM
    v_travel = s.travel_speed * M_TO_MM
    line_widths = ("line_width", "wall_line_width", "wall_line_width_0", "wall_line_width_x",
                   "infill_line_width", "skin_line_width", "skirt_brim_line_width",
                   "support_line_width", "prime_tower_line_width", "machine_nozzle_size")
    speeds = ("speed_print", "speed_infill", "speed_wall", "speed_wall_0", "speed_wall_x",
              "speed_topbottom", "speed_layer_0", "speed_print_layer_0", "speed_roofing")
    values: dict[str, object] = {k: w for k in line_widths}
    values.update({k: v_print for k in speeds})
    values.update({
        "machine_center_is_zero": "true", "machine_width": 2 * half_bed,
        "machine_depth": 2 * half_bed, "machine_height": hi[2] + 10 * h,
        "machine_heated_bed": "false", "machine_gcode_flavor": "RepRap (Marlin/Sprinter)",
        "machine_start_gcode": "G21 ;millimetres\nG90 ;absolute positions",
        "machine_end_gcode": ";END",
        "remove_empty_first_layers": "false", "layer_height": h, "layer_height_0": h,
        "initial_layer_line_width_factor": 100, "slicing_tolerance": "middle",
        "wall_line_count": s.perimeters, "wall_thickness": s.perimeters * w,
        "fill_outline_gaps": "true", "filter_out_tiny_gaps": "false",
        "top_layers": 0, "bottom_layers": 0, "top_bottom_thickness": 0,
        "infill_sparse_density": density, "infill_pattern": "lines",
        "infill_line_distance": (w * 100.0 / density) if density > 0 else 0,
        "infill_angles": angles, "infill_overlap": s.infill_overlap * 100.0,
        "infill_wipe_dist": 0, "wall_0_wipe_dist": 0,
        "adhesion_type": "none", "support_enable": "false", "skirt_line_count": 0,
        "material_diameter": s.filament_diameter * M_TO_MM, "material_flow": 100,
        "retraction_enable": "false", "retraction_combing": "off",
        "travel_avoid_other_parts": "false", "speed_travel": v_travel,
        "speed_travel_layer_0": v_travel, "speed_slowdown_layers": 0,
        "cool_min_layer_time": 0, "cool_fan_enabled": "false", "magic_spiralize": "false",
        "acceleration_enabled": "false", "jerk_enabled": "false",
        "meshfix_maximum_resolution": min(0.5, w / 50), "meshfix_maximum_deviation": 0.025,
    })
    return {k: (f"{v:g}" if isinstance(v, float | int) and not isinstance(v, bool) else str(v))
            for k, v in values.items()}


def slice_cura(mesh: trimesh.Trimesh, s: SlicerSettings, name: str = "chunk") -> str:
    """G-code for one chunk from CuraEngine."""
    exe = find_program(s.cura_engine, "cura-engine", "cura_engine")
    definitions = find_definitions(s.cura_definitions)
    settings = cura_settings(s, mesh)
    flags: list[str] = []
    for key, value in settings.items():
        flags += ["-s", f"{key}={value}"]
    with scratch_dir() as tmp:
        folder = Path(tmp)
        stl = write_mesh_mm(mesh, folder)
        out = folder / "chunk.gcode"
        cmd = [exe, "slice", "-j", str(definitions / "fdmprinter.def.json"), *flags,
               "-e0", "-j", str(definitions / "fdmextruder.def.json"), *flags,
               "-l", str(stl), "-o", str(out)]
        run_program(cmd, s.external_timeout, f"CuraEngine on {name}", folder)
        if not out.is_file():
            raise SlicingError(f"CuraEngine on {name} wrote no G-code")
        text = out.read_text(encoding="utf-8", errors="replace")
    diameter = f"; filament_diameter = {s.filament_diameter * M_TO_MM:g}\n"
    return diameter + text
