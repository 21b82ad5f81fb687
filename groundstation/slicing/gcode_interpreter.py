"""Interpret G-code from any slicer into straight tool-path segments in world metres.

One state machine for our own output and any slicer's: G0/G1 with a modal motion mode, G2/G3
arcs (I/J/K centre offsets or R, linearised to a chord tolerance, helical Z and E spread along
the arc), G17/G18/G19 planes, G90/G91, M82/M83 (Marlin: G90/G91 also switch E, M82/M83 then
override it), G92 on any axis (a coordinate shift, so the tool path stays physical), G20/G21,
M200 volumetric E, retractions (E going down) and E-only moves. A segment *extrudes* when E
increases while X, Y or Z change. Layers come from ``;LAYER:n`` (Cura, ours),
``;LAYER_CHANGE`` (PrusaSlicer) or, failing both, from the Z of extrusion; feature types from
``;TYPE:``. Bad input raises :class:`GcodeError` with ``file:line``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import GcodeError
from .gcode_lexer import GcodeLine, lex_line

MM = 1e-3
DEFAULT_FILAMENT_DIAMETER_MM = 1.75
_DIAMETER_COMMENT = re.compile(r"filament_diameter\s*[=:]\s*([0-9.]+)", re.IGNORECASE)
_LAYER_COMMENT = re.compile(r"^LAYER\s*:\s*(-?\d+)", re.IGNORECASE)
_TYPE_COMMENT = re.compile(r"^TYPE\s*:\s*(.+)$", re.IGNORECASE)
_AXES = "XYZ"
_PLANES = {17: (0, 1, 2), 18: (2, 0, 1), 19: (1, 2, 0)}   # (first, second, normal) axis index
_OFFSET_LETTER = "IJK"
_SILENT_G = {4, 10, 11, 17, 18, 19, 28, 29, 80, 90, 91, 94}


@dataclass
class Toolpath:
    """Straight segments of a G-code file, world metres, in file order."""

    start: np.ndarray            # (n, 3) m
    end: np.ndarray              # (n, 3) m
    extrude: np.ndarray          # (n,) bool: E increased while moving
    volume: np.ndarray           # (n,) m^3 of material laid by the segment (0 for travel)
    e_mm: np.ndarray             # (n,) E increase in file units of filament (mm, or mm^3)
    layer: np.ndarray            # (n,) int, -1 before the first layer
    feature: np.ndarray          # (n,) int index into ``features``
    line: np.ndarray             # (n,) 1-based source line
    feed: np.ndarray             # (n,) m/s commanded (F), nan when never set
    features: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    retractions: int = 0
    layer_source: str = "none"
    filament_diameter_mm: float = DEFAULT_FILAMENT_DIAMETER_MM
    source: str = "<gcode>"

    def __len__(self) -> int:
        return int(self.start.shape[0])

    @property
    def lengths(self) -> np.ndarray:
        """Length of every segment (m)."""
        return np.linalg.norm(self.end - self.start, axis=1)

    @property
    def extruded_length(self) -> float:
        """Total length of the extruding segments (m)."""
        return float(self.lengths[self.extrude].sum())

    @property
    def travel_length(self) -> float:
        """Total length of the non-extruding segments (m)."""
        return float(self.lengths[~self.extrude].sum())

    @property
    def extruded_e_mm(self) -> float:
        """E consumed by extruding segments, in the file's E unit (mm of filament)."""
        return float(self.e_mm[self.extrude].sum())

    @property
    def extruded_volume(self) -> float:
        """Material volume laid down (m^3)."""
        return float(self.volume.sum())

    def layer_indices(self) -> list[int]:
        """The distinct layers that hold extrusion, in increasing order."""
        return sorted({int(k) for k in self.layer[self.extrude]})


class _State:
    def __init__(self, filament_diameter_mm: float, chord_tolerance_mm: float) -> None:
        self.pos = np.zeros(3)          # physical, mm
        self.offset = np.zeros(3)       # physical = logical + offset
        self.e = 0.0                    # logical E (file units)
        self.unit = 1.0                 # mm per file unit
        self.absolute = True
        self.e_absolute = True
        self.motion: int | None = None
        self.plane = 17
        self.feed = math.nan
        self.volumetric = False
        self.filament_area = math.pi * (filament_diameter_mm / 2.0) ** 2
        self.tolerance = chord_tolerance_mm
        self.layer = -1
        self.feature = 0
        self.features = ["UNKNOWN"]
        self.layer_source = "none"
        self.segments: list[tuple] = []
        self.warnings: list[str] = []
        self.warned: set[str] = set()
        self.retractions = 0

    def warn_once(self, key: str, message: str) -> None:
        if key not in self.warned:
            self.warned.add(key)
            self.warnings.append(message)


def _words_dict(line: GcodeLine, source: str) -> tuple[list[tuple[str, float]], dict[str, float]]:
    commands: list[tuple[str, float]] = []
    params: dict[str, float] = {}
    for letter, value in line.words:
        if letter in "GMT":
            commands.append((letter, value))
        elif letter in params:
            raise GcodeError(f"{source}:{line.number}: word {letter} given twice: "
                             f"{line.raw.strip()!r}")
        else:
            params[letter] = value
    return commands, params


def _comment(state: _State, text: str) -> None:
    m = _LAYER_COMMENT.match(text)
    if m:
        state.layer = int(m.group(1))
        state.layer_source = "LAYER comments"
        return
    if text.upper().startswith("LAYER_CHANGE"):
        state.layer += 1
        state.layer_source = "LAYER_CHANGE comments"
        return
    m = _TYPE_COMMENT.match(text)
    if m:
        name = m.group(1).strip()
        if name not in state.features:
            state.features.append(name)
        state.feature = state.features.index(name)


def _target(state: _State, params: dict[str, float]) -> tuple[np.ndarray, float | None]:
    target = state.pos.copy()
    for i, axis in enumerate(_AXES):
        if axis in params:
            value = params[axis] * state.unit
            target[i] = (state.pos[i] + value) if not state.absolute else value + state.offset[i]
    de = None
    if "E" in params:
        e_value = params["E"] * state.unit
        de = e_value if not state.e_absolute else e_value - state.e
    return target, de


def _add_segment(state: _State, a: np.ndarray, b: np.ndarray, de: float, line: int) -> None:
    if np.array_equal(a, b):
        return
    extrude = de > 0.0
    volume = de * (1.0 if state.volumetric else state.filament_area) * 1e-9 if extrude else 0.0
    state.segments.append((a, b, extrude, volume, de if extrude else 0.0, state.layer,
                           state.feature, line, state.feed))


def _linear_move(state: _State, params: dict[str, float], line: int) -> None:
    target, de = _target(state, params)
    de = 0.0 if de is None else de
    moves = not np.array_equal(target, state.pos)
    if de < 0.0:
        state.retractions += 1
    if moves:
        _add_segment(state, state.pos, target, de, line)
    state.e += de
    state.pos = target


def _arc_move(state: _State, params: dict[str, float], clockwise: bool, line: GcodeLine,
              source: str) -> None:
    target, de = _target(state, params)
    de = 0.0 if de is None else de
    a_i, b_i, _normal = _PLANES[state.plane]
    start = state.pos
    p0 = np.array([start[a_i], start[b_i]])
    p1 = np.array([target[a_i], target[b_i]])
    where = f"{source}:{line.number}"
    if "R" in params:
        centre = _centre_from_radius(p0, p1, params["R"] * state.unit, clockwise, where)
    else:
        off_a = params.get(_OFFSET_LETTER[a_i], 0.0) * state.unit
        off_b = params.get(_OFFSET_LETTER[b_i], 0.0) * state.unit
        if _OFFSET_LETTER[a_i] not in params and _OFFSET_LETTER[b_i] not in params:
            raise GcodeError(f"{where}: arc needs I/J/K centre offsets or R: {line.raw.strip()!r}")
        centre = p0 + np.array([off_a, off_b])
    r0 = float(np.linalg.norm(p0 - centre))
    r1 = float(np.linalg.norm(p1 - centre))
    if r0 <= 0.0:
        raise GcodeError(f"{where}: arc of zero radius: {line.raw.strip()!r}")
    if abs(r0 - r1) > max(0.01, 1e-3 * r0):
        raise GcodeError(f"{where}: arc end is not on its circle (radius {r0:.4f} at the start, "
                         f"{r1:.4f} at the end): {line.raw.strip()!r}")
    t0 = math.atan2(p0[1] - centre[1], p0[0] - centre[0])
    t1 = math.atan2(p1[1] - centre[1], p1[0] - centre[0])
    sweep = t1 - t0
    if clockwise:
        sweep = sweep if sweep < 0 else sweep - 2 * math.pi
    else:
        sweep = sweep if sweep > 0 else sweep + 2 * math.pi
    if np.allclose(p0, p1) and "R" in params:
        raise GcodeError(f"{where}: a full circle cannot be given with R: {line.raw.strip()!r}")
    tol = min(state.tolerance, r0)
    step = 2.0 * math.acos(max(-1.0, 1.0 - tol / r0)) if tol < r0 else math.pi / 2
    n = max(1, math.ceil(abs(sweep) / max(step, 1e-9)))
    if de < 0.0:
        state.retractions += 1
    previous = start.copy()
    for k in range(1, n + 1):
        f = k / n
        point = target.copy() if k == n else start + f * (target - start)
        if k < n:
            angle = t0 + f * sweep
            point[a_i] = centre[0] + r0 * math.cos(angle)
            point[b_i] = centre[1] + r0 * math.sin(angle)
        _add_segment(state, previous, point, de / n, line.number)
        previous = point
    state.e += de
    state.pos = target


def _centre_from_radius(p0: np.ndarray, p1: np.ndarray, radius: float, clockwise: bool,
                        where: str) -> np.ndarray:
    chord = p1 - p0
    d = float(np.linalg.norm(chord))
    r = abs(radius)
    if d == 0.0 or r == 0.0:
        raise GcodeError(f"{where}: R arc needs distinct end points and a radius")
    if d > 2.0 * r * (1.0 + 1e-6):
        raise GcodeError(f"{where}: R arc radius {r:.4f} is shorter than half the chord {d:.4f}")
    h = math.sqrt(max(0.0, r * r - (d / 2.0) ** 2))
    mid = (p0 + p1) / 2.0
    normal = np.array([-chord[1], chord[0]]) / d
    # Minor arc (R > 0): centre on the right of the chord for clockwise, left for CCW.
    side = -1.0 if clockwise else 1.0
    if radius < 0:
        side = -side
    return mid + side * h * normal


def _g92(state: _State, params: dict[str, float]) -> None:
    axes_given = [a for a in "XYZE" if a in params]
    if not axes_given:
        params = {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}
    for i, axis in enumerate(_AXES):
        if axis in params:
            state.offset[i] = state.pos[i] - params[axis] * state.unit
    if "E" in params:
        state.e = params["E"] * state.unit


def _execute(state: _State, line: GcodeLine, source: str) -> None:
    commands, params = _words_dict(line, source)
    motion_here: int | None = None
    for letter, value in commands:
        code = int(round(value))
        if letter == "G":
            if value != code and value not in (91.1, 90.1):
                state.warn_once(f"G{value}", f"{source}:{line.number}: G{value:g} ignored")
                continue
            if code in (0, 1, 2, 3):
                motion_here = code
            elif code == 20:
                state.unit = 25.4
            elif code == 21:
                state.unit = 1.0
            elif code == 90 and value == 90:
                state.absolute = state.e_absolute = True
            elif code == 91 and value == 91:
                state.absolute = state.e_absolute = False
            elif code in _PLANES:
                state.plane = code
            elif code == 92:
                _g92(state, params)
                return
            elif code == 28:
                state.warn_once("G28", f"{source}:{line.number}: G28 homing ignored "
                                       "(the position is left unchanged)")
            elif code not in _SILENT_G:
                state.warn_once(f"G{code}", f"{source}:{line.number}: G{code} not supported, "
                                            "ignored")
        elif letter == "M":
            if code == 82:
                state.e_absolute = True
            elif code == 83:
                state.e_absolute = False
            elif code == 200 and "D" in params:
                # Marlin: M200 D>0 switches to volumetric E (mm^3), D0 back to filament length.
                state.volumetric = params["D"] > 0
            if not any(a in params for a in "XYZ"):
                return
    if "F" in params:
        state.feed = params["F"] * state.unit / 60.0 * MM
    if motion_here is not None:
        state.motion = motion_here
    has_motion_words = any(a in params for a in "XYZEIJKR")
    if motion_here is None and not has_motion_words:
        return
    mode = state.motion
    if mode is None:
        if any(a in params for a in "XYZE"):
            raise GcodeError(f"{source}:{line.number}: coordinates without a motion command "
                             f"(no G0/G1 seen yet): {line.raw.strip()!r}")
        return
    if mode in (0, 1):
        _linear_move(state, params, line.number)
    else:
        _arc_move(state, params, clockwise=(mode == 2), line=line, source=source)


def detect_filament_diameter(lines: Iterable[str]) -> float | None:
    """A ``filament_diameter = X`` comment (PrusaSlicer, ours), in mm, if the file has one."""
    for text in lines:
        if ";" in text:
            m = _DIAMETER_COMMENT.search(text.split(";", 1)[1])
            if m:
                try:
                    return float(m.group(1).split(",")[0])
                except ValueError:
                    return None
    return None


def interpret_gcode(text: str, *, source: str = "<gcode>",
                    filament_diameter_mm: float | None = None,
                    chord_tolerance: float = 0.002) -> Toolpath:
    """Interpret G-code text into a :class:`Toolpath` (metres).

    ``filament_diameter_mm`` converts E into volume; when None it is read from a
    ``filament_diameter`` comment, or 1.75 mm with a warning. ``chord_tolerance`` (m) bounds how
    far the straight pieces of an arc stray from the arc.
    """
    lines = text.splitlines()
    diameter = filament_diameter_mm
    state_warnings: list[str] = []
    if diameter is None:
        diameter = detect_filament_diameter(lines)
        if diameter is None:
            diameter = DEFAULT_FILAMENT_DIAMETER_MM
            state_warnings.append(f"no filament diameter given or found: volumes assume "
                                  f"{DEFAULT_FILAMENT_DIAMETER_MM} mm filament")
    if not diameter > 0:
        raise GcodeError(f"{source}: filament diameter must be > 0, got {diameter}")
    state = _State(diameter, chord_tolerance / MM)
    state.warnings.extend(state_warnings)
    for number, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        line = lex_line(raw, number, source)
        if line.comment:
            _comment(state, line.comment)
        if line.words:
            _execute(state, line, source)
    return _finish(state, diameter, source)


def _finish(state: _State, diameter: float, source: str) -> Toolpath:
    n = len(state.segments)
    if n:
        cols = list(zip(*state.segments))
        start = np.array(cols[0], dtype=float) * MM
        end = np.array(cols[1], dtype=float) * MM
        extrude = np.array(cols[2], dtype=bool)
        volume = np.array(cols[3], dtype=float)
        e_mm = np.array(cols[4], dtype=float)
        layer = np.array(cols[5], dtype=int)
        feature = np.array(cols[6], dtype=int)
        line = np.array(cols[7], dtype=int)
        feed = np.array(cols[8], dtype=float)
    else:
        start = end = np.zeros((0, 3))
        extrude = np.zeros(0, dtype=bool)
        volume = e_mm = feed = np.zeros(0)
        layer = feature = line = np.zeros(0, dtype=int)
    source_kind = state.layer_source
    if source_kind == "none" and extrude.any():
        layer = _layers_from_z(start, end, extrude)
        source_kind = "Z of extrusion"
    if n and not extrude.any():
        state.warnings.append("the file extrudes nothing")
    return Toolpath(start=start, end=end, extrude=extrude, volume=volume, e_mm=e_mm,
                    layer=layer, feature=feature, line=line, feed=feed,
                    features=list(state.features), warnings=list(state.warnings),
                    retractions=state.retractions, layer_source=source_kind,
                    filament_diameter_mm=diameter, source=source)


def _layers_from_z(start: np.ndarray, end: np.ndarray, extrude: np.ndarray) -> np.ndarray:
    """Number layers by the Z of extrusion when the file has no layer comments."""
    layer = np.full(start.shape[0], -1, dtype=int)
    current, last_z = -1, None
    for i in range(start.shape[0]):
        if extrude[i]:
            z = round(float(end[i, 2]), 7)
            if last_z is None or z != last_z:
                current += 1
                last_z = z
        layer[i] = current
    return layer


def read_gcode_file(path: Path | str, *, filament_diameter_mm: float | None = None,
                    chord_tolerance: float = 0.002) -> Toolpath:
    """Read and interpret a G-code file; unreadable files raise :class:`GcodeError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise GcodeError(f"{path}: cannot read G-code file ({exc.strerror or exc})") from exc
    return interpret_gcode(text, source=str(path), filament_diameter_mm=filament_diameter_mm,
                           chord_tolerance=chord_tolerance)
