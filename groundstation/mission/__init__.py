"""Mission files: TOML schema, defaults and validation."""

from .loader import load_mission, parse_mission
from .schema import (
    ExtruderSettings,
    FleetSettings,
    LoggingSettings,
    MeshSettings,
    Mission,
    NmpcSettings,
    RunSettings,
    SearchSettings,
    SitlSettings,
    SlicerSettings,
    UavSettings,
)

__all__ = [
    "ExtruderSettings",
    "FleetSettings",
    "LoggingSettings",
    "MeshSettings",
    "Mission",
    "NmpcSettings",
    "RunSettings",
    "SearchSettings",
    "SitlSettings",
    "SlicerSettings",
    "UavSettings",
    "load_mission",
    "parse_mission",
]
