"""Regenerate the bundled meshes deterministically: ``python missions/meshes/generate.py``.

The benchmark's 50k-triangle dome is generated on the fly (``dome_shell``) rather than shipped.

The paper's structure is a 2 m x 2 m x 0.5 m hollow rectangle with 0.1 m walls, standing on the
floor (z = 0) and centred on the origin of the ENU world frame. The pavilion
(``pavilion.stl``) is the same shape at building scale, for a fleet of eight.
"""

from __future__ import annotations

from pathlib import Path

import manifold3d as m3d
import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent


def hollow_rectangle(width: float, depth: float, height: float, wall: float) -> trimesh.Trimesh:
    """An open-topped-and-bottomed rectangular wall, like the paper's test structure."""
    outer = m3d.Manifold.cube([width, depth, height], center=True)
    inner = m3d.Manifold.cube([width - 2 * wall, depth - 2 * wall, height * 2], center=True)
    solid = (outer - inner).translate([0.0, 0.0, height / 2])
    return _to_trimesh(solid)


def ring(outer_radius: float, wall: float, height: float, segments: int = 48) -> trimesh.Trimesh:
    """A round wall: a small structure for quick demos and end-to-end tests."""
    outer = m3d.Manifold.cylinder(height, outer_radius, outer_radius, segments)
    inner = m3d.Manifold.cylinder(height * 3, outer_radius - wall, outer_radius - wall, segments)
    return _to_trimesh(outer - inner.translate([0.0, 0.0, -height]))


def dome_shell(radius: float, wall: float, segments: int = 320) -> trimesh.Trimesh:
    """A hemispherical shell on the floor; 320 segments give about 52k triangles (benchmark)."""
    outer = m3d.Manifold.sphere(radius, segments)
    inner = m3d.Manifold.sphere(radius - wall, segments)
    return _to_trimesh((outer - inner).trim_by_plane([0.0, 0.0, 1.0], 0.0))


def tank(radius: float, height: float, wall: float, segments: int = 96) -> trimesh.Trimesh:
    """An open-topped cylindrical tank: a round wall on a floor as thick as the wall."""
    outer = m3d.Manifold.cylinder(height, radius, radius, segments)
    inner = m3d.Manifold.cylinder(height, radius - wall, radius - wall, segments)
    return _to_trimesh(outer - inner.translate([0.0, 0.0, wall]))


def _to_trimesh(solid: m3d.Manifold) -> trimesh.Trimesh:
    mesh = solid.to_mesh()
    verts = np.asarray(mesh.vert_properties)[:, :3].astype(np.float64)
    return trimesh.Trimesh(verts, np.asarray(mesh.tri_verts), process=True)


def main() -> None:
    hollow_rectangle(2.0, 2.0, 0.5, 0.1).export(HERE / "paper_rectangle.stl")
    ring(0.5, 0.1, 0.2).export(HERE / "small_ring.stl")
    # building scale (issue 15): 6 m x 6 m outside, 0.6 m tall, 0.12 m walls, about 1.69 m^3
    hollow_rectangle(6.0, 6.0, 0.6, 0.12).export(HERE / "pavilion.stl")


if __name__ == "__main__":
    main()
