"""Mission in, plan out: the planner's public entry points.

``plan_mission`` loads and checks the mesh, samples the candidate planes, runs the beam search,
rebuilds the BSP tree in the paper's order, derives P_ord and the chunk dependency graph, and
returns everything in memory; ``write_plan_outputs`` puts it on disk (plan.json, one STL per
chunk, chunks.png, bsp_tree.png). Nothing here prints: progress goes through a callback.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ..errors import PlanningError
from ..mission.schema import Mission
from .beam_search import BeamSearch, BeamSettings, ProgressCallback, SearchResult
from .bsp import OrderedPlane, build_bsp, in_order_chunks, order_planes_by_origin_z, relabel
from .chunk import Chunk
from .dependencies import CutFace, dependency_graph, respecting_order, violations
from .fleet_weight import FleetWeight, makespan_bound, print_time_estimate
from .heuristic import Weights
from .mesh_io import load_mesh, resolve_overlaps, to_manifold, to_trimesh
from .plan_file import (
    PLAN_FILE_NAME,
    PLAN_FORMAT_VERSION,
    Plan,
    PlanChunk,
    PlanPlane,
    read_plan,
    write_plan,
)
from .render import render_chunks, render_tree
from .sampling import CandidatePlanes, plane_families, sample_normals

ALGORITHM_VERSION = "beam-v2"  # v2: fit-first by even volumes, auto cut limit, seed fallback
CHUNK_DIR = "chunks"


@dataclass
class PlanResult:
    """A plan with its chunk meshes and how it was found (all in memory)."""

    plan: Plan
    chunk_meshes: dict[int, trimesh.Trimesh]
    mesh: trimesh.Trimesh
    search: SearchResult
    candidate_planes: int
    order_repaired: bool = False
    notes: list[str] = field(default_factory=list)
    mesh_name: str = ""

    def summary(self) -> str:
        """A few lines for the console."""
        p = self.plan
        volumes = [c.volume_m3 for c in p.chunks]
        seeds = sum(c.seed for c in p.chunks)
        s = self.search
        lines = [
            f"plan {p.mission_name!r}: {len(p.planes)} planes, {len(p.chunks)} chunks "
            f"({seeds} seeds), h = {s.best.h:.2f}",
            f"  chunk volume {min(volumes):.4f} .. {max(volumes):.4f} m^3, "
            f"total {sum(volumes):.4f} m^3 (mesh {self.mesh.volume:.4f} m^3)",
            f"  P_ord {' '.join(f'C{c}' for c in p.order)}",
            f"  search {s.iterations} iterations, {s.candidates_evaluated} candidate cuts "
            f"({self.candidate_planes} planes) in {s.wall_time_s:.2f} s",
        ]
        if p.fleet:
            f = p.fleet
            lines.append(f"  fleet of {f['uavs']}: estimated print {f['sequential_s']:.0f} s, "
                         f"makespan bound {f['parallel_bound_s']:.0f} s (chain "
                         f"{f['critical_chain_s']:.0f} s), separation estimate "
                         f"{f['clique_s']:.0f} s")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def resolve_mesh(mission: Mission, mesh_path: Path | str | None, units: str | None
                 ) -> tuple[Path, str]:
    """The mesh file and unit to plan: the mission's unless overridden."""
    path = Path(mesh_path) if mesh_path is not None else mission.mesh.path
    return path, units or mission.mesh.units


def plan_settings_hash(mission: Mission, mesh_path: Path | str | None = None,
                       seed: int | None = None, units: str | None = None) -> str:
    """A digest of everything the plan depends on: mesh bytes and all planning settings."""
    path, unit = resolve_mesh(mission, mesh_path, units)
    digest = hashlib.sha256()
    try:
        digest.update(path.read_bytes())
    except OSError:
        digest.update(str(path).encode())
    search = dataclasses.asdict(mission.search)
    if seed is not None:
        search["seed"] = seed
    if search.get("g_fleet"):  # the fleet-aware term also depends on the fleet and its spacing
        search["fleet"] = dataclasses.asdict(fleet_weight(mission))
    else:  # off: plans made before the term existed keep their hash
        search.pop("g_fleet", None)
    settings = {
        "format": PLAN_FORMAT_VERSION, "algorithm": ALGORITHM_VERSION, "units": unit,
        "offset": list(mission.mesh.offset), "on_floor": mission.mesh.on_floor,
        "search": search, "phi_max": mission.phi_max,
        "loads": sorted(u.material_m3 for u in mission.fleet.uavs),
    }
    digest.update(json.dumps(settings, sort_keys=True, default=str).encode())
    return digest.hexdigest()


def load_cached_plan(out_dir: Path | str, expected_hash: str) -> Plan | None:
    """The plan in ``out_dir`` if it was made from the same mesh and settings, else None."""
    path = Path(out_dir) / PLAN_FILE_NAME
    if not path.is_file():
        return None
    try:
        plan = read_plan(path)
    except PlanningError:
        return None
    return plan if plan.settings_hash == expected_hash else None


def plan_mission(mission: Mission, mesh_path: Path | str | None = None, seed: int | None = None,
                 progress: ProgressCallback | None = None, units: str | None = None
                 ) -> PlanResult:
    """Decompose the mission's mesh (or ``mesh_path``) into chunks and a print order."""
    path, unit = resolve_mesh(mission, mesh_path, units)
    mesh = load_mesh(path, unit, mission.mesh.offset, mission.mesh.on_floor)
    solid, overlap_note = resolve_overlaps(to_manifold(mesh))
    if overlap_note is not None:
        mesh = to_trimesh(solid)
    search = mission.search
    if not mission.fleet.uavs:
        raise PlanningError("the fleet has no UAV to print with")
    largest = max(u.material_m3 for u in mission.fleet.uavs)
    if largest <= search.min_chunk_volume:
        raise PlanningError(
            f"no chunk can both fit a UAV (less than the largest load, {largest:g} m^3) and "
            f"reach [search].min_chunk_volume = {search.min_chunk_volume:g} m^3: lower "
            "min_chunk_volume or carry more material (material_m3)")
    use_seed = search.seed if seed is None else int(seed)
    seeds = [use_seed + i for i in range(search.restarts)]
    proxy, proxy_note = _proxy(solid, mesh)
    if proxy is not None:
        beam, result, planes, notes = _proxy_search(mission, mesh, solid, proxy, use_seed,
                                                    progress)
        notes.insert(0, proxy_note)
    elif len(seeds) == 1:
        beam, result, planes, notes = _search(mission, mesh, solid, use_seed, progress,
                                              FALLBACK_SEEDS)
    else:
        beam, result, planes, notes = _multi_start(mission, path, unit, mesh, solid, seeds)
    plan, meshes, repaired, assembly_notes = _assemble(mission, result, planes)
    notes = ([overlap_note] if overlap_note else []) + notes + assembly_notes
    plan = dataclasses.replace(plan, settings_hash=plan_settings_hash(mission, path, use_seed,
                                                                      unit))
    return PlanResult(plan=plan, chunk_meshes=meshes, mesh=mesh, search=result,
                      candidate_planes=len(planes), order_repaired=repaired, notes=notes,
                      mesh_name=path.name)


def _search(mission: Mission, mesh: trimesh.Trimesh, solid, seed: int,
            progress: ProgressCallback | None = None, fallback_seeds: int = 0
            ) -> tuple[BeamSearch, SearchResult, CandidatePlanes, list[str]]:
    """One beam search from one seed: the paper's ranking, then fit-first if it dead-ends,
    then (``fallback_seeds`` > 0) fit-first over the candidates of the next seeds.

    Why the other seeds: on shells the fit-first search can still run out of cuts that leave
    no sliver; whether it does hangs on the sampled normals, so a few other samples make a
    dead end on a feasible mesh unlikely. Each retry is said in the plan's notes.
    """
    beam, planes = _search_setup(mission, mesh, solid, seed, progress)
    try:
        return beam, beam.run(), planes, []
    except PlanningError:
        pass  # the fit-first search's own failure, closer to a plan, is the one reported
    note = ("the paper's heuristic found no tree whose chunks all fit a UAV; planned with the "
            "fit-first ranking (excess volume over the largest load first, then even chunk "
            "volumes, then h)")
    fit_limit = cut_limit(mission.search.max_cuts, float(mesh.volume),
                          max(u.material_m3 for u in mission.fleet.uavs))
    tried: list[int] = []
    failure: PlanningError | None = None
    for retry in [seed] + [seed + k for k in range(1, fallback_seeds + 1)]:
        if retry != seed:
            beam, planes = _search_setup(mission, mesh, solid, retry, progress)
        beam.settings = dataclasses.replace(beam.settings, max_cuts=fit_limit)
        try:
            result = beam.run(fit_first=True)
        except PlanningError as exc:
            failure = failure or exc
            tried.append(retry)
            continue
        notes = [note]
        if retry != seed:
            notes.append(f"seed {seed}'s candidate planes dead-ended (every cut left a sliver "
                         f"or the cuts ran out); planned over the candidates of seed {retry}")
        return beam, result, planes, notes
    also = (f" (also ranked fit-first over the candidates of seeds {tried[0]}..{tried[-1]})"
            if len(tried) > 1 else " (also ranked fit-first)")
    assert failure is not None
    raise PlanningError(failure.message + also) from None


AUTO_MIN_CUTS = 12   # [search].max_cuts = 0: at least this many cuts...
AUTO_MAX_CUTS = 64   # ...and at most this many (a chunk tracks up to 64 cut planes)
FALLBACK_SEEDS = 3   # a single-seed search that dead-ends retries fit-first from this many more


def cut_limit(max_cuts: int, volume: float, max_load: float) -> int:
    """The fit-first search's cut limit: ``max_cuts``, or for 0 (auto) one cut per chunk the
    fleet needs at least (volume / largest load), never fewer than 12 nor more than 64. The
    paper's ranking gets 12 in auto mode: more do not help it where it dead-ends (it keeps
    cutting seed slivers off a shell; the tank fails with 40 cuts from every seed tried).

    Why one per chunk: a plane cutting a convex solid multiplies its pieces, so 12 are plenty
    for a solid; on a thin shell (a tank, a ring) each plane adds only a few pieces, and the
    fit-first search of the tank needs 10 to 16 cuts for its 26 chunks.
    """
    if max_cuts > 0:
        return max_cuts
    needed = int(math.floor(volume / max_load)) + 1
    return min(AUTO_MAX_CUTS, max(AUTO_MIN_CUTS, needed))


def _search_setup(mission: Mission, mesh: trimesh.Trimesh, solid, seed: int,
                  progress: ProgressCallback | None = None
                  ) -> tuple[BeamSearch, CandidatePlanes]:
    """The candidate planes of ``seed`` and a search over them."""
    search = mission.search
    normals = sample_normals(search.normals, mission.phi_max, seed)
    planes = plane_families(np.asarray(mesh.vertices), normals, search.plane_spacing)
    if len(planes) == 0:
        raise PlanningError(f"no candidate plane: the mesh is thinner than the plane spacing "
                            f"{search.plane_spacing} m along every sampled normal")
    return _beam(mission, mesh, solid, planes, progress), planes


def _beam(mission: Mission, mesh: trimesh.Trimesh, solid, planes: CandidatePlanes,
          progress: ProgressCallback | None = None) -> BeamSearch:
    """A search of ``solid`` over given candidate planes (those of ``mesh``'s vertices)."""
    search = mission.search
    extent = float(np.max(mesh.extents))
    tolerance = 1e-7 * max(extent, 1.0)
    weights = Weights(search.g_disp, search.g_part, search.g_faces,
                      max(u.material_m3 for u in mission.fleet.uavs))
    # the paper's ranking gets the auto minimum; only the fit-first fallback more (_search)
    settings = BeamSettings(search.w_inner, search.w_outer, search.max_cuts or AUTO_MIN_CUTS,
                            search.min_chunk_volume, tolerance)
    _set_threads(search.workers)
    return BeamSearch(solid, planes, weights, settings, progress, fleet_weight(mission))


def fleet_weight(mission: Mission) -> FleetWeight:
    """The fleet-aware term of the mission's search: its gain, the fleet's size, and how far
    apart two chunks must be to print at once (the separation plus two UAV bodies)."""
    return FleetWeight(mission.search.g_fleet, len(mission.fleet.uavs),
                       mission.run.separation + 2 * mission.run.body_radius)


PROXY_TRIANGLES = 20000    # above this, candidates are scored on a simplified copy of the mesh
PROXY_TOLERANCES = (1.5e-3, 5e-4, 1.5e-4)  # simplification, as fractions of the extent
PROXY_VOLUME_ERROR = 0.005  # a proxy whose volume is off by more than this is not used
PROXY_MAX_FRACTION = 0.5    # nor one that keeps more than this fraction of the triangles
PROXY_MARGINS = (0.02, 0.05, 0.1)  # loads and sliver limit tightened on the proxy, in turn


def _proxy(solid, mesh: trimesh.Trimesh):
    """A simplified copy of a large solid to score candidates on, and a note; (None, None)
    when the mesh is small or no copy is faithful (volume off by more than 0.5 %) and small.

    Tolerances are tried coarse to fine: a refined tank simplified at 0.15 % of its extent
    lost 0.8 % of its volume (the facets cut into its curved walls) and used to fall to a
    search of the full 400k triangles (minutes, over 1.5 GB); at 0.05 % it kept 954 triangles
    within 0.01 %.
    """
    if solid.num_tri() <= PROXY_TRIANGLES:
        return None, None
    for tolerance in PROXY_TOLERANCES:
        proxy = solid.simplify(tolerance * float(np.max(mesh.extents)))
        if proxy.is_empty() or proxy.num_tri() > PROXY_MAX_FRACTION * solid.num_tri():
            break  # finer tolerances simplify less still
        error = abs(proxy.volume() - solid.volume()) / solid.volume()
        if error <= PROXY_VOLUME_ERROR:
            return proxy, (f"candidates scored on a simplified copy ({proxy.num_tri()} of "
                           f"{solid.num_tri()} triangles, volume within {100 * error:.2g} %); "
                           "the chosen cuts were made on the full mesh")
    return None, None


def _proxy_search(mission: Mission, mesh: trimesh.Trimesh, solid, proxy, seed: int,
                  progress: ProgressCallback | None
                  ) -> tuple[BeamSearch, SearchResult, CandidatePlanes, list[str]]:
    """Search on the proxy with loads and sliver limit tightened by a margin, then cut the
    full mesh by the chosen planes; if the exact chunks break a limit, again with a wider
    margin; if none fits, search the full mesh (slow, but never a plan that does not fit).

    The proxy search falls back to other seeds' candidates like a full one; those planes are
    the same for the proxy and the full mesh (both sampled on the full mesh's vertices).
    """
    start = time.perf_counter()
    broken = ""
    for margin in PROXY_MARGINS:
        tight = dataclasses.replace(
            mission,
            fleet=dataclasses.replace(mission.fleet, uavs=[
                dataclasses.replace(u, material_m3=u.material_m3 * (1 - margin))
                for u in mission.fleet.uavs]),
            search=dataclasses.replace(mission.search, min_chunk_volume=(
                mission.search.min_chunk_volume * (1 + margin))))
        try:
            _, coarse, planes, notes = _search(tight, mesh, proxy, seed, progress,
                                               FALLBACK_SEEDS)
        except PlanningError as exc:
            broken = f"the proxy's search found no plan ({exc.message})"
            break
        full = _beam(mission, mesh, solid, planes)
        best = full.replay(coarse.best.plane_ids)
        smallest = min(c.volume for c in best.chunks)
        if best.terminal and smallest >= mission.search.min_chunk_volume:
            if margin != PROXY_MARGINS[0]:
                notes.append(f"{broken}; planned with the proxy's limits {100 * margin:g} % "
                             "tighter")
            result = dataclasses.replace(coarse, best=best, beam=(best,),
                                         wall_time_s=time.perf_counter() - start)
            return full, result, planes, notes
        broken = (f"the proxy's plan at a {100 * margin:g} % margin did not fit once cut "
                  f"exactly (largest chunk {best.max_volume:.4g} m^3, smallest "
                  f"{smallest:.4g} m^3)")
    beam, result, planes, more = _search(mission, mesh, solid, seed, progress, FALLBACK_SEEDS)
    return beam, result, planes, more + [f"{broken}; searched the full mesh"]


def _seed_outcome(mission: Mission, path: Path, unit: str, seed: int
                  ) -> tuple[int, float, tuple[int, ...], list[str]] | tuple[int, str]:
    """One restart in a worker process: the best tree's score and cuts, or why it failed."""
    mesh = load_mesh(path, unit, mission.mesh.offset, mission.mesh.on_floor)
    solid, overlap = resolve_overlaps(to_manifold(mesh))
    if overlap is not None:
        mesh = to_trimesh(solid)
    try:
        _, result, _, notes = _search(mission, mesh, solid, seed)
    except PlanningError as exc:
        return seed, exc.message
    return seed, result.best.h, result.best.plane_ids, notes


def _multi_start(mission: Mission, path: Path, unit: str, mesh: trimesh.Trimesh, solid,
                 seeds: list[int]
                 ) -> tuple[BeamSearch, SearchResult, CandidatePlanes, list[str]]:
    """Searches from several seeds on two processes; the best plan (lowest h, then fewest
    planes, then lowest seed) is rebuilt here by exact cuts. Why: one seed's result hangs on
    knife-edge ties of its random normals; the best of several is much steadier."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    start = time.perf_counter()
    context = multiprocessing.get_context("spawn")  # numba's threads do not survive a fork
    with ProcessPoolExecutor(max_workers=min(2, len(seeds)), mp_context=context) as pool:
        outcomes = list(pool.map(_seed_outcome, [mission] * len(seeds), [path] * len(seeds),
                                 [unit] * len(seeds), seeds))
    found = [o for o in outcomes if len(o) == 4]
    if not found:
        raise PlanningError(f"none of the {len(seeds)} restarts found a plan; seed "
                            f"{outcomes[0][0]}: {outcomes[0][1]}")
    seed, _, plane_ids, notes = min(found, key=lambda o: (round(o[1], 6), len(o[2]), o[0]))
    beam, planes = _search_setup(mission, mesh, solid, seed)
    best = beam.replay(plane_ids)
    elapsed = time.perf_counter() - start
    result = SearchResult(best=best, beam=(best,), iterations=len(plane_ids),
                          candidates_evaluated=0, chunks_evaluated=0, wall_time_s=elapsed,
                          best_h_per_iteration=())
    failed = len(seeds) - len(found)
    notes = [f"best of {len(seeds)} restarts: seed {seed}"
             + (f" ({failed} found no plan)" if failed else "")] + notes
    return beam, result, planes, notes


def _set_threads(workers: int) -> None:
    import numba

    limit = numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(min(workers, limit) if workers > 0 else limit)


def _assemble(mission: Mission, result: SearchResult, planes: CandidatePlanes
              ) -> tuple[Plan, dict[int, trimesh.Trimesh], bool, list[str]]:
    """Reorder the cuts by origin z, build the BSP tree, number chunks in P_ord, add the DAG."""
    best = result.best
    chunks: list[Chunk] = list(best.chunks)
    used = list(best.plane_ids)
    ordered = [OrderedPlane(planes.normal(j), float(planes.offsets[j]), planes.origins[j])
               for j in used]
    z_order = order_planes_by_origin_z(ordered)
    tree = build_bsp([c.centroid for c in chunks], ordered, z_order)
    leaf_order = in_order_chunks(tree)
    chunk_id = {index: new for new, index in enumerate(leaf_order)}
    plane_id = {index: new for new, index in enumerate(z_order)}
    candidate_to_plane = {j: plane_id[i] for i, j in enumerate(used)}
    faces = [CutFace(chunk_id[i], candidate_to_plane[j], c.side_of(j), c.face_triangles(j))
             for i, c in enumerate(chunks) for j in c.plane_ids]
    normals = {plane_id[i]: ordered[i].normal for i in range(len(ordered))}
    depends = dependency_graph(faces, normals, len(chunks))
    p_ord = list(range(len(chunks)))
    notes: list[str] = []
    broken = violations(p_ord, depends)
    repaired = bool(broken)
    if broken:
        p_ord = respecting_order(p_ord, depends)
        notes.append(f"the in-order P_ord put {len(broken)} chunk(s) before a chunk they rest on "
                     f"({', '.join(f'C{a} before C{b}' for a, b in broken[:5])}); reordered")
    position = {c: i for i, c in enumerate(p_ord)}
    plan_planes = tuple(
        PlanPlane(plane_id[i], _tuple(ordered[i].normal), _tuple(ordered[i].origin))
        for i in sorted(range(len(ordered)), key=plane_id.__getitem__))
    meshes: dict[int, trimesh.Trimesh] = {}
    plan_chunks = []
    for index, chunk in sorted(enumerate(chunks), key=lambda item: chunk_id[item[0]]):
        cid = chunk_id[index]
        mesh = to_trimesh(chunk.solid)
        meshes[cid] = mesh
        lo, hi = chunk.vertices.min(axis=0), chunk.vertices.max(axis=0)
        plan_chunks.append(PlanChunk(
            id=cid, mesh_path=Path(CHUNK_DIR) / f"chunk_{cid:03d}.stl", volume_m3=chunk.volume,
            seed=chunk.seed, positive_faces=chunk.positive_faces, order=position[cid],
            depends_on=depends[cid], bounds=(_tuple(lo), _tuple(hi))))
    plan_chunks, fleet = _fleet_estimates(mission, plan_chunks)
    plan = Plan(mission_name=mission.name, planes=plan_planes, chunks=tuple(plan_chunks),
                order=tuple(p_ord), tree=relabel(tree, chunk_id, plane_id), fleet=fleet)
    return plan, meshes, repaired, notes


def _fleet_estimates(mission: Mission, chunks: list[PlanChunk]
                     ) -> tuple[list[PlanChunk], dict]:
    """Each chunk's estimated print time, and the plan's bounds on the makespan of the
    mission's fleet (see :func:`fleet_weight.makespan_bound`)."""
    times = [print_time_estimate(c.volume_m3, c.bounds[1][2] - c.bounds[0][2], mission.slicer)
             for c in chunks]
    chunks = [dataclasses.replace(c, print_time_s=round(t, 1)) for c, t in zip(chunks, times)]
    weight = fleet_weight(mission)
    bound = makespan_bound(times, {c.id: c.depends_on for c in chunks},
                           np.array([c.bounds[0] for c in chunks]),
                           np.array([c.bounds[1] for c in chunks]), weight)
    return chunks, {"uavs": weight.uavs, "clearance_m": weight.clearance,
                    **{k: round(v, 1) for k, v in bound.items()}}


def _tuple(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def write_plan_outputs(result: PlanResult, out_dir: Path | str) -> Plan:
    """Write plan.json, ``chunks/chunk_NNN.stl``, chunks.png and bsp_tree.png into ``out_dir``;
    return the plan as read back (chunk paths absolute)."""
    out_dir = Path(out_dir)
    chunk_dir = out_dir / CHUNK_DIR
    try:
        chunk_dir.mkdir(parents=True, exist_ok=True)
        for stale in chunk_dir.glob("chunk_*.stl"):
            stale.unlink()
        for chunk in result.plan.chunks:
            result.chunk_meshes[chunk.id].export(out_dir / chunk.mesh_path)
    except OSError as exc:
        raise PlanningError(f"cannot write the plan into {out_dir}: {exc}") from None
    write_plan(result.plan, out_dir)
    render_chunks(result.plan, result.chunk_meshes, out_dir / "chunks.png", result.mesh_name)
    render_tree(result.plan, out_dir / "bsp_tree.png")
    return read_plan(out_dir)


def phi_of(normal: tuple[float, float, float]) -> float:
    """Polar angle of a plane normal from +z (radians)."""
    return math.acos(max(-1.0, min(1.0, normal[2] / math.hypot(*normal))))
