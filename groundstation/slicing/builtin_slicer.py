"""The built-in slicer: a chunk mesh in, G-code text out, nothing outside Python.

Planar layers on the shared world-z grid (:mod:`.layer_grid`), beads per layer
(:mod:`.layer_paths`), ordered to keep travel short (:mod:`.path_order`), written as standard
G-code (:mod:`.gcode_writer`).
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..errors import SlicingError
from ..mission.schema import SlicerSettings
from .gcode_writer import LayerBeads, WriterSettings, write_gcode
from .layer_grid import layer_top_z, layers_in_range, section_z
from .layer_paths import LayerPathSettings, layer_bead_paths
from .path_order import order_paths
from .sections import section_at, to_manifold


def path_settings(s: SlicerSettings) -> LayerPathSettings:
    """The per-layer geometry settings of a mission's slicer section."""
    return LayerPathSettings(bead_width=s.bead_width, perimeters=s.perimeters,
                             infill_density=s.infill_density, infill_angle=s.infill_angle,
                             infill_alternate=s.infill_alternate, infill_overlap=s.infill_overlap)


def writer_settings(s: SlicerSettings) -> WriterSettings:
    """The G-code writer settings of a mission's slicer section."""
    return WriterSettings(bead_width=s.bead_width, layer_height=s.layer_height,
                          print_speed=s.print_speed, travel_speed=s.travel_speed,
                          travel_lift=s.travel_lift, filament_diameter=s.filament_diameter,
                          short_travel=2.0 * s.bead_width)


def slice_layers(mesh: trimesh.Trimesh, s: SlicerSettings, name: str = "chunk"
                 ) -> list[LayerBeads]:
    """The ordered beads of every layer of ``mesh`` that holds material."""
    solid = to_manifold(mesh, name)
    z_min, z_max = float(mesh.bounds[0, 2]), float(mesh.bounds[1, 2])
    geometry = path_settings(s)
    layers: list[LayerBeads] = []
    here: np.ndarray | None = None
    for k in layers_in_range(z_min, z_max, s.layer_height):
        region = section_at(solid, section_z(k, s.layer_height, z_min, z_max))
        beads = order_paths(layer_bead_paths(region, geometry, k), here)
        if not beads:
            continue
        last = beads[-1]
        here = last.points[0] if last.closed else last.points[-1]
        layers.append(LayerBeads(k, layer_top_z(k, s.layer_height), beads))
    return layers


def slice_builtin(mesh: trimesh.Trimesh, s: SlicerSettings, name: str = "chunk") -> str:
    """G-code for one chunk; a chunk too small to hold one bead raises SlicingError."""
    layers = slice_layers(mesh, s, name)
    if not layers:
        raise SlicingError(f"{name}: no layer holds a bead (the chunk is thinner than half a "
                           f"bead of {s.bead_width} m or lower than half a layer of "
                           f"{s.layer_height} m)")
    return write_gcode(layers, writer_settings(s), name=name)
