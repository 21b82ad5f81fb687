"""Turn a parsed TOML table into nested, validated dataclasses.

Why a small engine of our own: the mission format must report *every* error at once with its key
path (``fleet.uavs[1].material_m3: must be > 0``), reject unknown keys (a typo must not silently
fall back to a default), convert degrees to radians in exactly one place, and resolve file paths
against the mission file. The schema lives in plain dataclasses (``schema.py``); constraints live
in each field's metadata, declared with :func:`setting`.

Conventions understood here:

* ``setting(default, gt=0, ge=, le=, lt=, choices=, length=, doc=)`` bounds a value.
* ``setting(..., angle=True)``: the field holds radians; the TOML key is ``<name>_deg`` in degrees.
* ``Path`` fields are resolved relative to the mission file's folder.
* ``tuple[float, ...]`` / ``list[float]`` accept TOML arrays; ``length`` fixes their size.
* ``list[SomeDataclass]`` accepts an array of tables.
* A dataclass may define ``_check(self, path) -> list[str]`` for cross-field rules.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

_MISSING = dataclasses.MISSING


def setting(
    default: Any = _MISSING,
    *,
    default_factory: Any = _MISSING,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    length: int | None = None,
    angle: bool = False,
    doc: str = "",
) -> Any:
    """Declare a mission setting with its bounds and documentation."""
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le, "length": length, "angle": angle, "doc": doc}
    if default_factory is not _MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def toml_key(field: dataclasses.Field) -> str:
    """The key a field is written under in TOML (angles carry a ``_deg`` suffix)."""
    return f"{field.name}_deg" if field.metadata.get("angle") else field.name


class _Reader:
    def __init__(self, base_dir: Path) -> None:
        self.base_dir = base_dir
        self.problems: list[str] = []

    def fail(self, path: str, message: str) -> None:
        self.problems.append(f"{path}: {message}" if path else message)

    # -- dataclasses -----------------------------------------------------------------------------
    def read_dataclass(self, cls: type, raw: Any, path: str) -> Any:
        if not isinstance(raw, dict):
            self.fail(path, f"must be a table, got {type(raw).__name__}")
            return None
        hints = get_type_hints(cls)
        fields = {toml_key(f): f for f in dataclasses.fields(cls) if f.init}
        for key in raw:
            if key not in fields:
                known = ", ".join(sorted(fields))
                self.fail(_join(path, key), f"unknown key (known keys: {known})")
        values: dict[str, Any] = {}
        ok = True
        for key, f in fields.items():
            sub = _join(path, key)
            if key in raw:
                meta = _degrees_meta(f.metadata) if f.metadata.get("angle") else f.metadata
                value, good = self.read_value(hints[f.name], raw[key], sub, meta)
                if not good:
                    ok = False
                    continue
                if f.metadata.get("angle") and value is not None:
                    value = _deg_to_rad(value)
                values[f.name] = value
            elif f.default is _MISSING and f.default_factory is _MISSING:
                self.fail(sub, "is required")
                ok = False
        if not ok:
            return None
        try:
            obj = cls(**values)
        except (TypeError, ValueError) as exc:  # a __post_init__ may refuse a combination
            self.fail(path, str(exc))
            return None
        check = getattr(obj, "_check", None)
        if check is not None:
            for problem in check(path):
                self.problems.append(problem)
        return obj

    # -- values ----------------------------------------------------------------------------------
    def read_value(self, tp: Any, raw: Any, path: str, meta: Any) -> tuple[Any, bool]:
        origin = get_origin(tp)
        args = get_args(tp)
        if origin in (typing.Union, types.UnionType):
            non_none = [a for a in args if a is not type(None)]
            if raw is None:
                return None, True
            return self.read_value(non_none[0], raw, path, meta)
        if dataclasses.is_dataclass(tp):
            obj = self.read_dataclass(tp, raw, path)
            return obj, obj is not None
        if origin is Literal:
            if raw not in args:
                choices = ", ".join(repr(a) for a in args)
                self.fail(path, f"must be one of {choices}, got {raw!r}")
                return None, False
            return raw, True
        if origin in (list, tuple):
            return self.read_sequence(tp, origin, args, raw, path, meta)
        if tp is Path:
            if not isinstance(raw, str) or not raw:
                self.fail(path, "must be a file path (a non-empty string)")
                return None, False
            p = Path(raw).expanduser()
            return (p if p.is_absolute() else (self.base_dir / p)).resolve(), True
        if tp is bool:
            if not isinstance(raw, bool):
                self.fail(path, f"must be true or false, got {raw!r}")
                return None, False
            return raw, True
        if tp is int:
            if isinstance(raw, bool) or not isinstance(raw, int):
                self.fail(path, f"must be an integer, got {raw!r}")
                return None, False
            return raw, self.check_bounds(raw, path, meta)
        if tp is float:
            if isinstance(raw, bool) or not isinstance(raw, int | float):
                self.fail(path, f"must be a number, got {raw!r}")
                return None, False
            value = float(raw)
            if not math.isfinite(value):
                self.fail(path, f"must be finite, got {raw!r}")
                return None, False
            return value, self.check_bounds(value, path, meta)
        if tp is str:
            if not isinstance(raw, str):
                self.fail(path, f"must be a string, got {raw!r}")
                return None, False
            return raw, True
        raise TypeError(f"schema type {tp!r} at {path} is not supported")  # a bug in schema.py

    def read_sequence(
        self, tp: Any, origin: Any, args: tuple, raw: Any, path: str, meta: Any
    ) -> tuple[Any, bool]:
        if not isinstance(raw, list):
            self.fail(path, f"must be an array, got {raw!r}")
            return None, False
        item_tp = args[0] if args else Any
        length = meta.get("length") if meta else None
        if length is not None and len(raw) != length:
            self.fail(path, f"must have {length} elements, got {len(raw)}")
            return None, False
        items, ok = [], True
        item_meta = {k: v for k, v in (meta or {}).items() if k != "length"}
        for i, item in enumerate(raw):
            value, good = self.read_value(item_tp, item, f"{path}[{i}]", item_meta)
            ok &= good
            items.append(value)
        if not ok:
            return None, False
        return (tuple(items) if origin is tuple else items), True

    def check_bounds(self, value: float, path: str, meta: Any) -> bool:
        if not meta:
            return True
        rules = (
            ("gt", lambda v, b: v > b, "must be > {}"),
            ("ge", lambda v, b: v >= b, "must be >= {}"),
            ("lt", lambda v, b: v < b, "must be < {}"),
            ("le", lambda v, b: v <= b, "must be <= {}"),
        )
        for name, holds, message in rules:
            bound = meta.get(name)
            if bound is not None and not holds(value, bound):
                self.fail(path, f"{message.format(bound)}, got {value!r}")
                return False
        return True


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _degrees_meta(meta: Any) -> dict:
    """Angle bounds are declared in radians; the user writes degrees, so check in degrees."""
    out = dict(meta)
    for name in ("gt", "ge", "lt", "le"):
        if out.get(name) is not None:
            out[name] = round(math.degrees(out[name]), 9)
    return out


def _deg_to_rad(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return type(value)(math.radians(v) for v in value)
    return math.radians(value)


def read_typed(cls: type, raw: dict, base_dir: Path) -> tuple[Any, list[str]]:
    """Build ``cls`` from ``raw``; returns the object (None on failure) and all problems found."""
    reader = _Reader(base_dir)
    obj = reader.read_dataclass(cls, raw, "")
    return (obj if not reader.problems else None), reader.problems


def describe(cls: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """Rows of (key, type, default, doc) for documentation and ``groundstation mission-doc``."""
    rows = []
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if "doc" not in f.metadata:  # internal fields (e.g. Mission.source) are not settings
            continue
        key = _join(prefix, toml_key(f))
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows.extend(describe(tp, key))
            continue
        if f.default is not _MISSING:
            default = f.default
            if f.metadata.get("angle") and isinstance(default, float):
                default = round(math.degrees(default), 6)
        elif f.default_factory is not _MISSING:
            default = f.default_factory()
        else:
            default = "(required)"
        rows.append((key, _type_name(tp), repr(default), f.metadata.get("doc", "")))
    return rows


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " or ".join(f'"{a}"' for a in get_args(tp))
    if origin in (list, tuple):
        inner = get_args(tp)[0] if get_args(tp) else Any
        name = inner.__name__ if dataclasses.is_dataclass(inner) else _type_name(inner)
        return f"array of {name}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp))
    return getattr(tp, "__name__", str(tp))
