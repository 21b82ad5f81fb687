"""The bad-input corpus of the three validated formats (mission, emulator config, plan.json).

Each case is a broken document; :func:`messages` runs it through the real reader and returns the
problems it reports, with the case's folder replaced by ``<dir>`` so the result is stable. The
expected messages are stored in ``tests/data/validation_messages.json``; they were recorded from
the hand-written readers that came before the pydantic models, so the test that compares them
proves the move changed no message. Regenerate (only when a message is meant to change) with
``python tests/validation_corpus.py --write``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RING = ROOT / "missions/meshes/small_ring.stl"
GOLDEN = ROOT / "tests/data/validation_messages.json"

BASE = f"""
name = "m"
[mesh]
path = "{RING}"
[fleet]
[[fleet.uavs]]
name = "a"
material_m3 = 0.02
base = [0, 0, 0]
"""

MISSIONS: dict[str, str] = {
    "empty": "",
    "only_fleet": "[fleet]\n",
    "unknown_top": BASE + "colour = 'red'\n",
    "unknown_section_key": BASE + "[search]\nnormal = 4\n",
    "unknown_section": BASE + "[extras]\na = 1\n",
    "name_wrong_type": BASE.replace('name = "m"', "name = 3"),
    "float_is_string": BASE + "[sitl]\nspeed = 'fast'\n",
    "float_is_bool": BASE + "[sitl]\nspeed = true\n",
    "float_is_inf": BASE + "[sitl]\nspeed = inf\n",
    "float_is_nan": BASE + "[sitl]\nspeed = nan\n",
    "float_gt": BASE + "[slicer]\nlayer_height = -0.05\n",
    "float_gt_zero_int": BASE + "[slicer]\nlayer_height = 0\n",
    "float_le": BASE + "[sitl]\nspeed = 5000\n",
    "float_lt": BASE + "[run]\nbattery_reserve = 1\n",
    "float_ge": BASE + "[search]\ng_disp = -1\n",
    "int_is_float": BASE + "[search]\nnormals = 1.5\n",
    "int_is_bool": BASE + "[search]\nnormals = false\n",
    "int_is_string": BASE + "[search]\nnormals = '4'\n",
    "int_ge": BASE + "[search]\nnormals = 0\n",
    "int_le": BASE + "[search]\nnormals = 5000\n",
    "bool_is_int": BASE + "[sitl]\nenabled = 1\n",
    "str_is_int": BASE + "[slicer]\ncura_engine = 5\n",
    "literal": BASE + "[slicer]\nbackend = 'simplify3d'\n",
    "literal_wrong_type": BASE + "[run]\nallocation = 3\n",
    "angle_bound": BASE + "[search]\nphi_conn_max_deg = 120\n",
    "angle_zero": BASE + "[search]\nphi_conn_max_deg = 0\n",
    "angle_radians_key": BASE + "[search]\nphi_conn_max = 0.5\n",
    "angle_is_string": BASE + "[slicer]\ninfill_angle_deg = 'x'\n",
    "vec_short": BASE.replace("base = [0, 0, 0]", "base = [0, 0]"),
    "vec_long": BASE.replace("base = [0, 0, 0]", "base = [0, 0, 0, 0]"),
    "vec_not_array": BASE.replace("base = [0, 0, 0]", "base = 3"),
    "vec_item_string": BASE.replace("base = [0, 0, 0]", "base = [0, 'a', 0]"),
    "vec_item_bool": BASE.replace("base = [0, 0, 0]", "base = [0, true, 0]"),
    "list_length": BASE + "[nmpc]\nq_x = [1, 2, 3]\n",
    "list_item_bound": BASE + "[nmpc]\nq_u = [1, -2, 3]\n",
    "list_items_bad": BASE + "[nmpc]\nq_du = [1, 'x', -3]\n",
    "list_not_array": BASE + "[nmpc]\ndrag = 0.1\n",
    "nmpc_u_bounds": BASE + "[nmpc]\nu_min = [20, 0.3, 0]\n",
    "section_not_table": BASE + "search = 3\n",
    "uavs_not_array": BASE.replace("[[fleet.uavs]]", "[[fleet.uav]]"),
    "uav_missing_keys": BASE.replace("material_m3 = 0.02\nbase = [0, 0, 0]\n", ""),
    "uav_bad_material": BASE.replace("material_m3 = 0.02", "material_m3 = -1"),
    "uav_hover_bound": BASE + "hover_thrust = 1.0\n",
    "uav_heavy_load": BASE.replace("material_m3 = 0.02", "material_m3 = 0.2"),
    "uav_duplicate": BASE + '[[fleet.uavs]]\nname = "a"\nmaterial_m3 = 0.01\nbase = [1, 1, 0]\n',
    "fleet_empty": BASE.split("[[fleet.uavs]]")[0],
    "mesh_missing": BASE.replace(str(RING), "nowhere.stl"),
    "mesh_path_empty": BASE.replace(str(RING), ""),
    "mesh_path_int": BASE.replace(f'"{RING}"', "5"),
    "mesh_units": BASE.replace("[fleet]", "units = 'inch'\n[fleet]"),
    "geofence_one_corner": BASE + "[run]\ngeofence_min = [0, 0, 0]\n",
    "geofence_inverted": BASE + "[run]\ngeofence_min = [0, 0, 0]\ngeofence_max = [1, -1, 1]\n",
    "logging_compression": BASE + "[logging]\ncompression = 'gzip'\n",
    "faults_unknown_uav": BASE + "[[faults.vehicle]]\nuav = 'zz'\nreboot_at = 5\n",
    "faults_twice": BASE + "[[faults.vehicle]]\nuav = 'a'\n[[faults.vehicle]]\nuav = 'a'\n",
    "faults_without_sitl": BASE + "[sitl]\nenabled = false\n[faults]\nlatency = 0.5\n",
    "faults_vehicle_bad": BASE + "[[faults.vehicle]]\nuav = 'a'\nmotor_factor = 0.1\nx = 1\n",
    "faults_vehicle_no_uav": BASE + "[[faults.vehicle]]\nreboot_at = 5\n",
    "security_missing_file": BASE + "[security]\nsigning_key_file = 'no_key'\n",
    "security_required": BASE + "[security]\nrequire_signing = true\n",
    "many": """
name = 3
[mesh]
path = "missing.stl"
unitz = "m"
[fleet]
[[fleet.uavs]]
name = "a"
material_m3 = -1
base = [0, 0]
[[fleet.uavs]]
name = "a"
material_m3 = "lots"
base = [0, 0, 0]
[search]
phi_conn_max_deg = 120
normals = 1.5
[slicer]
backend = "simplify3d"
[nmpc]
u_min = [20, 0, 0]
[run]
geofence_max = [1, 1, 1]
[logging]
chunk_size = 12
""",
}

EMULATOR: dict[str, Any] = {
    "not_a_table_vehicles": {"vehicles": 3},
    "unknown_top": {"colour": "red"},
    "unknown_nested": {"mocap": {"rte": 10}, "vehicles": [{"mas": 1}]},
    "speed_negative": {"speed": -1},
    "speed_string": {"speed": "fast"},
    "speed_bool": {"speed": True},
    "speed_inf": {"speed": float("inf")},
    "seed_float": {"seed": 1.5},
    "seed_bool": {"seed": True},
    "port_range": {"base_port": 80},
    "port_overflow": {"base_port": 65535, "vehicles": [{}, {}]},
    "host_empty": {"host": ""},
    "host_int": {"host": 5},
    "physics_rate": {"physics_rate": 100},
    "mocap_not_table": {"mocap": 3},
    "mocap_bad": {"mocap": {"rate": "fast", "dropout_rate": 1.5, "latency": -1}},
    "mocap_angle": {"mocap": {"attitude_noise_deg": 45}},
    "mocap_angle_radians_key": {"mocap": {"attitude_noise": 0.1}},
    "disturbance_wind": {"disturbances": {"wind_mean": [1, 2]}},
    "disturbance_wind_items": {"disturbances": {"wind_mean": [1, "a", True]}},
    "faults_bad": {"faults": {"loss_to_vehicle_percent": 150, "jitter": "x"}},
    "no_vehicles": {"vehicles": []},
    "too_many_vehicles": {"vehicles": [{}] * 251},
    "vehicle_not_table": {"vehicles": [3]},
    "vehicle_bad": {"vehicles": [{"start": [0, 0], "hover_thrust": 1.2, "yaw_deg": 270}]},
    "vehicle_inertia": {"vehicles": [{"inertia": [0.1, 0, 0.1]}]},
    "vehicle_cells": {"vehicles": [{"battery_cells": 20}, {"battery_cells": 2.5}]},
    "vehicle_faults": {"vehicles": [{"motor_factor": 0.1, "link_drop_duration": -1}]},
    "signing_short": {"signing_key": "abcd"},
    "signing_not_hex": {"signing_key": "zz" * 32},
    "signing_int": {"signing_key": 5},
    "many": {"speed": -1, "colour": "red", "mocap": {"rate": "fast", "dropout_rate": 1.5},
             "vehicles": [{"start": [0, 0], "hover_thrust": 1.2}]},
}

_CHUNK = {"id": 0, "mesh": "chunks/a.stl", "volume_m3": 0.1, "seed": True, "positive_faces": 1,
          "order": 0, "depends_on": [], "bounds": [[0, 0, 0], [1, 1, 1]]}
_PLAN = {"version": 1, "mission": "m", "settings_hash": "",
         "planes": [{"id": 0, "normal": [0, 0, 1], "origin": [0, 0, 0]}],
         "chunks": [_CHUNK, {**_CHUNK, "id": 1, "order": 1, "depends_on": [0]}],
         "order": [0, 1], "tree": {"plane": 0, "left": {"chunk": 0}, "right": {"chunk": 1}}}


def _plan(**changes: Any) -> dict:
    return {**_PLAN, **changes}


def _chunk(**changes: Any) -> list:
    return [{**_CHUNK, **changes}, {**_CHUNK, "id": 1, "order": 1, "depends_on": [0]}]


PLANS: dict[str, Any] = {
    "not_object": [1, 2],
    "empty": {},
    "version_other": _plan(version=99),
    "version_string": _plan(version="1"),
    "mission_int": _plan(mission=3),
    "hash_int": _plan(settings_hash=3),
    "planes_not_list": _plan(planes=3),
    "plane_not_table": _plan(planes=[3]),
    "plane_bad": _plan(planes=[{"id": "0", "normal": [0, 0, 2], "origin": [0, 0]}]),
    "plane_normal_items": _plan(planes=[{"id": 0, "normal": [0, "a", 1], "origin": [0, 0, 0]}]),
    "plane_normal_nan": _plan(planes=[{"id": 0, "normal": [0, 0, float("nan")],
                                       "origin": [0, 0, 0]}]),
    "plane_missing": _plan(planes=[{"id": 0}]),
    "plane_ids_twice": _plan(planes=[_PLAN["planes"][0], _PLAN["planes"][0]]),
    "chunk_missing_keys": _plan(chunks=[{"id": 0}]),
    "chunk_bad": _plan(chunks=_chunk(mesh="chunks/none.stl", volume_m3=-1, seed="yes",
                                     positive_faces=1.5, depends_on=[7], bounds=[[0, 0, 0]])),
    "chunk_bool_id": _plan(chunks=_chunk(id=True)),
    "chunk_volume_bool": _plan(chunks=_chunk(volume_m3=True)),
    "chunk_deps_bad": _plan(chunks=_chunk(depends_on=["a"])),
    "chunk_deps_not_list": _plan(chunks=_chunk(depends_on=3)),
    "chunk_bounds_items": _plan(chunks=_chunk(bounds=[[0, 0], [1, 1, 1]])),
    "chunk_bounds_not_list": _plan(chunks=_chunk(bounds=3)),
    "chunk_mesh_int": _plan(chunks=_chunk(mesh=3)),
    "chunk_ids_twice": _plan(chunks=_chunk(id=1)),
    "chunk_order_wrong": _plan(chunks=_chunk(order=1)),
    "order_bad": _plan(order=[0, "1"]),
    "order_missing_chunk": _plan(order=[0]),
    "order_not_list": _plan(order=3),
    "tree_not_table": _plan(tree=3),
    "tree_bad_chunk": _plan(tree={"plane": 0, "left": {"chunk": 0}, "right": {"chunk": 5}}),
    "tree_bad_plane": _plan(tree={"plane": 4, "left": {"chunk": 0}, "right": {"chunk": 1}}),
    "tree_bad_node": _plan(tree={"plane": 0, "left": {"chunk": 0}, "right": {"x": 1}}),
    "tree_parts_empty": _plan(tree={"parts": []}),
    "tree_parts": _plan(tree={"parts": [{"chunk": 0}, {"chunk": 9}, 3]}),
    "tree_node_not_table": _plan(tree={"plane": 0, "left": 3, "right": {"chunk": 1}}),
}


def _normalise(text: str, base: Path) -> str:
    return text.replace(str(base.resolve()), "<dir>").replace(str(base), "<dir>")


def mission_messages(text: str, base: Path) -> list[str]:
    """Problems the mission reader reports for ``text`` (empty when it is valid)."""
    from groundstation.errors import MissionError
    from groundstation.mission import parse_mission

    try:
        parse_mission(text, base_dir=base)
    except MissionError as exc:
        return [_normalise(p, base) for p in exc.problems]
    return []


def emulator_messages(doc: Any) -> list[str]:
    """Problems the emulator's configuration reader reports for ``doc``."""
    from sitl_emulator.config import config_from_dict
    from sitl_emulator.errors import SitlConfigError

    try:
        config_from_dict(doc)
    except SitlConfigError as exc:
        return list(exc.problems)
    return []


def plan_messages(doc: Any, base: Path) -> list[str]:
    """Problems ``read_plan`` reports for ``doc`` written as ``base/plan.json``."""
    from groundstation.errors import PlanningError
    from groundstation.planning.plan_file import read_plan

    (base / "chunks").mkdir(parents=True, exist_ok=True)
    (base / "chunks" / "a.stl").write_text("solid a\nendsolid a\n")
    (base / "plan.json").write_text(json.dumps(doc))
    try:
        read_plan(base)
    except PlanningError as exc:
        return _normalise(exc.message, base).splitlines()
    return []


def messages(base: Path) -> dict[str, list[str]]:
    """Every case of the corpus and the problems reported for it."""
    out: dict[str, list[str]] = {}
    for name, text in MISSIONS.items():
        d = base / f"mission_{name}"
        d.mkdir(parents=True, exist_ok=True)
        out[f"mission:{name}"] = mission_messages(text, d)
    for name, doc in EMULATOR.items():
        out[f"emulator:{name}"] = emulator_messages(doc)
    for name, doc in PLANS.items():
        out[f"plan:{name}"] = plan_messages(doc, base / f"plan_{name}")
    return out


if __name__ == "__main__":
    import os
    import tempfile

    os.environ.pop("AERIAL_PRINT_SIGNING_KEY", None)
    with tempfile.TemporaryDirectory() as tmp:
        found = messages(Path(tmp))
    if "--write" in sys.argv:
        GOLDEN.write_text(json.dumps(found, indent=1, sort_keys=True) + "\n")
    else:
        print(json.dumps(found, indent=1, sort_keys=True))
