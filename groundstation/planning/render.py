"""Pictures of a plan: the colour-coded chunks (paper Fig. 3a) and the BSP tree with P_ord
(Fig. 3b). Uses matplotlib's object API on an Agg canvas, so it never needs a display and never
touches global pyplot state.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib as mpl
import numpy as np
import trimesh
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from .plan_file import Plan

MAX_TRIANGLES_DRAWN = 60000


def chunk_colours(n: int) -> list[tuple[float, float, float, float]]:
    """``n`` distinct colours, the same ones in both pictures."""
    cmap = mpl.colormaps["tab20"]
    return [cmap(i % 20) for i in range(n)]


def render_chunks(plan: Plan, meshes: dict[int, trimesh.Trimesh], path: Path) -> Path:
    """Write the colour-coded, labelled chunks as a 3D view."""
    fig = Figure(figsize=(8, 7), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    colours = chunk_colours(len(plan.chunks))
    total = sum(len(m.faces) for m in meshes.values()) or 1
    stride = max(1, int(np.ceil(total / MAX_TRIANGLES_DRAWN)))
    lo = np.min([m.bounds[0] for m in meshes.values()], axis=0)
    hi = np.max([m.bounds[1] for m in meshes.values()], axis=0)
    for chunk in plan.chunks:
        mesh = meshes[chunk.id]
        tris = mesh.vertices[mesh.faces[::stride]]
        shade = 0.55 + 0.45 * np.abs(mesh.face_normals[::stride] @ np.array([0.3, -0.4, 0.87]))
        base = np.array(colours[chunk.id][:3])
        face_colours = np.clip(shade[:, None] * base[None, :], 0, 1)
        ax.add_collection3d(Poly3DCollection(tris, facecolors=face_colours, edgecolors="none"))
        c = mesh.centroid
        ax.text(c[0], c[1], c[2], f"C{chunk.id}", fontsize=7, ha="center", zorder=10,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "alpha": 0.7, "lw": 0})
    size = np.maximum(hi - lo, 1e-3)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(size / size.max()))
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")
    seeds = sum(c.seed for c in plan.chunks)
    ax.set_title(f"{plan.mission_name}: {len(plan.chunks)} chunks ({seeds} seeds), "
                 f"{len(plan.planes)} planes")
    fig.savefig(path)
    return path


def _layout(node: dict, depth: int, leaves: list[int], pos: dict[int, tuple[float, float]],
            counter: list[int]) -> float:
    """Leaves evenly spaced left to right, inner nodes centred over their children."""
    key = counter[0]
    counter[0] += 1
    node["_key"] = key
    if "chunk" in node:
        x = float(len(leaves))
        leaves.append(node["chunk"])
    else:
        kids = node["parts"] if "parts" in node else [node["left"], node["right"]]
        xs = [_layout(k, depth + 1, leaves, pos, counter) for k in kids]
        x = float(np.mean(xs))
    pos[key] = (x, -float(depth))
    return x


def _draw_node(ax, node: dict, pos: dict[int, tuple[float, float]], colours: Sequence,
               order_pos: dict[int, int]) -> None:
    x, y = pos[node["_key"]]
    if "chunk" in node:
        cid = node["chunk"]
        ax.text(x, y, f"C{cid}", ha="center", va="center", fontsize=8,
                bbox={"boxstyle": "round", "fc": colours[cid], "ec": "black", "lw": 0.5})
        return
    kids = node["parts"] if "parts" in node else [node["left"], node["right"]]
    for i, kid in enumerate(kids):
        kx, ky = pos[kid["_key"]]
        ax.plot([x, kx], [y, ky], color="0.4", lw=0.8, zorder=0)
        if "parts" not in node:
            ax.text((x + kx) / 2, (y + ky) / 2, "-" if i == 0 else "+", fontsize=7,
                    color="0.3", ha="center", va="center")
        _draw_node(ax, kid, pos, colours, order_pos)
    label = "parts" if "parts" in node else f"Π{node['plane']}"
    ax.text(x, y, label, ha="center", va="center", fontsize=8,
            bbox={"boxstyle": "square", "fc": "white", "ec": "black", "lw": 0.8})


def render_tree(plan: Plan, path: Path) -> Path:
    """Write the BSP tree (planes at inner nodes, chunks at leaves) and P_ord below it."""
    tree = _copy(plan.tree)
    leaves: list[int] = []
    pos: dict[int, tuple[float, float]] = {}
    _layout(tree, 0, leaves, pos, [0])
    depth = -min(y for _, y in pos.values())
    width = max(6.0, 0.55 * len(leaves) + 1)
    fig = Figure(figsize=(width, 2.0 + 0.8 * depth), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colours = chunk_colours(len(plan.chunks))
    order_pos = {cid: i for i, cid in enumerate(plan.order)}
    _draw_node(ax, tree, pos, colours, order_pos)
    order_text = " → ".join(f"C{c}" for c in plan.order)
    ax.text(0.5, -0.02, "P_ord: " + order_text, transform=ax.transAxes, ha="center", va="top",
            fontsize=8, wrap=True)
    plane_lines = [
        f"Π{p.id}: n=({p.normal[0]:.2f}, {p.normal[1]:.2f}, {p.normal[2]:.2f}) "
        f"p=({p.origin[0]:.2f}, {p.origin[1]:.2f}, {p.origin[2]:.2f})" for p in plan.planes]
    planes_text = "\n".join("    ".join(plane_lines[i:i + 3])
                            for i in range(0, len(plane_lines), 3))
    ax.set_title(f"BSP tree ({len(plan.planes)} planes, {len(plan.chunks)} chunks)\n"
                 + planes_text, fontsize=7)
    ax.set_xlim(-1, max(1, len(leaves)))
    ax.set_ylim(-depth - 0.6, 0.6)
    ax.axis("off")
    fig.tight_layout()
    fig.savefig(path)
    return path


def _copy(node: dict) -> dict:
    if "chunk" in node:
        return {"chunk": node["chunk"]}
    if "parts" in node:
        return {"parts": [_copy(p) for p in node["parts"]]}
    return {"plane": node["plane"], "left": _copy(node["left"]), "right": _copy(node["right"])}
