"""Render the mission format reference (docs/mission-format.md) from the pydantic models.

The document is generated so that it can never drift from the code; a test compares the file in
the repository with a fresh rendering.
"""

from __future__ import annotations

import dataclasses
from typing import get_type_hints

from sitl_emulator.settings import describe, file_key, internal

from .schema import Mission, UavSettings

INTRO = """# Mission file format

A mission is one TOML file. Every problem in it is reported at once with its key path, for
example `fleet.uavs[1].material_m3: must be > 0, got -1.0`, and the command exits with code 2.
Unknown keys are errors (a typo never falls back to a default silently). Paths are relative to the
mission file. Units are SI: metres, seconds, kilograms, cubic metres; angles are written in
degrees with a `_deg` suffix and used in radians inside the code. The world frame is ENU (x east,
y north, z up), the mesh's own frame.

The sections are pydantic dataclasses in `groundstation/mission/schema.py`; this page is
generated from them. Regenerate it with `groundstation mission-doc > docs/mission-format.md`.

Bundled examples: `missions/paper_rectangle.toml` (the paper's experiment) and
`missions/quick_demo.toml`.

Adding a setting is one line in its section class, for example in `RunSettings`:
`extrude_error_max: float = setting(0.05, gt=0, doc="...")` (bounds `gt`, `ge`, `lt`, `le`;
`length=` for arrays; `angle=True` for a `<name>_deg` key held in radians). A new section is a
class decorated with `@section` and listed as a field of `Mission`. Then regenerate this page;
`tests/test_mission.py` fails until it matches.
"""


def render() -> str:
    """The whole mission format reference as Markdown."""
    out = [INTRO]
    out.append("## Top level\n")
    out.append(_table([r for r in describe(Mission, flatten=False)
                       if not r[1].endswith("Settings")]))
    hints = get_type_hints(Mission)
    for name, info in Mission.__pydantic_fields__.items():
        section = hints[name]
        if internal(info) or not dataclasses.is_dataclass(section):
            continue
        key = file_key(name, info)
        out.append(f"## [{key}]\n")
        out.append(f"{(section.__doc__ or '').strip()}\n")
        out.append(_table(describe(section, key)))
        if name == "fleet":
            out.append("### [[fleet.uavs]] (one table per UAV)\n")
            out.append(f"{(UavSettings.__doc__ or '').strip()}\n")
            out.append(_table(describe(UavSettings, "fleet.uavs[i]")))
    return "\n".join(out)


def _table(rows: list[tuple[str, str, object, str]]) -> str:
    lines = ["| key | type | default | meaning |", "| --- | --- | --- | --- |"]
    for key, tp, default, doc in rows:
        lines.append(f"| `{key}` | {tp} | `{default!r}` | {doc} |".replace("\n", " "))
    return "\n".join(lines) + "\n"
