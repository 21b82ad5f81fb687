"""``groundstation check MISSION``: validate a mission file and print what it resolves to."""

from __future__ import annotations

import argparse
import math

from ..mission import load_mission

NAME = "check"
HELP = "validate a mission file and show its main settings"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", help="mission TOML file")


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    print(f"mission {mission.name!r}: OK")
    print(f"  mesh      {mission.mesh.path} ({mission.mesh.units})")
    print(f"  fleet     {len(mission.fleet.uavs)} UAV(s): "
          + ", ".join(f"{u.name} {u.material_m3:.4g} m^3" for u in mission.fleet.uavs))
    print(f"  phi_max   {math.degrees(mission.phi_max):.1f} deg")
    print(f"  slicer    {mission.slicer.backend}, layer {mission.slicer.layer_height} m, "
          f"bead {mission.slicer.bead_width} m")
    print(f"  emulator  {'on' if mission.sitl.enabled else 'off'}, speed x{mission.sitl.speed:g}")
    return 0
