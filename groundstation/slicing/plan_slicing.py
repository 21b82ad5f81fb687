"""Slice every chunk of a plan and write the per-chunk files and the summary table.

Per chunk ``NNN`` (the chunk id) in the output folder: ``chunk_NNN.gcode``,
``chunk_NNN_path.npz`` and ``chunk_NNN_path.csv`` (the timed UAV path, see ``docs/slicing.md``),
``chunk_NNN_toolpath.png``;
for the plan: ``slicing_summary.csv`` and ``slicing_summary.json``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import SlicingError
from ..mission.schema import Mission
from ..planning.plan_file import Plan
from .chunk_slicing import ChunkSlice, slice_chunk
from .sections import load_chunk_mesh

SUMMARY_CSV = "slicing_summary.csv"
SUMMARY_JSON = "slicing_summary.json"


@dataclass
class PlanSlices:
    """The slices of a whole plan, in print order."""

    slices: list[ChunkSlice]

    def rows(self) -> list[dict]:
        return [s.summary_row() for s in self.slices]

    def table(self) -> str:
        """The summary as aligned text for the console."""
        head = ("chunk", "layers", "extruded m", "UAV path m", "print s", "total s",
                "material m^3", "chunk m^3", "ratio")
        lines = ["  ".join(f"{h:>12}" for h in head)]
        for r in self.rows():
            cells = (r["chunk"], f"{r['first_layer']}-{r['last_layer']} ({r['layers']})",
                     f"{r['extruded_length_m']:.3f}", f"{r['uav_path_length_m']:.3f}",
                     f"{r['print_time_s']:.1f}", f"{r['duration_s']:.1f}",
                     f"{r['material_m3']:.5f}", f"{r['chunk_volume_m3']:.5f}",
                     f"{r['material_ratio']:.3f}")
            lines.append("  ".join(f"{c:>12}" for c in cells))
        total_print = sum(r["print_time_s"] for r in self.rows())
        total = sum(r["duration_s"] for r in self.rows())
        material = sum(r["material_m3"] for r in self.rows())
        volume = sum(r["chunk_volume_m3"] for r in self.rows())
        lines.append(f"total: {len(self.slices)} chunks, print {total_print:.0f} s, "
                     f"flight {total:.0f} s, material {material:.4f} m^3 for "
                     f"{volume:.4f} m^3 of chunks ({material / volume:.3f})")
        return "\n".join(lines)


def slice_plan(plan: Plan, mission: Mission, backend: str | None = None) -> PlanSlices:
    """Slice every chunk of ``plan`` in print order (nothing written)."""
    slices = []
    for chunk in plan.chunks_in_order():
        mesh = load_chunk_mesh(chunk.mesh_path)
        try:
            result = slice_chunk(mesh, mission, chunk.id, backend)
        except SlicingError as exc:
            raise SlicingError(f"chunk {chunk.id} ({chunk.mesh_path.name}): {exc.message}") from exc
        result.chunk_volume = chunk.volume_m3
        slices.append(result)
    return PlanSlices(slices)


def write_slices(result: PlanSlices, out_dir: Path | str, pictures: bool = True) -> Path:
    """Write every chunk's files and the summary into ``out_dir``; return the summary CSV."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for s in result.slices:
            stem = out / f"chunk_{s.chunk_id:03d}"
            stem.with_suffix(".gcode").write_text(s.gcode, encoding="utf-8")
            s.path.save(out / f"chunk_{s.chunk_id:03d}_path.npz")
            s.path.save(out / f"chunk_{s.chunk_id:03d}_path.csv")
            if pictures:
                from .toolpath_plot import plot_toolpath

                plot_toolpath(s.toolpath, s.path, out / f"chunk_{s.chunk_id:03d}_toolpath.png",
                              title=f"chunk {s.chunk_id}: {len(s.path.layers())} layers")
        rows = result.rows()
        with (out / SUMMARY_CSV).open("w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        (out / SUMMARY_JSON).write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise SlicingError(f"cannot write slicing results into {out}: {exc}") from exc
    return out / SUMMARY_CSV
