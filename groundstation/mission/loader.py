"""Read a mission TOML file into a validated :class:`Mission`, reporting every problem at once."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from sitl_emulator.settings import validate_file

from ..errors import MissionError
from .schema import Mission


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission file; raise :class:`MissionError` listing every problem."""
    path = Path(path)
    if not path.exists():
        raise MissionError([f"file not found: {path}"], source=str(path))
    if path.is_dir():
        raise MissionError([f"is a directory, not a mission file: {path}"], source=str(path))
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionError([f"cannot read the file: {exc}"], source=str(path)) from None
    return parse_mission(text, base_dir=path.resolve().parent, source=path)


def parse_mission(text: str, base_dir: Path, source: Path | None = None) -> Mission:
    """Validate mission TOML text; paths inside resolve against ``base_dir``."""
    label = str(source) if source else "mission"
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError([f"not valid TOML: {exc}"], source=label) from None
    mission, problems = validate_file(Mission, raw, base_dir)
    if problems:
        raise MissionError(problems, source=label)
    return dataclasses.replace(mission, source=source.resolve() if source else None)
