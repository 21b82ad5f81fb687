"""The timed UAV path P_uav of a chunk: the reference the NMPC tracks and the runner follows.

Arrays are samples at ``t`` (s from 0, the time grid of ``path_dt`` plus every junction of the
flight): UAV position ``p`` and velocity ``v`` (world ENU, m and m/s), ``extrude`` (the extruder
is on from this sample to the next), ``layer`` (world-grid layer being printed or approached) and
``feature`` (index into ``features``). The UAV is always at tip + (0, 0, l_ex). Files: NPZ (exact,
reloadable, keeps the tip path so :meth:`TimedPath.from_layer` works) and CSV (for people and
plots; see ``docs/slicing.md`` for the columns).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import overload

import numpy as np

from ..errors import SlicingError
from .path_timing import PathParams, evaluate_phases, flight_phases
from .tip_path import TipPath

CSV_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "extrude", "layer", "feature",
               "tip_x", "tip_y", "tip_z")


@dataclass
class TimedPath:
    """A time-parametrised UAV path with its extrude flags, layers and the tip path behind it."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    extrude: np.ndarray
    layer: np.ndarray
    feature: np.ndarray
    features: list[str]
    extruder_length: float
    extrude_intervals: np.ndarray          # (m, 2) start and end times of extrusion
    tip_path: TipPath | None = None
    params: PathParams | None = None
    meta: dict = field(default_factory=dict)

    # -- queries used by the NMPC and the runner ------------------------------------------------
    @property
    def duration(self) -> float:
        """Length of the path in time (s)."""
        return float(self.t[-1])

    @property
    def start_position(self) -> np.ndarray:
        """Where the UAV must be, at rest, when the path starts."""
        return self.p[0].copy()

    @property
    def end_position(self) -> np.ndarray:
        """Where the path leaves the UAV, at rest."""
        return self.p[-1].copy()

    @property
    def tip(self) -> np.ndarray:
        """Extruder-tip positions of the samples (UAV minus l_ex in z)."""
        return self.p - np.array([0.0, 0.0, self.extruder_length])

    def sample(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """UAV position (k, 3) and velocity (k, 3) at times ``t``, interpolated, clamped."""
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        p = np.column_stack([np.interp(tq, self.t, self.p[:, i]) for i in range(3)])
        v = np.column_stack([np.interp(tq, self.t, self.v[:, i]) for i in range(3)])
        return p, v

    @overload
    def extruding_at(self, t: float) -> bool: ...

    @overload
    def extruding_at(self, t: np.ndarray) -> bool | np.ndarray: ...

    def extruding_at(self, t: float | np.ndarray) -> bool | np.ndarray:
        """Whether the extruder is on at time ``t`` (scalar in, bool out; array in, array out)."""
        tq = np.asarray(t, dtype=float)
        iv = self.extrude_intervals
        if len(iv) == 0:
            out = np.zeros(tq.shape, dtype=bool)
        else:
            k = np.searchsorted(iv[:, 0], tq, side="right") - 1
            kc = np.clip(k, 0, len(iv) - 1)
            out = (k >= 0) & (tq < iv[kc, 1])
        return bool(out) if out.ndim == 0 else out

    @overload
    def layer_at(self, t: float) -> int: ...

    @overload
    def layer_at(self, t: np.ndarray) -> int | np.ndarray: ...

    def layer_at(self, t: float | np.ndarray) -> int | np.ndarray:
        """The layer printed (or approached) at time ``t``."""
        tq = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, len(self.t) - 1)
        out = self.layer[k]
        return int(out) if out.ndim == 0 else out

    def layer_span(self, k: int) -> tuple[float, float]:
        """Times (s) of the first and the last sample of layer ``k`` (its approach included);
        (0, 0) for a layer this path does not fly."""
        idx = np.flatnonzero(self.layer == k)
        if not len(idx):
            return 0.0, 0.0
        return float(self.t[idx[0]]), float(self.t[idx[-1]])

    def layers(self) -> list[int]:
        """Layers this path prints, increasing."""
        return [int(k) for k in np.unique(self.layer[self.extrude])]

    @property
    def print_time(self) -> float:
        """Time with the extruder on (s)."""
        iv = self.extrude_intervals
        return float((iv[:, 1] - iv[:, 0]).sum()) if len(iv) else 0.0

    @property
    def path_length(self) -> float:
        """Length flown by the UAV (m)."""
        return float(np.linalg.norm(np.diff(self.p, axis=0), axis=1).sum())

    def from_layer(self, k: int) -> TimedPath:
        """The path that resumes this chunk at layer ``k``, starting with an approach to it."""
        if self.tip_path is None or self.params is None:
            raise SlicingError("this path was loaded without its tip path (CSV); "
                               "load the NPZ file to resume from a layer")
        return build_timed_path(self.tip_path.from_layer(k), self.params)

    # -- files ---------------------------------------------------------------------------------
    def save(self, path: Path | str) -> Path:
        """Write ``.npz`` (exact, reloadable) or ``.csv`` (documented columns) by suffix."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".csv":
            self._save_csv(path)
        elif path.suffix == ".npz":
            self._save_npz(path)
        else:
            raise SlicingError(f"{path}: a timed path is saved as .npz or .csv")
        return path

    def _header(self) -> dict:
        return {"format": "aerial-print timed UAV path", "version": 1,
                "extruder_length": self.extruder_length, "features": self.features,
                "params": self.params.to_dict() if self.params else None, **self.meta}

    def _save_npz(self, path: Path) -> None:
        arrays = {"t": self.t, "p": self.p, "v": self.v, "extrude": self.extrude,
                  "layer": self.layer, "feature": self.feature,
                  "extrude_intervals": self.extrude_intervals,
                  "header": np.array(json.dumps(self._header()))}
        if self.tip_path is not None:
            tp = self.tip_path
            arrays.update(tip_points=tp.points, tip_extrude=tp.extrude, tip_layer=tp.layer,
                          tip_feature=tp.feature,
                          tip_features=np.array(json.dumps(tp.features)))
        np.savez_compressed(path, **arrays)

    def _save_csv(self, path: Path) -> None:
        tip = self.tip
        data = np.column_stack([self.t, self.p, self.v, self.extrude.astype(int), self.layer,
                                self.feature, tip])
        header = "# " + json.dumps(self._header()) + "\n" + ",".join(CSV_COLUMNS)
        fmt = ["%.4f"] + ["%.6f"] * 6 + ["%d"] * 3 + ["%.6f"] * 3
        np.savetxt(path, data, delimiter=",", header=header, comments="", fmt=fmt)

    @classmethod
    def load(cls, path: Path | str) -> TimedPath:
        """Read a path written by :meth:`save` (``.npz`` or ``.csv``)."""
        path = Path(path)
        if not path.is_file():
            raise SlicingError(f"timed path file not found: {path}")
        try:
            if path.suffix == ".npz":
                return cls._load_npz(path)
            if path.suffix == ".csv":
                return cls._load_csv(path)
        except (OSError, ValueError, KeyError) as exc:
            raise SlicingError(f"{path}: not a readable timed path ({exc})") from exc
        raise SlicingError(f"{path}: a timed path is a .npz or .csv file")

    @classmethod
    def _load_npz(cls, path: Path) -> TimedPath:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            tip = None
            if "tip_points" in z:
                tip = TipPath(z["tip_points"], z["tip_extrude"], z["tip_layer"],
                              z["tip_feature"], json.loads(str(z["tip_features"])))
            params = PathParams(**header["params"]) if header.get("params") else None
            return cls(t=z["t"], p=z["p"], v=z["v"], extrude=z["extrude"], layer=z["layer"],
                       feature=z["feature"], features=header["features"],
                       extruder_length=float(header["extruder_length"]),
                       extrude_intervals=z["extrude_intervals"], tip_path=tip, params=params,
                       meta=_extra(header))

    @classmethod
    def _load_csv(cls, path: Path) -> TimedPath:
        with path.open(encoding="utf-8") as fh:
            first = fh.readline()
        if not first.startswith("# "):
            raise ValueError("missing the JSON header line")
        header = json.loads(first[2:])
        data = np.loadtxt(path, delimiter=",", skiprows=2, ndmin=2)
        t = data[:, 0]
        extrude = data[:, 7].astype(bool)
        params = PathParams(**header["params"]) if header.get("params") else None
        return cls(t=t, p=data[:, 1:4], v=data[:, 4:7], extrude=extrude,
                   layer=data[:, 8].astype(int), feature=data[:, 9].astype(int),
                   features=header["features"], extruder_length=float(header["extruder_length"]),
                   extrude_intervals=_intervals(t, extrude), params=params, meta=_extra(header))


def _extra(header: dict) -> dict:
    skip = {"format", "version", "extruder_length", "features", "params"}
    return {k: v for k, v in header.items() if k not in skip}


def _intervals(t: np.ndarray, on: np.ndarray) -> np.ndarray:
    """Start/end times of the runs where ``on[i]`` holds from ``t[i]`` to ``t[i+1]``."""
    if len(t) < 2:
        return np.zeros((0, 2))
    seg = on[:-1].astype(int)
    edges = np.diff(np.concatenate([[0], seg, [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return np.column_stack([t[starts], t[ends]]) if len(starts) else np.zeros((0, 2))


def build_timed_path(tip: TipPath, params: PathParams, meta: dict | None = None) -> TimedPath:
    """Time-parametrise a tip path into the UAV reference (see :mod:`.path_timing`)."""
    ph = flight_phases(tip, params)
    total = float(ph.t0[-1] + ph.duration[-1])
    grid = np.arange(0.0, total, params.dt)
    t = np.unique(np.concatenate([grid, ph.t0, [total]]))
    pos, vel, k = evaluate_phases(ph, t)
    offset = np.array([0.0, 0.0, params.extruder_length])
    # The flag of a sample describes the motion that follows it.
    extrude = ph.extrude[k].copy()
    extrude[-1] = False
    starts = ph.t0[ph.extrude]
    ends = starts + ph.duration[ph.extrude]
    intervals = _merge(np.column_stack([starts, ends])) if len(starts) else np.zeros((0, 2))
    return TimedPath(t=t, p=pos + offset, v=vel, extrude=extrude, layer=ph.layer[k],
                     feature=ph.feature[k], features=list(tip.features),
                     extruder_length=params.extruder_length, extrude_intervals=intervals,
                     tip_path=tip, params=params, meta=dict(meta or {}))


def _merge(iv: np.ndarray) -> np.ndarray:
    out = [list(iv[0])]
    for a, b in iv[1:]:
        if a <= out[-1][1] + 1e-9:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return np.asarray(out)
