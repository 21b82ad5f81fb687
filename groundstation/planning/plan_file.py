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
from typing import Any, ClassVar

from sitl_emulator.settings import Messages, Problem, Section, section, setting, validate_file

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
    print_time_s: float | None = None  # estimated before slicing (fleet_weight)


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
    # the mission's fleet: size and lower bounds on its makespan (s), from the estimated print
    # times (fleet_weight.makespan_bound); None in plans made before it existed
    fleet: dict | None = field(default=None, hash=False, compare=False)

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
            **({} if c.print_time_s is None else {"print_time_s": float(c.print_time_s)}),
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
        **({} if plan.fleet is None else {"fleet": plan.fleet}),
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


class _Words(Messages):
    """How plan.json problems have always been worded."""

    def required(self) -> str:
        return "missing"

    def integer(self, raw: Any) -> str:
        return "expected an integer"

    def number(self, raw: Any) -> str:
        return "expected an integer or a number"

    def string(self, raw: Any) -> str:
        return "expected a string"

    def boolean(self, raw: Any) -> str:
        return "expected true or false"

    def array(self, raw: Any) -> str:
        return "expected a list"

    tables = array

    def table(self, raw: Any) -> str:
        return "expected a table"

    def bound(self, op: str, bound: float, value: float) -> str:
        return f"must be {op} {bound:g}"

    def vector(self, tp: Any, raw: Any, length: int | None, meta: dict) -> list[Problem]:
        return [] if _is_vec3(raw) else [("", "expected 3 finite numbers")]


def _is_vec3(value: Any) -> bool:
    return (isinstance(value, list) and len(value) == 3
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
            and all(math.isfinite(x) for x in value))


def _ids(raw: Any) -> list[str]:
    if not isinstance(raw, list):
        return ["expected a list"]
    if not all(isinstance(d, int) and not isinstance(d, bool) for d in raw):
        return ["expected a list of chunk ids"]
    return []


class _Doc(Section):
    MESSAGES: ClassVar[Messages] = _Words()


@section(unknown_keys="ignore")
class _PlaneDoc(_Doc):
    id: int = setting()
    normal: Vec3 = setting()
    origin: Vec3 = setting()

    @classmethod
    def read_normal(cls, raw: Any) -> list[str]:
        if not _is_vec3(raw):
            return ["expected 3 finite numbers"]
        return [] if abs(math.hypot(*raw) - 1.0) <= 1e-6 else ["must be a unit vector"]


@section(unknown_keys="ignore")
class _ChunkDoc(_Doc):
    id: int = setting()
    mesh: str = setting()
    volume_m3: float = setting(gt=0)
    seed: bool = setting()
    positive_faces: int = setting()
    order: int = setting()
    depends_on: list[int] = setting()
    bounds: list[Vec3] = setting()
    print_time_s: float | None = setting(None, ge=0)

    read_depends_on = classmethod(lambda cls, raw: _ids(raw))

    @classmethod
    def read_bounds(cls, raw: Any) -> list[str | Problem]:
        if not isinstance(raw, list):
            return ["expected a list"]
        if len(raw) != 2:
            return ["expected [[xmin, ymin, zmin], [xmax, ymax, zmax]]"]
        return [(f"[{i}]", "expected 3 finite numbers") for i, v in enumerate(raw)
                if not _is_vec3(v)]


@section(unknown_keys="ignore")
class _PlanDoc(_Doc):
    """The top level; planes and chunks are read one by one (:func:`read_plan`) so that the
    consistency rules still run over the valid ones when another is broken."""

    version: int = setting()
    mission: str = setting()
    planes: list[Any] = setting()
    chunks: list[Any] = setting()
    order: list[int] = setting()
    tree: dict[str, Any] = setting()
    settings_hash: str = setting("")
    fleet: dict[str, Any] | None = setting(None)

    read_order = classmethod(lambda cls, raw: _ids(raw))
    read_planes = classmethod(lambda cls, raw: [] if isinstance(raw, list) else ["expected a list"])
    read_chunks = read_planes

    @classmethod
    def read_tree(cls, raw: Any) -> list[str]:
        return [] if isinstance(raw, dict) else ["expected a table"]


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
    version = doc.get("version")
    if isinstance(version, int) and not isinstance(version, bool) \
            and version != PLAN_FORMAT_VERSION:
        raise PlanningError(f"{path}: plan format version {version} is not supported "
                            f"(this ground station reads version {PLAN_FORMAT_VERSION}); "
                            "plan the mission again")
    top, problems = validate_file(_PlanDoc, doc, path.parent)
    planes = []
    for i, raw in enumerate(_list(doc.get("planes"))):
        plane, found = validate_file(_PlaneDoc, raw, path.parent, ("planes", i))
        problems += found
        if plane is not None:
            planes.append(PlanPlane(plane.id, plane.normal, plane.origin))
    chunks = []
    for i, raw in enumerate(_list(doc.get("chunks"))):
        chunk, found = validate_file(_ChunkDoc, raw, path.parent, ("chunks", i))
        mesh = raw.get("mesh") if isinstance(raw, dict) else None
        mesh_path = (path.parent / mesh).resolve() if isinstance(mesh, str) else None
        if mesh_path is not None and not mesh_path.is_file():
            found.append(f"chunks[{i}].mesh: chunk mesh not found: {mesh_path}")
        problems += sorted(found, key=_chunk_key_order)
        if chunk is not None and mesh_path is not None:
            chunks.append(PlanChunk(chunk.id, mesh_path, chunk.volume_m3, chunk.seed,
                                    chunk.positive_faces, chunk.order, tuple(chunk.depends_on),
                                    (chunk.bounds[0], chunk.bounds[1]), chunk.print_time_s))
    order = tuple(o for o in _list(doc.get("order"))
                  if isinstance(o, int) and not isinstance(o, bool))
    tree = doc.get("tree") if isinstance(doc.get("tree"), dict) else None
    consistency: list[Problem] = []
    _check_consistency(consistency, planes, chunks, order, tree)
    problems += [f"{key}: {message}" for key, message in consistency]
    if problems:
        lines = "\n".join(f"  - {p}" for p in problems)
        raise PlanningError(f"{path}: {len(problems)} problem(s):\n{lines}")
    return Plan(mission_name=top.mission, planes=tuple(planes), chunks=tuple(chunks),
                order=order, tree=tree, settings_hash=top.settings_hash, fleet=top.fleet)


def _list(value: Any) -> list:
    return value if isinstance(value, list) else []


_CHUNK_KEYS = list(_ChunkDoc.__pydantic_fields__)


def _chunk_key_order(line: str) -> int:
    """Problems of one chunk in the order of its keys, as the file reads."""
    key = line.split(": ", 1)[0].split("].", 1)[-1].split("[", 1)[0]
    return _CHUNK_KEYS.index(key) if key in _CHUNK_KEYS else len(_CHUNK_KEYS)


def _check_consistency(problems: list[Problem], planes: list[PlanPlane],
                       chunks: list[PlanChunk], order: tuple[int, ...],
                       tree: dict | None) -> None:
    chunk_ids = [c.id for c in chunks]
    if len(set(chunk_ids)) != len(chunk_ids):
        problems.append(("chunks", "chunk ids must be unique"))
    plane_ids = [p.id for p in planes]
    if len(set(plane_ids)) != len(plane_ids):
        problems.append(("planes", "plane ids must be unique"))
    if sorted(order) != sorted(chunk_ids):
        problems.append(("order", "must list every chunk id exactly once"))
    for i, c in enumerate(chunks):
        if c.order < len(order) and order[c.order] != c.id:
            problems.append((f"chunks[{i}].order",
                             f"position {c.order} in 'order' holds another chunk"))
        for d in c.depends_on:
            if d not in chunk_ids:
                problems.append((f"chunks[{i}].depends_on", f"unknown chunk id {d}"))
    if tree is not None:
        _check_tree(problems, tree, "tree", set(plane_ids), set(chunk_ids))


def _check_tree(problems: list[Problem], node: Any, key: str, planes: set[int],
                chunks: set[int]) -> None:
    def fail(where: str, message: str) -> None:
        problems.append((where, message))

    if not isinstance(node, dict):
        fail(key, "expected a table")
    elif "chunk" in node:
        if node["chunk"] not in chunks:
            fail(f"{key}.chunk", f"unknown chunk id {node['chunk']}")
    elif "parts" in node:
        parts = node["parts"]
        if not isinstance(parts, list) or not parts:
            fail(f"{key}.parts", "expected a non-empty list of nodes")
        else:
            for i, part in enumerate(parts):
                _check_tree(problems, part, f"{key}.parts[{i}]", planes, chunks)
    elif {"plane", "left", "right"} <= node.keys():
        if node["plane"] not in planes:
            fail(f"{key}.plane", f"unknown plane id {node['plane']}")
        _check_tree(problems, node["left"], f"{key}.left", planes, chunks)
        _check_tree(problems, node["right"], f"{key}.right", planes, chunks)
    else:
        fail(key, "a node is {chunk}, {parts} or {plane, left, right}")
