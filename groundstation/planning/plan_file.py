"""The ``plan.json`` contract: what the planner hands to the slicer, the scheduler and the runner.

The file is the only coupling between planning and the rest of the system, so it is read and
written here and nowhere else. Chunk meshes are STL files in ``<plan dir>/chunks/``; the file
stores their paths relative to the plan directory and :func:`read_plan` makes them absolute.
Coordinates are world ENU metres. See ``docs/planning.md`` for the field-by-field description.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import PlanningError

PLAN_FILE_NAME = "plan.json"
PLAN_FORMAT_VERSION = 1

Vec3 = tuple[float, float, float]
Bounds = tuple[Vec3, Vec3]


@dataclass(frozen=True)
class PlanPlane:
    """One cutting plane of the BSP tree: points x with dot(normal, x - origin) = 0."""

    id: int
    normal: Vec3
    origin: Vec3


@dataclass(frozen=True)
class PlanChunk:
    """One printable piece: a leaf of the BSP tree."""

    id: int
    mesh_path: Path
    volume_m3: float
    seed: bool
    positive_faces: int
    order: int
    depends_on: tuple[int, ...]
    bounds: Bounds


@dataclass(frozen=True)
class Plan:
    """A whole decomposition: planes, chunks, the print order P_ord and the BSP tree."""

    mission_name: str
    planes: tuple[PlanPlane, ...]
    chunks: tuple[PlanChunk, ...]
    order: tuple[int, ...]
    # {"plane": id, "left": node, "right": node} | {"chunk": id} | {"parts": [node, ...]}
    # ("parts": a half-space that holds several disconnected bodies, one sub-tree each)
    tree: dict = field(hash=False, compare=True)
    settings_hash: str = ""

    def chunk(self, chunk_id: int) -> PlanChunk:
        """The chunk with this id (raises KeyError if there is none)."""
        for c in self.chunks:
            if c.id == chunk_id:
                return c
        raise KeyError(f"no chunk with id {chunk_id}")

    def plane(self, plane_id: int) -> PlanPlane:
        """The plane with this id (raises KeyError if there is none)."""
        for p in self.planes:
            if p.id == plane_id:
                return p
        raise KeyError(f"no plane with id {plane_id}")

    def chunks_in_order(self) -> list[PlanChunk]:
        """The chunks in print priority order P_ord."""
        return [self.chunk(i) for i in self.order]


def _vec(v: tuple[float, ...] | list[float]) -> list[float]:
    return [float(x) for x in v]


def plan_to_dict(plan: Plan, out_dir: Path) -> dict[str, Any]:
    """The JSON document of a plan; chunk mesh paths become relative to ``out_dir``."""
    out_dir = Path(out_dir).resolve()
    chunks = []
    for c in plan.chunks:
        path = Path(c.mesh_path)
        if path.is_absolute():
            try:
                path = path.resolve().relative_to(out_dir)
            except ValueError as exc:
                raise PlanningError(
                    f"chunk {c.id} mesh {path} is outside the plan directory {out_dir}"
                ) from exc
        chunks.append({
            "id": c.id,
            "mesh": path.as_posix(),
            "volume_m3": float(c.volume_m3),
            "seed": bool(c.seed),
            "positive_faces": int(c.positive_faces),
            "order": int(c.order),
            "depends_on": [int(d) for d in c.depends_on],
            "bounds": [_vec(c.bounds[0]), _vec(c.bounds[1])],
        })
    return {
        "version": PLAN_FORMAT_VERSION,
        "mission": plan.mission_name,
        "settings_hash": plan.settings_hash,
        "planes": [{"id": p.id, "normal": _vec(p.normal), "origin": _vec(p.origin)}
                   for p in plan.planes],
        "chunks": chunks,
        "order": [int(i) for i in plan.order],
        "tree": plan.tree,
    }


def write_plan(plan: Plan, out_dir: Path | str) -> Path:
    """Write ``out_dir/plan.json`` (creating the directory) and return its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = plan_to_dict(plan, out_dir)
    path = out_dir / PLAN_FILE_NAME
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


class _Reader:
    """Collects every problem of a plan document so the user sees them all at once."""

    def __init__(self, source: Path) -> None:
        self.source = source
        self.problems: list[str] = []

    def fail(self, key: str, msg: str) -> None:
        self.problems.append(f"{key}: {msg}")

    def get(self, obj: Any, key: str, path: str, kind: type | tuple[type, ...]) -> Any:
        if not isinstance(obj, dict) or key not in obj:
            self.fail(f"{path}.{key}" if path else key, "missing")
            return None
        value = obj[key]
        bad_bool = isinstance(value, bool) and bool not in (
            kind if isinstance(kind, tuple) else (kind,))
        if not isinstance(value, kind) or bad_bool:
            self.fail(f"{path}.{key}" if path else key, f"expected {_kind_name(kind)}")
            return None
        return value

    def vec3(self, obj: Any, key: str, path: str) -> Vec3 | None:
        value = self.get(obj, key, path, list)
        if value is None:
            return None
        return self.as_vec3(value, f"{path}.{key}")

    def as_vec3(self, value: Any, path: str) -> Vec3 | None:
        ok = (isinstance(value, list) and len(value) == 3
              and all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
              and all(math.isfinite(x) for x in value))
        if not ok:
            self.fail(path, "expected 3 finite numbers")
            return None
        return (float(value[0]), float(value[1]), float(value[2]))


def _kind_name(kind: type | tuple[type, ...]) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {int: "an integer", float: "a number", str: "a string", list: "a list",
             dict: "a table", bool: "true or false"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def _locate(path_or_dir: Path | str) -> Path:
    path = Path(path_or_dir)
    if path.is_dir():
        path = path / PLAN_FILE_NAME
    if not path.is_file():
        raise PlanningError(f"plan file not found: {path}")
    return path


def read_plan(path_or_dir: Path | str) -> Plan:
    """Load and validate a plan file (or the ``plan.json`` inside a directory).

    Raises :class:`PlanningError` listing every problem found (with its key path) when the file
    is missing, not JSON, of another version, or inconsistent (unknown chunk ids, missing meshes).
    """
    path = _locate(path_or_dir)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PlanningError(f"{path}: not a readable JSON plan file ({exc})") from exc
    if not isinstance(doc, dict):
        raise PlanningError(f"{path}: a plan file must hold a JSON object")
    r = _Reader(path)
    version = r.get(doc, "version", "", int)
    if version is not None and version != PLAN_FORMAT_VERSION:
        raise PlanningError(f"{path}: plan format version {version} is not supported "
                            f"(this ground station reads version {PLAN_FORMAT_VERSION}); "
                            "plan the mission again")
    mission = r.get(doc, "mission", "", str)
    settings_hash = doc.get("settings_hash", "")
    if not isinstance(settings_hash, str):
        r.fail("settings_hash", "expected a string")
        settings_hash = ""
    planes = _read_planes(r, doc)
    chunks = _read_chunks(r, doc, path.parent)
    order_raw = r.get(doc, "order", "", list) or []
    order = tuple(o for o in order_raw if isinstance(o, int) and not isinstance(o, bool))
    if len(order) != len(order_raw):
        r.fail("order", "expected a list of chunk ids")
    tree = r.get(doc, "tree", "", dict)
    _check_consistency(r, planes, chunks, order, tree)
    if r.problems:
        lines = "\n".join(f"  - {p}" for p in r.problems)
        raise PlanningError(f"{path}: {len(r.problems)} problem(s):\n{lines}")
    return Plan(mission_name=mission, planes=tuple(planes), chunks=tuple(chunks), order=order,
                tree=tree, settings_hash=settings_hash)


def _read_planes(r: _Reader, doc: dict) -> list[PlanPlane]:
    planes = []
    for i, p in enumerate(r.get(doc, "planes", "", list) or []):
        key = f"planes[{i}]"
        pid = r.get(p, "id", key, int)
        normal = r.vec3(p, "normal", key)
        origin = r.vec3(p, "origin", key)
        if normal is not None and abs(math.hypot(*normal) - 1.0) > 1e-6:
            r.fail(f"{key}.normal", "must be a unit vector")
        if pid is not None and normal is not None and origin is not None:
            planes.append(PlanPlane(pid, normal, origin))
    return planes


def _read_chunks(r: _Reader, doc: dict, base: Path) -> list[PlanChunk]:
    chunks = []
    for i, c in enumerate(r.get(doc, "chunks", "", list) or []):
        key = f"chunks[{i}]"
        cid = r.get(c, "id", key, int)
        mesh = r.get(c, "mesh", key, str)
        volume = r.get(c, "volume_m3", key, (int, float))
        seed = r.get(c, "seed", key, bool)
        faces = r.get(c, "positive_faces", key, int)
        order = r.get(c, "order", key, int)
        deps = r.get(c, "depends_on", key, list)
        bounds_raw = r.get(c, "bounds", key, list)
        mesh_path = None
        if mesh is not None:
            mesh_path = (base / mesh).resolve()
            if not mesh_path.is_file():
                r.fail(f"{key}.mesh", f"chunk mesh not found: {mesh_path}")
        if volume is not None and not volume > 0:
            r.fail(f"{key}.volume_m3", "must be > 0")
        if deps is not None and not all(isinstance(d, int) and not isinstance(d, bool)
                                        for d in deps):
            r.fail(f"{key}.depends_on", "expected a list of chunk ids")
            deps = None
        bounds = None
        if bounds_raw is not None:
            if len(bounds_raw) != 2:
                r.fail(f"{key}.bounds", "expected [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
            else:
                lo = r.as_vec3(bounds_raw[0], f"{key}.bounds[0]")
                hi = r.as_vec3(bounds_raw[1], f"{key}.bounds[1]")
                if lo is not None and hi is not None:
                    bounds = (lo, hi)
        values = (cid, mesh_path, volume, seed, faces, order, deps, bounds)
        if all(v is not None for v in values):
            chunks.append(PlanChunk(cid, mesh_path, float(volume), seed, faces, order,
                                    tuple(deps), bounds))
    return chunks


def _check_consistency(r: _Reader, planes: list[PlanPlane], chunks: list[PlanChunk],
                       order: tuple[int, ...], tree: dict | None) -> None:
    chunk_ids = [c.id for c in chunks]
    if len(set(chunk_ids)) != len(chunk_ids):
        r.fail("chunks", "chunk ids must be unique")
    plane_ids = [p.id for p in planes]
    if len(set(plane_ids)) != len(plane_ids):
        r.fail("planes", "plane ids must be unique")
    if sorted(order) != sorted(chunk_ids):
        r.fail("order", "must list every chunk id exactly once")
    for i, c in enumerate(chunks):
        if c.order < len(order) and order[c.order] != c.id:
            r.fail(f"chunks[{i}].order", f"position {c.order} in 'order' holds another chunk")
        for d in c.depends_on:
            if d not in chunk_ids:
                r.fail(f"chunks[{i}].depends_on", f"unknown chunk id {d}")
    if tree is not None:
        _check_tree(r, tree, "tree", set(plane_ids), set(chunk_ids))


def _check_tree(r: _Reader, node: Any, key: str, planes: set[int], chunks: set[int]) -> None:
    if not isinstance(node, dict):
        r.fail(key, "expected a table")
    elif "chunk" in node:
        if node["chunk"] not in chunks:
            r.fail(f"{key}.chunk", f"unknown chunk id {node['chunk']}")
    elif "parts" in node:
        parts = node["parts"]
        if not isinstance(parts, list) or not parts:
            r.fail(f"{key}.parts", "expected a non-empty list of nodes")
        else:
            for i, part in enumerate(parts):
                _check_tree(r, part, f"{key}.parts[{i}]", planes, chunks)
    elif {"plane", "left", "right"} <= node.keys():
        if node["plane"] not in planes:
            r.fail(f"{key}.plane", f"unknown plane id {node['plane']}")
        _check_tree(r, node["left"], f"{key}.left", planes, chunks)
        _check_tree(r, node["right"], f"{key}.right", planes, chunks)
    else:
        r.fail(key, "a node is {chunk}, {parts} or {plane, left, right}")
