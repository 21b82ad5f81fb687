"""Benchmark of the mesh decomposition planner: ``python benchmarks/decompose.py``.

Plans the paper mission (hollow rectangle, 64 normals, planes every 0.05 m, W = 4/4) and a
generated hemispherical dome shell of about 52k triangles with the same search settings, and
prints one JSON line at the end: wall times, candidate cuts evaluated per second (only cuts that
meet at least one chunk are counted) and the process's peak resident memory. The large case, a
dome shell of about 407k triangles (candidates scored on a simplified proxy, the chosen cuts made
on the full mesh), runs in a child process of its own so its wall time and peak memory are its
own: ``large_triangles``, ``large_wall_s`` (mesh file to plan, loading included),
``large_peak_rss_mb``. A second large case, the issue's tank shell (radius 1.5 m, height 1 m,
0.1 m walls) refined to about 400k triangles and planned with the paper mission's settings and
loads as they are (the fit-first fallback plans it), gives ``large_tank_*``. ``--large-only``
(``--large-tank-only``) runs just that case.
"""

from __future__ import annotations

import dataclasses
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "missions" / "meshes"))

from generate import _to_trimesh, dome_shell, tank  # noqa: E402

from groundstation.mission import load_mission  # noqa: E402
from groundstation.planning import plan_mission  # noqa: E402


def warm_up() -> float:
    """Compile (or load from numba's cache) the cut kernel so it is not timed as planning."""
    import numpy as np

    from groundstation.planning.chunk import ScoreWeights, make_chunk
    from groundstation.planning.mesh_io import to_manifold
    from groundstation.planning.sampling import plane_families, sample_normals

    start = time.perf_counter()
    mesh = dome_shell(1.0, 0.1, 16)
    planes = plane_families(mesh.vertices, sample_normals(2, 0.5, 0), 0.2)
    make_chunk(to_manifold(mesh), planes, (), (), 1e-9).stats(planes, ScoreWeights(1, 1, 1e-9))
    np.zeros(1)
    return time.perf_counter() - start


def run(mission, mesh_path=None) -> dict:
    start = time.perf_counter()
    cpu = time.process_time()
    result = plan_mission(mission, mesh_path=mesh_path)
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu
    s = result.search
    return {
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),  # every thread of this process: the cost on a busy machine
        "search_s": round(s.wall_time_s, 3),
        "candidates": s.candidates_evaluated,
        "candidates_per_s": round(s.candidates_evaluated / max(s.wall_time_s, 1e-9)),
        "candidate_planes": result.candidate_planes,
        "iterations": s.iterations,
        "chunks_scored": s.chunks_evaluated,
        "triangles": int(len(result.mesh.faces)),
        "planes": len(result.plan.planes),
        "chunks": len(result.plan.chunks),
        "seeds": sum(c.seed for c in result.plan.chunks),
    }


LARGE_SEGMENTS = 900  # 406,800 triangles


def scaled_mission(paper, mesh, name: str):
    """The paper's search with loads scaled to the mesh volume (as many chunks as the paper)."""
    scale = float(mesh.volume) / 0.38
    fleet = dataclasses.replace(paper.fleet, uavs=[
        dataclasses.replace(u, material_m3=u.material_m3 * scale) for u in paper.fleet.uavs])
    return dataclasses.replace(paper, name=name, fleet=fleet)


def large_case() -> dict:
    """Plan the ~407k-triangle dome shell from its file; run in a child process."""
    paper = load_mission(ROOT / "missions" / "paper_rectangle.toml")
    with tempfile.TemporaryDirectory() as tmp:
        mesh = dome_shell(1.0, 0.1, LARGE_SEGMENTS)
        path = Path(tmp) / "large_dome.stl"
        mesh.export(path)
        mission = scaled_mission(paper, mesh, "large_dome")
        del mesh
        figures = run(mission, path)
    figures["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    return figures


def large_tank_case() -> dict:
    """Plan the ~400k-triangle tank from its file with the paper's loads; in a child process."""
    from groundstation.planning.mesh_io import to_manifold

    paper = load_mission(ROOT / "missions" / "paper_rectangle.toml")
    with tempfile.TemporaryDirectory() as tmp:
        mesh = _to_trimesh(to_manifold(tank(1.5, 1.0, 0.1, 256)).refine(14))
        path = Path(tmp) / "large_tank.stl"
        mesh.export(path)
        del mesh
        figures = run(paper, path)
    figures["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    return figures


def child(flag: str) -> dict:
    """One large case in a process of its own, so its peak memory is its own."""
    out = subprocess.run([sys.executable, __file__, flag], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    if "--large-only" in sys.argv:
        print(json.dumps(large_case()), flush=True)
        return
    if "--large-tank-only" in sys.argv:
        print(json.dumps(large_tank_case()), flush=True)
        return
    compile_s = warm_up()
    paper = load_mission(ROOT / "missions" / "paper_rectangle.toml")
    paper_figures = run(paper)
    print("paper mission:", paper_figures, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        dome = dome_shell(1.0, 0.1, 320)
        dome_path = Path(tmp) / "dome.stl"
        dome.export(dome_path)
        # Same search; loads scaled with the volume so the fleet asks for as many chunks.
        dome_mission = scaled_mission(paper, dome, "dome_shell")
        dome_figures = run(dome_mission, dome_path)
        print("dome shell:", dome_figures, flush=True)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    large = child("--large-only")
    print("large dome shell:", large, flush=True)
    large_tank = child("--large-tank-only")
    print("large tank:", large_tank, flush=True)
    print(json.dumps({
        "benchmark": "decompose",
        "kernel_compile_or_cache_load_s": round(compile_s, 3),
        "paper_wall_s": paper_figures["wall_s"],
        "paper_cpu_s": paper_figures["cpu_s"],
        "paper_candidates_per_s": paper_figures["candidates_per_s"],
        "paper_candidates": paper_figures["candidates"],
        "paper_planes": paper_figures["planes"],
        "paper_chunks": paper_figures["chunks"],
        "dome_triangles": dome_figures["triangles"],
        "dome_wall_s": dome_figures["wall_s"],
        "dome_cpu_s": dome_figures["cpu_s"],
        "dome_candidates_per_s": dome_figures["candidates_per_s"],
        "dome_planes": dome_figures["planes"],
        "dome_chunks": dome_figures["chunks"],
        "peak_rss_mb": round(peak_mb, 1),
        "large_triangles": large["triangles"],
        "large_wall_s": large["wall_s"],
        "large_cpu_s": large["cpu_s"],
        "large_peak_rss_mb": large["peak_rss_mb"],
        "large_planes": large["planes"],
        "large_chunks": large["chunks"],
        "large_tank_triangles": large_tank["triangles"],
        "large_tank_wall_s": large_tank["wall_s"],
        "large_tank_cpu_s": large_tank["cpu_s"],
        "large_tank_peak_rss_mb": large_tank["peak_rss_mb"],
        "large_tank_planes": large_tank["planes"],
        "large_tank_chunks": large_tank["chunks"],
    }))


if __name__ == "__main__":
    main()
