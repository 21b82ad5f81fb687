"""Settings files as pydantic dataclasses: one way to declare, validate and document a setting.

Used by the mission (``groundstation.mission.schema``), the emulator's configuration
(``sitl_emulator.config``) and ``plan.json``. It lives in the emulator's package because the
emulator must not import the ground station, while the ground station may import the emulator.

Why pydantic *dataclasses* with a layer of our own on top:

* the rest of the code treats settings as frozen dataclasses (``dataclasses.replace``,
  ``asdict``), and keeps doing so;
* a file must report *every* problem at once, each with its key path
  (``fleet.uavs[1].material_m3: must be > 0, got -1.0``) in the words the documentation uses,
  and reject unknown keys. Pydantic collects the problems, refuses unknown keys and missing
  ones, and builds the nested objects; :func:`validate_file` turns its errors into our
  messages, and the before-validator of :class:`Section` applies the file's typing rules (no
  ``true`` for a number, no ``1.5`` for an integer, finite numbers, bounds, fixed array lengths)
  and the conversions: degrees to radians, file paths relative to the file's folder.

Objects built in code (``dataclasses.replace``, tests) are not held to the file's rules: those
only apply through :func:`validate_file`, as they did before.

Declaring a setting is one line in a section class::

    @section
    class RunSettings(Section):
        extrude_error_max: float = setting(0.05, gt=0, doc="...")

``setting(default, gt=, ge=, lt=, le=, length=, angle=, secret=, doc=)``: ``angle=True`` keeps
radians in the object while the file holds ``<name>_deg`` in degrees (the bounds are given in
radians); ``length`` fixes an array's size; bounds apply to every element of an array. A section
may override :meth:`Section.cross_check` for rules across its fields, and define a classmethod
``read_<field>(raw)`` for a field whose file rules are its own; it returns messages, or
(relative key, message) pairs.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, Literal, dataclass_transform, get_args, get_origin, get_type_hints

from pydantic import (
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic.dataclasses import dataclass as pydantic_dataclass
from pydantic.fields import FieldInfo
from pydantic_core import PydanticCustomError, PydanticUndefined

CONFIG = ConfigDict(extra="forbid", validate_by_name=True, validate_by_alias=True,
                    arbitrary_types_allowed=True, revalidate_instances="never")
FILE = "settings_file"  # the validation context key set by validate_file

Problem = tuple[str, str]  # (key path relative to the section, message); "" is the section


def setting(default: Any = PydanticUndefined, *, default_factory: Callable[[], Any] | None = None,
            gt: float | None = None, ge: float | None = None, lt: float | None = None,
            le: float | None = None, length: int | None = None, angle: bool = False,
            secret: bool = False, doc: str = "") -> Any:
    """Declare a setting with its bounds and documentation (see the module docstring)."""
    extra = {"gt": gt, "ge": ge, "lt": lt, "le": le, "length": length, "angle": angle,
             "secret": secret}
    extra = {k: v for k, v in extra.items() if v is not None and v is not False}
    kwargs: dict[str, Any] = {"description": doc, "json_schema_extra": extra, "repr": not secret}
    if default_factory is not None:
        return Field(default_factory=default_factory, **kwargs)
    return Field(default, **kwargs)


def rules(info: FieldInfo) -> dict[str, Any]:
    """The bounds and flags a field was declared with."""
    extra = info.json_schema_extra
    return extra if isinstance(extra, dict) else {}


def file_key(name: str, info: FieldInfo) -> str:
    """The key a field is written under in a file (angles carry a ``_deg`` suffix)."""
    return f"{name}_deg" if rules(info).get("angle") else name


class Messages:
    """How one file format words its problems; a format overrides what it words differently."""

    top = ""  # how the whole document is named when a problem concerns it
    non_empty_strings = False  # True: "" is refused where a string is expected

    def bound(self, op: str, bound: float, value: float) -> str:
        return f"must be {op} {bound}, got {value!r}"

    def number(self, raw: Any) -> str:
        return f"must be a number, got {raw!r}"

    def not_finite(self, raw: Any) -> str:
        return f"must be finite, got {raw!r}"

    def integer(self, raw: Any) -> str:
        return f"must be an integer, got {raw!r}"

    def boolean(self, raw: Any) -> str:
        return f"must be true or false, got {raw!r}"

    def string(self, raw: Any) -> str:
        return f"must be a string, got {raw!r}"

    def path(self, raw: Any) -> str:
        return "must be a file path (a non-empty string)"

    def array(self, raw: Any) -> str:
        return f"must be an array, got {raw!r}"

    def tables(self, raw: Any) -> str:
        return f"must be an array, got {raw!r}"

    def length(self, want: int, raw: list) -> str:
        return f"must have {want} elements, got {len(raw)}"

    def table(self, raw: Any) -> str:
        return f"must be a table, got {type(raw).__name__}"

    def choice(self, choices: tuple, raw: Any) -> str:
        return f"must be one of {', '.join(repr(c) for c in choices)}, got {raw!r}"

    def unknown(self, known: list[str]) -> str:
        return f"unknown key (known keys: {', '.join(known)})"

    def required(self) -> str:
        return "is required"

    def angle_bound(self, bound: float) -> float:
        """A bound declared in radians, as shown to a user who writes degrees."""
        return round(math.degrees(bound), 9)

    def angle_value(self, value: float) -> float:
        return value

    def vector(self, tp: Any, raw: Any, length: int | None, meta: dict) -> list[Problem] | None:
        """A format may word a fixed-size vector's problems as one; None: item by item."""
        return None


class Section:
    """Base of every settings class (decorate subclasses with :func:`section`)."""

    MESSAGES: ClassVar[Messages] = Messages()

    def cross_check(self) -> list[Problem]:
        """Rules across fields, run when the section was read from a file and its fields are
        valid; (relative key, message) pairs."""
        return []

    @field_validator("*", mode="before")
    @classmethod
    def _file_rules(cls, raw: Any, info: ValidationInfo) -> Any:
        context = info.context or {}
        if not context.get(FILE) or info.field_name is None:
            return raw
        special = getattr(cls, f"read_{info.field_name}", None)
        if special is not None:  # a field whose file rules are its own (a secret, say)
            problems = [p if isinstance(p, tuple) else ("", p) for p in special(raw)]
            if problems:
                raise PydanticCustomError("settings", "{problems}", {"problems": problems})
            return raw
        field_info = cls.__pydantic_fields__[info.field_name]
        tp = _hints(cls)[info.field_name]
        reader = _RawReader(cls.MESSAGES, Path(context.get("base_dir", ".")))
        value = reader.read(tp, raw, "", rules(field_info))
        if reader.problems:
            raise PydanticCustomError("settings", "{problems}", {"problems": reader.problems})
        return value

    @model_validator(mode="after")
    def _cross_rules(self, info: ValidationInfo) -> Any:
        if (info.context or {}).get(FILE):
            problems = self.cross_check()
            if problems:
                raise PydanticCustomError("settings", "{problems}", {"problems": problems})
        return self

    # defined after _cross_rules so that it wraps it (pydantic chains validators in order)
    @model_validator(mode="wrap")
    @classmethod
    def _unknown_keys(cls, data: Any, handler: Any, info: ValidationInfo) -> Any:
        """Unknown keys are reported with the table's other problems, and do not keep its
        cross-field rules from running (a typo next to a missing file shows both)."""
        fields = getattr(cls, "__pydantic_fields__", None)
        config = getattr(cls, "__pydantic_config__", {})
        if (not (info.context or {}).get(FILE) or not isinstance(data, dict) or fields is None
                or config.get("extra") != "forbid"):
            return handler(data)
        known = {file_key(n, f) for n, f in fields.items() if not internal(f)}
        unknown = [k for k in data if k not in known]
        if not unknown:
            return handler(data)
        errors: list[dict] = [{"type": "unexpected_keyword_argument", "loc": (k,),
                               "input": data[k]} for k in unknown]
        try:
            handler({k: v for k, v in data.items() if k in known})
        except ValidationError as exc:
            errors += [_details(e) for e in exc.errors()]
        raise ValidationError.from_exception_data(cls.__name__, errors)


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = get_type_hints(cls)
    return _HINTS[cls]


def _details(error: Any) -> dict:
    """A pydantic error as the details that raise it again (custom ones keep their words)."""
    details = {"type": error["type"], "loc": tuple(error["loc"]), "input": error.get("input")}
    ctx = error.get("ctx")
    if error["type"] == "settings":
        details["type"] = PydanticCustomError("settings", "{problems}", ctx)
    elif ctx:
        details["ctx"] = ctx
    return details


@dataclass_transform(frozen_default=True, field_specifiers=(Field, FieldInfo))
def section(cls: type | None = None, *, unknown_keys: str = "forbid") -> Any:
    """Make ``cls`` a frozen pydantic dataclass whose angle fields read ``<name>_deg``.

    ``@section(unknown_keys="ignore")`` is for documents another program version may extend
    (``plan.json``); settings files refuse unknown keys.
    """

    def make(cls: type) -> type:
        for name, value in list(vars(cls).items()):
            if isinstance(value, FieldInfo) and rules(value).get("angle"):
                setattr(cls, name,
                        FieldInfo.merge_field_infos(value, validation_alias=f"{name}_deg"))
        config = CONFIG if unknown_keys == "forbid" else {**CONFIG, "extra": unknown_keys}
        return pydantic_dataclass(frozen=True, config=config)(cls)

    return make if cls is None else make(cls)


class _RawReader:
    """The file's typing rules for one value (after TOML or JSON parsing)."""

    def __init__(self, messages: Messages, base_dir: Path) -> None:
        self.m = messages
        self.base_dir = base_dir
        self.problems: list[Problem] = []

    def fail(self, key: str, message: str) -> None:
        self.problems.append((key, message))

    def read(self, tp: Any, raw: Any, key: str, meta: dict) -> Any:
        origin, args = get_origin(tp), get_args(tp)
        if origin in (typing.Union, types.UnionType):
            if raw is None:
                return None
            return self.read(next(a for a in args if a is not type(None)), raw, key, meta)
        if dataclasses.is_dataclass(tp) or origin is Literal or tp is Any:
            return raw  # pydantic reads tables and choices
        if origin in (list, tuple):
            return self.sequence(tp, origin, args, raw, key, meta)
        if tp is Path:
            if not isinstance(raw, str) or not raw:
                self.fail(key, self.m.path(raw))
                return raw
            p = Path(raw).expanduser()
            return (p if p.is_absolute() else self.base_dir / p).resolve()
        if tp is bool:
            if not isinstance(raw, bool):
                self.fail(key, self.m.boolean(raw))
            return raw
        if tp is int:
            if isinstance(raw, bool) or not isinstance(raw, int):
                self.fail(key, self.m.integer(raw))
                return raw
            self.bounds(raw, raw, key, meta)
            return raw
        if tp is float:
            if isinstance(raw, bool) or not isinstance(raw, int | float):
                self.fail(key, self.m.number(raw))
                return raw
            if not math.isfinite(raw):
                self.fail(key, self.m.not_finite(raw))
                return raw
            value = float(raw)
            self.bounds(value, value, key, meta)
            return math.radians(value) if meta.get("angle") else value
        if tp is str:
            if not isinstance(raw, str) or (not raw and self.m.non_empty_strings):
                self.fail(key, self.m.string(raw))
            return raw
        return raw

    def sequence(self, tp: Any, origin: Any, args: tuple, raw: Any, key: str,
                 meta: dict) -> Any:
        item_tp = args[0] if args else Any
        if dataclasses.is_dataclass(item_tp):
            if not isinstance(raw, list):
                self.fail(key, self.m.tables(raw))
            return raw
        length = meta.get("length")
        if length is None and origin is tuple and args and args[-1] is not Ellipsis:
            length = len(args)
        whole = self.m.vector(tp, raw, length, meta) if origin is tuple else None
        if whole is not None:
            for k, message in whole:
                self.fail(key + k, message)
            return tuple(float(v) for v in raw) if not whole else raw
        if not isinstance(raw, list):
            self.fail(key, self.m.array(raw))
            return raw
        if length is not None and len(raw) != length:
            self.fail(key, self.m.length(length, raw))
            return raw
        item_meta = {k: v for k, v in meta.items() if k != "length"}
        items = [self.read(item_tp, item, f"{key}[{i}]", item_meta) for i, item in enumerate(raw)]
        return tuple(items) if origin is tuple else items

    def bounds(self, value: float, shown: float, key: str, meta: dict) -> None:
        angle = bool(meta.get("angle"))
        for name, op, holds in (("gt", ">", lambda v, b: v > b), ("ge", ">=", lambda v, b: v >= b),
                                ("lt", "<", lambda v, b: v < b), ("le", "<=", lambda v, b: v <= b)):
            bound = meta.get(name)
            if bound is None:
                continue
            if angle:
                bound = self.m.angle_bound(bound)
            if not holds(value, bound):
                self.fail(key, self.m.bound(op, bound, self.m.angle_value(shown) if angle
                                            else shown))
                return


# -- reading a whole file -------------------------------------------------------------------------
def validate_file(cls: type, data: Any, base_dir: Path | None = None,
                  at: tuple = ()) -> tuple[Any, list[str]]:
    """Build ``cls`` from a parsed file; the object (None on failure) and every problem, each
    as ``key.path: message`` in the order of the file's sections. ``at``: where ``data`` sits
    in its document, for the key paths (``("chunks", 3)``)."""
    messages = cls.MESSAGES
    context = {FILE: True, "base_dir": str(base_dir or Path.cwd())}
    try:
        obj = _adapter(cls).validate_python(data, context=context, by_alias=True, by_name=False)
    except ValidationError as exc:
        return None, _problems(cls, messages, exc.errors(), at)
    return obj, []


_ADAPTERS: dict[type, TypeAdapter] = {}


def _adapter(cls: type) -> TypeAdapter:
    if cls not in _ADAPTERS:
        _ADAPTERS[cls] = TypeAdapter(cls)
    return _ADAPTERS[cls]


def key_path(loc: tuple) -> str:
    """``('fleet', 'uavs', 1, 'name')`` -> ``fleet.uavs[1].name``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out = f"{out}.{part}" if out else str(part)
    return out


def _join(path: str, key: str) -> str:
    if not key:
        return path
    if not path or key.startswith("["):
        return path + key
    return f"{path}.{key}"


def _problems(cls: type, messages: Messages, errors: list[dict], at: tuple = ()) -> list[str]:
    ordered: list[tuple[tuple, str]] = []
    for e in errors:
        inner = tuple(e["loc"])
        loc = at + inner
        kind = e["type"]
        raw = e.get("input")
        ctx = e.get("ctx") or {}
        if kind == "settings":
            base = key_path(loc)
            for key, message in ctx["problems"]:
                path = key[1:] if key.startswith("/") else _join(base, key)
                ordered.append((loc, f"{path}: {message}" if path else message))
            continue
        if kind in ("unexpected_keyword_argument", "extra_forbidden"):
            known = known_keys(_type_at(cls, inner[:-1]))
            line = f"{key_path(loc)}: {messages.unknown(known)}"
            # a table's unknown keys come first among its problems, as the file reads
            where = next((i for i, (other, _) in enumerate(ordered) if other[:len(loc) - 1]
                       == loc[:-1]), len(ordered))
            ordered.insert(where, (loc, line))
            continue
        if kind == "missing":
            message = messages.required()
        elif kind in ("dataclass_type", "dataclass_exact_type", "dict_type", "model_type"):
            message = messages.table(raw)
        elif kind in ("list_type", "tuple_type"):
            message = messages.tables(raw)
        elif kind == "literal_error":
            message = messages.choice(get_args(_type_at(cls, inner)), raw)
        else:  # a type the file rules do not cover: pydantic's own words
            message = e["msg"]
        path = key_path(loc) or messages.top
        ordered.append((loc, f"{path}: {message}" if path else message))
    return [line for _loc, line in ordered]


def _strip(tp: Any) -> Any:
    if get_origin(tp) in (typing.Union, types.UnionType):
        return next(a for a in get_args(tp) if a is not type(None))
    return tp


def _type_at(cls: type, loc: tuple) -> Any:
    """The declared type at a key path (for the known keys and the choices of a message)."""
    tp: Any = cls
    for part in loc:
        tp = _strip(tp)
        if isinstance(part, int):
            tp = get_args(tp)[0] if get_args(tp) else Any
        elif dataclasses.is_dataclass(tp):
            names = {file_key(n, f): n for n, f in tp.__pydantic_fields__.items()}
            tp = _hints(tp).get(names.get(part, part), Any)
        else:
            return Any
    return _strip(tp)


def internal(info: FieldInfo) -> bool:
    """A field the program sets and a file cannot (its alias starts with ``__``)."""
    return isinstance(info.validation_alias, str) and info.validation_alias.startswith("__")


def known_keys(tp: Any) -> list[str]:
    """The keys a file may use in the table of type ``tp``."""
    if not dataclasses.is_dataclass(tp):
        return []
    return sorted(file_key(n, f) for n, f in tp.__pydantic_fields__.items() if not internal(f))


# -- documentation --------------------------------------------------------------------------------
def describe(cls: type, prefix: str = "", flatten: bool = True) -> list[tuple[str, str, Any, str]]:
    """(key, type name, default, doc) of every documented setting of ``cls``; nested sections
    are listed under their key when ``flatten``."""
    rows = []
    hints = _hints(cls)
    for name, f in cls.__pydantic_fields__.items():
        if internal(f):
            continue
        key = f"{prefix}.{file_key(name, f)}" if prefix else file_key(name, f)
        tp = hints[name]
        if flatten and dataclasses.is_dataclass(tp):
            rows.extend(describe(tp, key))
            continue
        if f.default_factory is not None:
            default: Any = f.default_factory()
        elif f.default is PydanticUndefined:
            default = "(required)"
        else:
            default = f.default
            if rules(f).get("angle") and isinstance(default, float):
                default = round(math.degrees(default), 6)
        rows.append((key, type_name(tp), default, f.description))
    return rows


def type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " or ".join(f'"{a}"' for a in get_args(tp))
    if origin in (list, tuple):
        inner = get_args(tp)[0] if get_args(tp) else Any
        name = inner.__name__ if dataclasses.is_dataclass(inner) else type_name(inner)
        return f"array of {name}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(type_name(a) for a in get_args(tp))
    return getattr(tp, "__name__", str(tp))
