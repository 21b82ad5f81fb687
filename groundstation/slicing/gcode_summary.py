"""A short account of a G-code file: what it prints, how far it travels, what looked odd."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from .gcode_interpreter import Toolpath


@dataclass(frozen=True)
class GcodeSummary:
    """Figures of a tool path (metres, cubic metres)."""

    source: str
    segments: int
    layers: int
    first_layer: int | None
    last_layer: int | None
    layer_source: str
    extruded_length_m: float
    travel_length_m: float
    extruded_e_mm: float
    volume_m3: float
    retractions: int
    filament_diameter_mm: float
    bounds_min: list[float] | None
    bounds_max: list[float] | None
    extrusion_bounds_min: list[float] | None
    extrusion_bounds_max: list[float] | None
    features: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)

    def text(self) -> str:
        """Human-readable lines."""
        def fmt(v: list[float] | None) -> str:
            return "-" if v is None else "(" + ", ".join(f"{x:.4f}" for x in v) + ")"
        lines = [
            f"{self.source}: {self.segments} segments",
            f"  layers      {self.layers}"
            + (f" ({self.first_layer}..{self.last_layer}, from {self.layer_source})"
               if self.layers else ""),
            f"  extruded    {self.extruded_length_m:.4f} m  (E {self.extruded_e_mm:.2f} mm, "
            f"{self.retractions} retractions)",
            f"  travel      {self.travel_length_m:.4f} m",
            f"  volume      {self.volume_m3:.6g} m^3 (filament {self.filament_diameter_mm:g} mm)",
            f"  bounds      {fmt(self.bounds_min)} .. {fmt(self.bounds_max)} m",
            f"  extrusion   {fmt(self.extrusion_bounds_min)} .. {fmt(self.extrusion_bounds_max)} m",
        ]
        for name, length in self.features.items():
            lines.append(f"  {name:<11} {length:.4f} m extruded")
        lines.extend(f"  warning: {w}" for w in self.warnings)
        return "\n".join(lines)


def _bounds(points: np.ndarray) -> tuple[list[float] | None, list[float] | None]:
    if len(points) == 0:
        return None, None
    return points.min(axis=0).round(6).tolist(), points.max(axis=0).round(6).tolist()


def summarise_toolpath(tp: Toolpath) -> GcodeSummary:
    """The summary of an interpreted file."""
    everything = np.vstack([tp.start, tp.end]) if len(tp) else np.zeros((0, 3))
    ext = tp.extrude
    extrusion = np.vstack([tp.start[ext], tp.end[ext]]) if ext.any() else np.zeros((0, 3))
    layers = tp.layer_indices()
    lengths = tp.lengths
    features = {}
    for index, name in enumerate(tp.features):
        mask = ext & (tp.feature == index)
        if mask.any():
            features[name] = round(float(lengths[mask].sum()), 6)
    lo, hi = _bounds(everything)
    elo, ehi = _bounds(extrusion)
    return GcodeSummary(
        source=tp.source, segments=len(tp), layers=len(layers),
        first_layer=layers[0] if layers else None, last_layer=layers[-1] if layers else None,
        layer_source=tp.layer_source, extruded_length_m=round(tp.extruded_length, 6),
        travel_length_m=round(tp.travel_length, 6), extruded_e_mm=round(tp.extruded_e_mm, 5),
        volume_m3=tp.extruded_volume, retractions=tp.retractions,
        filament_diameter_mm=tp.filament_diameter_mm, bounds_min=lo, bounds_max=hi,
        extrusion_bounds_min=elo, extrusion_bounds_max=ehi, features=features,
        warnings=list(tp.warnings))
