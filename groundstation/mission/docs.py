"""Render the mission format reference (docs/mission-format.md) from the schema itself.

The document is generated so that it can never drift from the code; a test compares the file in
the repository with a fresh rendering.
"""

from __future__ import annotations

import dataclasses
from typing import get_type_hints

from .schema import Mission, UavSettings
from .typed_toml import describe, toml_key

INTRO = """# Mission file format

A mission is one TOML file. Every problem in it is reported at once with its key path, for
example `fleet.uavs[1].material_m3: must be > 0, got -1.0`, and the command exits with code 2.
Unknown keys are errors (a typo never falls back to a default silently). Paths are relative to the
mission file. Units are SI: metres, seconds, kilograms, cubic metres; angles are written in
degrees with a `_deg` suffix and used in radians inside the code. The world frame is ENU (x east,
y north, z up), the mesh's own frame.

Regenerate this file with `groundstation mission-doc > docs/mission-format.md`.

Bundled examples: `missions/paper_rectangle.toml` (the paper's experiment) and
`missions/quick_demo.toml`.
"""


def render() -> str:
    """The whole mission format reference as Markdown."""
    out = [INTRO]
    hints = get_type_hints(Mission)
    top = [f for f in dataclasses.fields(Mission) if f.init and f.name != "source"]
    out.append("## Top level\n")
    out.append(_table([r for r in describe(Mission) if "." not in r[0]]))
    for f in top:
        tp = hints[f.name]
        if not dataclasses.is_dataclass(tp):
            continue
        out.append(f"## [{toml_key(f)}]\n")
        out.append(f"{(tp.__doc__ or '').strip()}\n")
        out.append(_table(describe(tp, toml_key(f))))
        if f.name == "fleet":
            out.append("### [[fleet.uavs]] (one table per UAV)\n")
            out.append(f"{(UavSettings.__doc__ or '').strip()}\n")
            out.append(_table(describe(UavSettings, "fleet.uavs[i]")))
    return "\n".join(out)


def _table(rows: list[tuple[str, str, str, str]]) -> str:
    lines = ["| key | type | default | meaning |", "| --- | --- | --- | --- |"]
    for key, tp, default, doc in rows:
        lines.append(f"| `{key}` | {tp} | `{default}` | {doc} |".replace("\n", " "))
    return "\n".join(lines) + "\n"
