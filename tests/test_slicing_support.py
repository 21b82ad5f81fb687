"""Chunk meshes and missions shared by the slicing tests (built here, not mocked; no tests)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import manifold3d
import numpy as np
import trimesh

from groundstation.mission import load_mission
from groundstation.mission.schema import Mission

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "missions" / "paper_rectangle.toml"
PAPER_MESH = ROOT / "missions" / "meshes" / "paper_rectangle.stl"


def box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> trimesh.Trimesh:
    """An axis-aligned box from ``lo`` to ``hi`` (m)."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi_a - lo_a)
    mesh.apply_translation((lo_a + hi_a) / 2)
    return mesh


def _to_manifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold:
    return manifold3d.Manifold(manifold3d.Mesh(
        vert_properties=np.asarray(mesh.vertices, np.float32),
        tri_verts=np.asarray(mesh.faces, np.uint32)))


def _to_trimesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    out = m.to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))


def split(mesh: trimesh.Trimesh, normal: tuple[float, float, float], origin_offset: float
          ) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """(above, below) halves of ``mesh`` cut by the plane n.x = offset."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    above, below = _to_manifold(mesh).split_by_plane(n.tolist(), origin_offset)
    return _to_trimesh(above), _to_trimesh(below)


def ring_segment(r_in: float, r_out: float, angle: float, z0: float, z1: float
                 ) -> trimesh.Trimesh:
    """A segment of an annulus (radians), a curved wall piece."""
    cs = manifold3d.CrossSection.circle(r_out, 96) - manifold3d.CrossSection.circle(r_in, 96)
    wedge = manifold3d.CrossSection([[(0.0, 0.0), (3 * r_out, 0.0),
                                      (3 * r_out * np.cos(angle), 3 * r_out * np.sin(angle))]])
    solid = (cs ^ wedge).extrude(z1 - z0).translate((0.0, 0.0, z0))
    return _to_trimesh(solid)


def paper_mission() -> Mission:
    return load_mission(PAPER)


def with_slicer(mission: Mission, **changes) -> Mission:
    """The mission with some [slicer] settings changed."""
    return dataclasses.replace(mission, slicer=dataclasses.replace(mission.slicer, **changes))


def paper_mesh() -> trimesh.Trimesh:
    return trimesh.load(PAPER_MESH, force="mesh")
