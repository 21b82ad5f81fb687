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
    """``n`` distinct colours, the same ones in both pictures.

    tab20 up to 20 chunks; beyond, hues a golden angle apart with three lightness levels, so no
    two chunks share a colour and neighbours in the numbering differ strongly.
    """
    if n <= 20:
        cmap = mpl.colormaps["tab20"]
        return [cmap(i) for i in range(n)]
    out = []
    for i in range(n):
        hue = (i * 0.6180339887) % 1.0
        sat = (0.85, 0.55, 0.7)[i % 3]
        val = (0.95, 0.75, 0.55)[(i // 3) % 3]
        out.append((*mpl.colors.hsv_to_rgb((hue, sat, val)), 1.0))
    return out


def render_chunks(plan: Plan, meshes: dict[int, trimesh.Trimesh], path: Path,
                  mesh_name: str = "") -> Path:
    """Write the colour-coded, labelled chunks as a 3D view.

    Every chunk's triangles go into one collection, which mplot3d sorts back to front as a
    whole, so chunks hide each other in the right order; labels are drawn after it, on top.
    """
    fig = Figure(figsize=(8, 7), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False
    colours = chunk_colours(len(plan.chunks))
    total = sum(len(m.faces) for m in meshes.values()) or 1
    stride = max(1, int(np.ceil(total / MAX_TRIANGLES_DRAWN)))
    lo = np.min([m.bounds[0] for m in meshes.values()], axis=0)
    hi = np.max([m.bounds[1] for m in meshes.values()], axis=0)
    light = np.array([0.3, -0.4, 0.87])
    tris, face_colours = [], []
    for chunk in plan.chunks:
        mesh = meshes[chunk.id]
        tris.append(mesh.vertices[mesh.faces[::stride]])
        shade = 0.55 + 0.45 * np.abs(mesh.face_normals[::stride] @ light)
        base = np.array(colours[chunk.id][:3])
        face_colours.append(np.clip(shade[:, None] * base[None, :], 0, 1))
    ax.add_collection3d(Poly3DCollection(np.concatenate(tris), facecolors=np.concatenate(
        face_colours), edgecolors="none", zorder=1))
    fontsize = 7 if len(plan.chunks) <= 40 else 5
    for chunk in plan.chunks:
        mesh = meshes[chunk.id]
        # the label sits on the chunk's highest point nearest its centre, above the surface
        c = mesh.centroid
        top = mesh.vertices[np.argmax(mesh.vertices[:, 2] - 0.1 * np.linalg.norm(
            mesh.vertices[:, :2] - c[:2], axis=1))]
        r, g, b = colours[chunk.id][:3]
        ink = "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"
        ax.text(c[0], c[1], top[2], f"C{chunk.id}", fontsize=fontsize, ha="center",
                va="bottom", zorder=1000, color=ink,
                bbox={"boxstyle": "round,pad=0.15", "fc": colours[chunk.id], "alpha": 0.9,
                      "ec": "black", "lw": 0.4})
    size = np.maximum(hi - lo, 1e-3)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(size / size.max()))
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")
    ax.set_title(chunks_title(plan, mesh_name))
    fig.savefig(path)
    return path


def chunks_title(plan: Plan, mesh_name: str = "") -> str:
    """The picture's title: the mesh planned (with the mission whose settings were used)."""
    seeds = sum(c.seed for c in plan.chunks)
    name = f"{mesh_name} ({plan.mission_name})" if mesh_name else plan.mission_name
    return f"{name}: {len(plan.chunks)} chunks ({seeds} seeds), {len(plan.planes)} planes"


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
