"""Load the structure to print and refuse meshes the planner cannot cut correctly.

A planar-cut decomposition is only meaningful for a closed, outward-oriented solid of a plausible
size, so every such assumption is checked here, once, with a message that says what is wrong
and how to fix it. Conversions between trimesh (files, rendering) and manifold3d (cuts) live here
too.
"""

from __future__ import annotations

from pathlib import Path

import manifold3d as m3d
import numpy as np
import trimesh

from ..errors import MeshError
from .self_intersection import crossing_triangles

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
SUPPORTED_SUFFIXES = (".stl", ".obj", ".ply", ".3mf", ".off", ".glb", ".gltf")
# A structure printed by a few drones: larger than a sugar cube, smaller than a stadium.
MIN_EXTENT_M = 0.01
MAX_EXTENT_M = 100.0
FLOOR_TOLERANCE_M = 1e-3
SELF_CROSSING_TOLERANCE = 1e-7  # of the mesh's extent: crossings shallower than this are touching
SELF_CROSSING_REPORTED = 16     # the search for crossing triangles stops after this many


def load_mesh(path: Path | str, units: str = "m",
              offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
              on_floor: bool = False) -> trimesh.Trimesh:
    """Read a mesh file in world ENU metres and check it is a printable solid.

    ``units`` is the unit of the file's coordinates; ``on_floor`` first drops the mesh so its
    lowest point is at z = 0, then ``offset`` (metres) moves it. Raises :class:`MeshError` with a
    specific message when the file is unreadable, empty, open, inverted, degenerate, of an absurd
    size, or below the floor.
    """
    path = Path(path)
    if units not in UNIT_SCALE:
        raise MeshError(f"{path}: unknown mesh unit {units!r} (use one of m, cm, mm)")
    mesh = _read(path)
    mesh.apply_scale(UNIT_SCALE[units])
    check_mesh(mesh, str(path), units)
    if on_floor:
        mesh.apply_translation([0.0, 0.0, -float(mesh.bounds[0][2])])
    mesh.apply_translation(np.asarray(offset, dtype=float))
    lowest = float(mesh.bounds[0][2])
    if lowest < -FLOOR_TOLERANCE_M:
        raise MeshError(f"{path}: the mesh reaches {lowest:.3f} m below the floor (z = 0); set "
                        "[mesh].on_floor = true or raise [mesh].offset")
    return mesh


def _read(path: Path) -> trimesh.Trimesh:
    if not path.exists():
        raise MeshError(f"mesh file not found: {path}")
    if not path.is_file():
        raise MeshError(f"not a mesh file: {path}")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise MeshError(f"{path}: unsupported mesh format {path.suffix!r} "
                        f"(use one of {', '.join(SUPPORTED_SUFFIXES)})")
    try:
        # unprocessed first: trimesh's processing silently drops NaN/inf vertices and their
        # triangles, which would then be reported as holes instead of as what they are
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many unrelated types for corrupt files
        # an ImportError means trimesh fell back to guessing a text encoding it cannot load:
        # the bytes are neither a binary nor a text mesh, say so instead of naming a module
        reason = ("neither a binary nor a text mesh file" if isinstance(exc, ImportError)
                  else f"{type(exc).__name__}: {exc}")
        raise MeshError(f"{path}: cannot read the mesh ({reason})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"{path}: the file holds no triangles")
    _check_finite(loaded, str(path))
    loaded.process()
    return loaded


def _check_finite(mesh: trimesh.Trimesh, label: str) -> None:
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        used = np.isin(np.flatnonzero(bad), np.asarray(mesh.faces).reshape(-1))
        first = int(np.flatnonzero(bad)[0])
        raise MeshError(
            f"{label}: {int(bad.sum())} vertices have NaN or infinite coordinates "
            f"({int(used.sum())} of them used by triangles; the first is vertex {first}); the "
            "file is corrupt or was exported from a broken model: re-export or repair it")


def check_mesh(mesh: trimesh.Trimesh, label: str = "mesh", units: str = "m") -> None:
    """Raise :class:`MeshError` unless ``mesh`` (in metres) is a closed, outward solid."""
    _check_finite(mesh, label)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < 4:
        raise MeshError(f"{label}: the mesh is degenerate (fewer than 4 non-degenerate "
                        "triangles, it cannot enclose a volume)")
    extent = float(np.max(mesh.extents))
    if extent > MAX_EXTENT_M:
        hint = " The file is probably in millimetres: pass --units mm or set [mesh].units = " \
               "\"mm\"." if units == "m" else ""
        raise MeshError(f"{label}: the mesh is {extent:.4g} m across, larger than "
                        f"{MAX_EXTENT_M:g} m.{hint}")
    if extent < MIN_EXTENT_M:
        hint = " The file is probably in metres while [mesh].units says otherwise." \
            if units != "m" else ""
        raise MeshError(f"{label}: the mesh is only {extent:.3g} m across, smaller than "
                        f"{MIN_EXTENT_M:g} m.{hint}")
    if not mesh.is_watertight:
        open_edges = _count_open_edges(mesh)
        raise MeshError(f"{label}: the mesh is not watertight ({open_edges} open or "
                        "non-manifold edges); close the holes before planning")
    if not mesh.is_winding_consistent:
        raise MeshError(f"{label}: inconsistent triangle winding (some faces point inwards, "
                        "others outwards); repair the normals before planning")
    with np.errstate(invalid="ignore", divide="ignore"):  # a flat mesh divides by zero
        volume = float(mesh.volume)
    if not np.isfinite(volume) or abs(volume) < 1e-9:
        raise MeshError(f"{label}: the mesh encloses no volume (flat or degenerate)")
    if volume < 0:
        raise MeshError(f"{label}: the mesh is inside out (negative volume {volume:.4g} m^3, "
                        "normals point inwards); flip its faces")
    _check_self_crossing(mesh, label, extent)


def _check_self_crossing(mesh: trimesh.Trimesh, label: str, extent: float) -> None:
    """Refuse a surface that passes through itself (see :mod:`.self_intersection`).

    Separate closed bodies may overlap each other: that is resolved by a union later
    (:func:`resolve_overlaps`); only crossings within one connected surface are refused,
    because no union of bodies can say what such a surface encloses.
    """
    component = trimesh.graph.connected_component_labels(mesh.face_adjacency,
                                                         node_count=len(mesh.faces))
    pairs = crossing_triangles(np.asarray(mesh.vertices), np.asarray(mesh.faces), component,
                               SELF_CROSSING_TOLERANCE * max(extent, 1.0),
                               SELF_CROSSING_REPORTED)
    if len(pairs) == 0:
        return
    where = np.asarray(mesh.triangles_center)[pairs[0]].mean(axis=0)
    count = f"{len(pairs)}" if len(pairs) < SELF_CROSSING_REPORTED else \
        f"at least {SELF_CROSSING_REPORTED}"
    raise MeshError(
        f"{label}: the surface crosses itself ({count} pairs of its triangles pass through "
        f"each other, the first near ({where[0]:.3f}, {where[1]:.3f}, {where[2]:.3f}) m, "
        f"triangles {pairs[0][0]} and {pairs[0][1]}): the region it encloses twice has no "
        "defined inside; repair the model (a boolean union of its parts, or remesh it) "
        "before planning")


def _count_open_edges(mesh: trimesh.Trimesh) -> int:
    edges = np.sort(mesh.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int(np.sum(counts != 2))


def to_manifold(mesh: trimesh.Trimesh) -> m3d.Manifold:
    """The manifold3d solid of a checked trimesh (raises :class:`MeshError` if it refuses it)."""
    gl = m3d.Mesh64(vert_properties=np.asarray(mesh.vertices, dtype=np.float64),
                    tri_verts=np.asarray(mesh.faces, dtype=np.uint64))
    solid = m3d.Manifold(gl)
    status = solid.status()
    if solid.is_empty() or str(status) not in ("Error.NoError", "NoError"):
        raise MeshError(f"the mesh is not a valid 2-manifold solid ({status}); repair it "
                        "(for example merge duplicate vertices) before planning")
    return solid


def _flipped(solid: m3d.Manifold) -> m3d.Manifold:
    """The same surface with every triangle reversed (a void's surface as a solid)."""
    vertices, triangles = manifold_arrays(solid)
    return m3d.Manifold(m3d.Mesh64(vert_properties=vertices,
                                   tri_verts=triangles[:, ::-1].astype(np.uint64).copy()))


def resolve_overlaps(solid: m3d.Manifold) -> tuple[m3d.Manifold, str | None]:
    """The solid with overlapping bodies merged, and a note saying so (None when none overlap).

    Why: a file of several closed bodies that interpenetrate is a valid 2-manifold to
    manifold3d, but cut as it is the overlap would be printed once per body. The union is what
    such a file means; voids (inward surfaces) are subtracted again afterwards.
    """
    parts = solid.decompose()
    bodies = [p for p in parts if p.volume() > 0]
    voids = [p for p in parts if p.volume() < 0]
    if len(bodies) < 2:
        return solid, None
    total = sum(b.volume() for b in bodies)
    union = m3d.Manifold.batch_boolean(bodies, m3d.OpType.Add)
    overlap = total - union.volume()
    if overlap <= 1e-9 * max(total, 1e-9):
        return solid, None
    if voids:
        union = union - m3d.Manifold.batch_boolean([_flipped(v) for v in voids], m3d.OpType.Add)
    note = (f"{len(bodies)} closed bodies of the mesh overlap ({overlap:.4g} m^3 counted twice "
            f"or more); planned their union, {union.volume():.4g} m^3")
    return union, note


def solid_bodies(solid: m3d.Manifold) -> list[m3d.Manifold]:
    """The separate solids of ``solid``, each with the voids inside it.

    ``decompose`` splits by surface, so a void's inward surface comes out as a body of negative
    volume; dropping it would fill the void. Intersecting the whole solid with each outer body
    keeps each body's voids.
    """
    parts = solid.decompose()
    bodies = [p for p in parts if p.volume() > 0]
    if len(bodies) == len(parts):
        return bodies
    return [b for b in (solid ^ p for p in bodies) if b.volume() > 0]


def manifold_arrays(solid: m3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (float64, n x 3) and triangles (int64, m x 3) of a manifold3d solid."""
    gl = solid.to_mesh64()
    vertices = np.asarray(gl.vert_properties, dtype=np.float64)[:, :3]
    triangles = np.asarray(gl.tri_verts, dtype=np.int64)
    return vertices, triangles


def to_trimesh(solid: m3d.Manifold) -> trimesh.Trimesh:
    """A trimesh copy of a manifold3d solid (for files and pictures)."""
    vertices, triangles = manifold_arrays(solid)
    return trimesh.Trimesh(vertices, triangles, process=False)
