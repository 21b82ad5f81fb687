"""The console's four views: plan, fleet, live and events. Each redraws from a feed on demand.

Widget references are taken once in ``on_mount``; ``redraw(feed, selected_uav)`` is called by
the app's timer (5-10 Hz) only for the visible pane, so telemetry rate never drives the screen.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.coordinate import Coordinate
from textual.widgets import DataTable, RichLog, Static, Tree
from textual.widgets.tree import TreeNode

from ..run_state import PreflightCheck, RunState, UavView
from .drawing import (
    MEASURED_COLOUR,
    ON_TRACK_COLOUR,
    REFERENCE_COLOUR,
    STATUS_COLOURS,
    UAV_COLOURS,
    ChunkPicture,
    axis_plot,
    deposition_view,
    progress_bar,
)
from .feeds import Feed

# the runner's checks (MissionRunner.preflight_checks), listed as pending before they run
PREFLIGHT_CHECKS = ("odometry", "battery", "on its base", "level")
STATUS_MARKS = {"pending": "·", "printing": "▶", "interrupted": "‖", "done": "✔",
                "failed": "✘"}
LEVEL_STYLES = {"debug": "dim", "info": "", "warning": "yellow", "error": "bold red",
                "fatal": "bold white on red"}


def _fmt(x: float, spec: str, unit: str = "", scale: float = 1.0) -> str:
    if x is None or not isinstance(x, int | float) or not math.isfinite(x):
        return "-"
    return f"{x * scale:{spec}}{unit}"


def _cell(text: str, style: str = "") -> Text:
    """A one-line table cell (no trailing newline, which DataTable would render)."""
    return Text(text, style=style, end="")


def update_row(table: DataTable, row: str, cells: Mapping[str, object]) -> None:
    """Update only the cells that changed (each update repaints the table)."""
    for key, value in cells.items():
        old = table.get_cell(row, key)
        same = (str(old) == str(value) and getattr(old, "style", None)
                == getattr(value, "style", None))
        if not same:
            table.update_cell(row, key, value, update_width=True)


def show(widget: Static, text: Text) -> None:
    """Update a Static only when its picture changed (an update repaints it)."""
    key = (text.plain, tuple(text.spans))
    if getattr(widget, "_shown_key", None) != key:
        setattr(widget, "_shown_key", key)  # noqa: B010 - our own mark on Textual's widget
        widget.update(text)


def _size(widget: Static) -> tuple[int, int]:
    size = widget.content_size
    return size.width, size.height


class PlanPane(Vertical):
    """BSP tree, chunk table, and top and side views of the chunks coloured by status."""

    DEFAULT_CSS = """
    PlanPane #plan-tree { width: 22; border-right: vkey $primary; }
    PlanPane #chunk-table { height: auto; max-height: 45%; min-height: 3; }
    PlanPane #schedule { height: auto; max-height: 4; color: $text-muted; }
    PlanPane #plan-views { height: 1fr; min-height: 6; }
    PlanPane .view { width: 1fr; height: 100%; }
    PlanPane .view-title { height: 1; color: $text-muted; }
    PlanPane #top-view, PlanPane #side-view { height: 1fr; }
    """

    def compose(self) -> ComposeResult:
        with Horizontal():
            yield Tree("plan", id="plan-tree")
            with Vertical():
                yield DataTable(id="chunk-table", cursor_type="row", zebra_stripes=True)
                yield Static(id="schedule")
                with Horizontal(id="plan-views"):
                    with Vertical(classes="view"):
                        yield Static("top (x right, y up)", classes="view-title")
                        yield Static(id="top-view")
                    with Vertical(classes="view"):
                        yield Static("side (x right, z up)", classes="view-title")
                        yield Static(id="side-view")

    def on_mount(self) -> None:
        self.bsp_tree = self.query_one("#plan-tree", Tree)
        self.table = self.query_one("#chunk-table", DataTable)
        self.top = self.query_one("#top-view", Static)
        self.side = self.query_one("#side-view", Static)
        self.schedule = self.query_one("#schedule", Static)
        self.bsp_tree.show_root = True
        self.bsp_tree.guide_depth = 2
        self.bsp_tree.root.expand()
        for label, key in (("ord", "order"), ("chunk", "chunk"), ("vol l", "volume"),
                           ("seed", "seed"), ("UAV", "uav"), ("status", "status"),
                           ("layers", "layers")):
            self.table.add_column(label, key=key)
        self._tree_source: dict | None = None
        self._leaves: dict[int, TreeNode] = {}
        self._rows: set[int] = set()
        self._picture: ChunkPicture | None = None
        self._meshes: dict[int, tuple[np.ndarray, np.ndarray]] | None = None

    def _build_tree(self, tree_doc: dict | None, state: RunState) -> None:
        self.bsp_tree.clear()
        self._leaves.clear()
        root = self.bsp_tree.root
        root.set_label("plan" if tree_doc else "chunks (no BSP tree in this run)")

        def add(parent: TreeNode, node: dict) -> None:
            if "chunk" in node:
                cid = int(node["chunk"])
                self._leaves[cid] = parent.add_leaf(self._chunk_label(cid, state), data=cid)
            elif "plane" in node:
                branch = parent.add(f"Π{node['plane']}", expand=True)
                for side in ("left", "right"):
                    if isinstance(node.get(side), dict):
                        add(branch, node[side])
            elif "parts" in node:
                branch = parent.add("parts", expand=True)
                for part in node["parts"]:
                    add(branch, part)

        if tree_doc:
            add(root, tree_doc)
        for cid in state.chunks:
            if cid not in self._leaves:
                self._leaves[cid] = root.add_leaf(self._chunk_label(cid, state), data=cid)
        root.expand()

    @staticmethod
    def _chunk_label(cid: int, state: RunState) -> Text:
        c = state.chunks.get(cid)
        status = c.status if c else "pending"
        mark = STATUS_MARKS.get(status, "?")
        layer = f" L{c.layer}" if c and status == "printing" and c.layer >= 0 else ""
        return Text(f"C{cid} {mark}{layer}", style=STATUS_COLOURS.get(status, ""))

    def redraw(self, feed: Feed, selected_uav: str | None) -> None:
        state = feed.state()
        tree_doc = feed.plan_tree()
        if tree_doc is not self._tree_source or set(state.chunks) - set(self._leaves):
            self._tree_source = tree_doc
            self._build_tree(tree_doc, state)
        for cid, node in self._leaves.items():
            label = self._chunk_label(cid, state)
            shown = node.label  # a Text: the tree's labels are ours
            if not isinstance(shown, Text) or (label.plain, label.style) != (shown.plain,
                                                                              shown.style):
                node.set_label(label)
        for c in sorted(state.chunks.values(), key=lambda c: c.order):
            layers = (f"L{c.layer}" if c.status == "printing" and c.layer >= 0
                      else f"{c.layers}" if c.layers else "-")
            cells = {"order": str(c.order), "chunk": f"C{c.id}",
                     "volume": _fmt(c.volume_m3, ".2f", scale=1e3),
                     "seed": "seed" if c.seed else "", "uav": c.uav or "",
                     "status": _cell(c.status, STATUS_COLOURS.get(c.status, "")),
                     "layers": layers}
            if c.id not in self._rows:
                self.table.add_row(*cells.values(), key=str(c.id))
                self._rows.add(c.id)
            else:
                update_row(self.table, str(c.id), cells)
        lines = feed.schedule_lines()
        self.schedule.display = bool(lines)
        if lines:
            show(self.schedule, Text("\n".join(lines), no_wrap=True, overflow="ellipsis"))
        meshes = feed.chunk_meshes()
        if meshes is not self._meshes:
            self._meshes = meshes
            self._picture = ChunkPicture(meshes)
        selected = None
        if self.table.row_count and self.table.cursor_row >= 0 and self.table.has_focus:
            key = self.table.coordinate_to_cell_key(Coordinate(self.table.cursor_row, 0))
            selected = int(key.row_key.value or -1)
        places = {n: u.position for n, u in state.uavs.items()}
        for widget, projection in ((self.top, "top"), (self.side, "side")):
            w, h = _size(widget)
            if w > 2 and h > 1 and self._picture is not None:
                show(widget, self._picture.draw(w, h, projection, state.chunks, places,
                                                selected))


class FleetPane(Vertical):
    """One row per UAV, and the preflight checklist."""

    DEFAULT_CSS = """
    FleetPane #fleet-table { height: auto; max-height: 60%; }
    FleetPane #preflight { height: 1fr; padding: 0 1; }
    """
    COLUMNS = (("UAV", "name"), ("link", "link"), ("mode", "mode"), ("arm", "armed"),
               ("battery", "battery"), ("mat", "material"), ("chunk", "chunk"),
               ("layers", "progress"), ("err cm", "error"), ("nmpc", "nmpc"))

    def compose(self) -> ComposeResult:
        yield DataTable(id="fleet-table", cursor_type="row", cell_padding=1)
        yield Static(id="preflight")

    def on_mount(self) -> None:
        self.table = self.query_one("#fleet-table", DataTable)
        self.checklist = self.query_one("#preflight", Static)
        for label, key in self.COLUMNS:
            self.table.add_column(label, key=key)
        self._rows: list[str] = []

    @staticmethod
    def cells(u: UavView, index: int) -> dict[str, object]:
        link_style = {"up": "green", "lost": "bold red"}.get(u.link, "yellow")
        chunk = "-" if u.chunk is None else f"C{u.chunk}" + (f" L{u.layer}" if u.layer >= 0 else "")
        name = _cell(u.name + (" ‖" if u.paused else ""), UAV_COLOURS[index % 8])
        return {
            "name": name,
            "link": _cell(f"{u.link} {_fmt(u.heartbeat_age, '.1f', 's')}", link_style),
            "mode": u.mode[:9],
            "armed": _cell("ARM", "bold red") if u.armed else _cell("off", "dim"),
            "battery": f"{_fmt(u.battery, '.0f', '%', 100)} {_fmt(u.voltage, '.1f', 'V')}",
            "material": _fmt(u.material, ".0f", "%", 100),
            "chunk": chunk,
            "progress": progress_bar(u.progress, 6),
            "error": _fmt(u.tracking_error, ".1f", scale=100),
            "nmpc": _fmt(u.solve_time_ms, ".2f", "ms"),
        }

    def redraw(self, feed: Feed, selected_uav: str | None) -> None:
        state = feed.state()
        for i, (name, u) in enumerate(state.uavs.items()):
            cells = self.cells(u, i)
            if name not in self._rows:
                self.table.add_row(*cells.values(), key=name)
                self._rows.append(name)
            else:
                update_row(self.table, name, cells)
        show(self.checklist, preflight_text(feed.preflight(), list(state.uavs)))

    def selected(self) -> str | None:
        if not self._rows or self.table.cursor_row < 0:
            return None
        return self._rows[min(self.table.cursor_row, len(self._rows) - 1)]


def preflight_text(checks: dict[str, list[PreflightCheck]], names: list[str]) -> Text:
    text = Text("Preflight checklist", style="bold")
    for name in names or list(checks):
        rows = checks.get(name, [])
        text.append(f"\n{name}: ", style="bold")
        if not rows:
            text.append("  ".join(f"· {c}" for c in PREFLIGHT_CHECKS), style="dim")
            text.append("  (checked once connected, before arming)", style="dim")
        for check, ok, detail in rows:
            text.append("✔ " if ok else "✘ ", style="green" if ok else "bold red")
            text.append(check + (f" ({detail})" if detail and not ok else "") + "  ",
                        style="" if ok else "red")
    return text


class LivePane(Horizontal):
    """Reference vs measured per axis for the selected UAV, and the deposition from above."""

    DEFAULT_CSS = """
    LivePane #axes { width: 1fr; }
    LivePane #live-title { height: 1; }
    LivePane .axis { height: 1fr; }
    LivePane #deposition-box { width: 42%; min-width: 30; border-left: vkey $primary; }
    LivePane #deposition-title { height: 1; color: $text-muted; }
    LivePane #deposition { height: 1fr; }
    """

    def compose(self) -> ComposeResult:
        with Vertical(id="axes"):
            yield Static(id="live-title")
            for axis in "xyz":
                yield Static(id=f"axis-{axis}", classes="axis")
        with Vertical(id="deposition-box"):
            yield Static("deposition", id="deposition-title")
            yield Static(id="deposition")

    def on_mount(self) -> None:
        self.title_line = self.query_one("#live-title", Static)
        self.axes = [self.query_one(f"#axis-{a}", Static) for a in "xyz"]
        self.deposition = self.query_one("#deposition", Static)
        self.deposition_title = self.query_one("#deposition-title", Static)

    def redraw(self, feed: Feed, selected_uav: str | None) -> None:
        state = feed.state()
        title = Text(no_wrap=True, overflow="ellipsis")
        if selected_uav is None:
            title.append("no UAV yet", style="dim")
        else:
            title.append(selected_uav, style="bold")
            title.append(" ━ reference", style=REFERENCE_COLOUR)
            title.append(" ━ measured", style=MEASURED_COLOUR)
            title.append(" ━ both", style=ON_TRACK_COLOUR)
            title.append("  last 30 s", style="dim")
        show(self.title_line, title)
        if selected_uav is not None:
            hist = feed.history(selected_uav)
            window = (state.vehicle_time - 30.0, state.vehicle_time)
            for k, (axis, widget) in enumerate(zip("xyz", self.axes)):
                w, h = _size(widget)
                if w > 8 and h > 0:
                    show(widget, axis_plot(w, h, f"{axis} m", hist.t, hist.reference[:, k],
                                           hist.measured[:, k], window))
        w, h = _size(self.deposition)
        if w > 2 and h > 1:
            meshes = feed.chunk_meshes()
            bounds = None
            if meshes:
                allv = np.vstack([v for v, _ in meshes.values()])
                bounds = (allv.min(axis=0), allv.max(axis=0))
            show(self.deposition, deposition_view(w, h, state.deposits, list(state.uavs),
                                                  bounds))
        show(self.deposition_title, Text(f"deposition: {state.markers} markers",
                                          no_wrap=True, overflow="ellipsis"))


class EventPane(Vertical):
    """Chunk lifecycle, vehicle STATUSTEXT, warnings and errors, newest at the bottom."""

    def compose(self) -> ComposeResult:
        yield RichLog(id="event-log", max_lines=2000, wrap=True, markup=False)

    def on_mount(self) -> None:
        self.log_view = self.query_one("#event-log", RichLog)
        self._shown: list[tuple[float, str, str]] = []

    def redraw(self, feed: Feed, selected_uav: str | None) -> None:
        events = feed.events()
        if self._shown and (len(events) < len(self._shown)
                            or events[len(self._shown) - 1] != self._shown[-1]):
            # a seek backwards, or the live list rolled over: start again
            self.log_view.clear()
            self._shown = []
        for e in events[len(self._shown):]:
            self.log_view.write(event_line(e))
        self._shown = list(events)


def event_line(event: tuple[float, str, str]) -> Text:
    t, level, text = event
    tag = {"warning": "WARN", "error": "ERR ", "fatal": "FATL"}.get(level, "    ")
    return Text.assemble((f"{t:8.1f} ", "dim"), (tag + " ", LEVEL_STYLES.get(level, "")),
                         (text, LEVEL_STYLES.get(level, "")))
