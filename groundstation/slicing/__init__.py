"""Slicing: chunks to G-code, G-code to extruder-tip waypoints, tip path to timed UAV path.

Public API: :func:`slice_chunk` / :func:`slice_plan` / :func:`write_slices` (the pipeline),
:func:`slice_mesh` (G-code from the mission's backend), :func:`interpret_gcode` /
:func:`read_gcode_file` (any slicer's G-code), :func:`tip_path_from_toolpath`,
:func:`build_timed_path` with :class:`PathParams`, and :class:`TimedPath` (the NMPC reference).
See ``docs/slicing.md``.
"""

from .backends import slice_mesh
from .chunk_slicing import ChunkSlice, slice_chunk
from .gcode_interpreter import Toolpath, interpret_gcode, read_gcode_file
from .path_timing import PathParams
from .plan_slicing import PlanSlices, slice_plan, write_slices
from .timed_path import TimedPath, build_timed_path
from .tip_path import TipPath, tip_path_from_toolpath

__all__ = [
    "ChunkSlice", "PathParams", "PlanSlices", "TimedPath", "TipPath", "Toolpath",
    "build_timed_path", "interpret_gcode", "read_gcode_file", "slice_chunk", "slice_mesh",
    "slice_plan", "tip_path_from_toolpath", "write_slices",
]
