"""CuraEngine backend: real CuraEngine output read by our interpreter and compared with ours.

CuraEngine comes from Debian's 'cura-engine' (installed by scripts/install-system-deps.sh). In
CI (env CI set) a missing CuraEngine is a failure, not a skip.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest
from test_slicing_support import box, paper_mission, with_slicer

from groundstation.errors import SlicingError
from groundstation.slicing.builtin_slicer import slice_builtin
from groundstation.slicing.chunk_slicing import slice_chunk
from groundstation.slicing.cura_backend import cura_settings, find_definitions, slice_cura
from groundstation.slicing.gcode_interpreter import interpret_gcode
from groundstation.slicing.prusa_backend import slice_prusa


def _require_cura() -> None:
    missing = []
    if shutil.which("CuraEngine") is None:
        missing.append("CuraEngine (Debian package 'cura-engine')")
    try:
        find_definitions()
    except SlicingError:
        missing.append("fdmprinter.def.json (Debian package 'cura', see "
                       "scripts/install-system-deps.sh)")
    if missing:
        message = "missing " + " and ".join(missing)
        if os.environ.get("CI"):
            pytest.fail(message + " in CI: scripts/install-system-deps.sh must install it")
        pytest.skip(message)


@pytest.fixture(scope="module")
def mission():
    _require_cura()
    return with_slicer(paper_mission(), bead_width=0.025)


@pytest.fixture(scope="module")
def chunk():
    return box((0.5, 0.2, 0.2), (1.5, 0.5, 0.3))


def _cura_reported_volume_mm3(mesh, s, tmp_path) -> float:
    """Run CuraEngine by hand to read the volume it reports on stderr."""
    from groundstation.slicing.external_tools import write_mesh_mm

    definitions = find_definitions()
    flags = [x for k, v in cura_settings(s, mesh).items() for x in ("-s", f"{k}={v}")]
    stl = write_mesh_mm(mesh, tmp_path)
    cmd = ["CuraEngine", "slice", "-v", "-j", str(definitions / "fdmprinter.def.json"), *flags,
           "-e0", "-j", str(definitions / "fdmextruder.def.json"), *flags,
           "-l", str(stl), "-o", str(tmp_path / "out.gcode")]
    done = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=120)
    match = re.search(r"Filament \(mm\^3\):\s*([0-9.]+)", done.stderr + done.stdout)
    assert match, "CuraEngine did not report its filament volume"
    return float(match.group(1))


def test_interpreter_agrees_with_curaengine_on_extrusion(mission, chunk, tmp_path):
    s = with_slicer(mission, perimeters=2, infill_density=0.4).slicer
    gcode = slice_cura(chunk, s)
    tp = interpret_gcode(gcode, filament_diameter_mm=s.filament_diameter * 1e3)
    assert ";LAYER:" in gcode and "G92 E0" in gcode          # Cura resets E as it goes
    reported = _cura_reported_volume_mm3(chunk, s, tmp_path)
    assert tp.extruded_volume * 1e9 == pytest.approx(reported, rel=0.01)
    # Volume per metre is exactly bead width x layer height, so the lengths agree too.
    assert tp.extruded_length * s.bead_width * s.layer_height * 1e9 == pytest.approx(
        reported, rel=0.01)
    assert tp.layer_indices() == list(range(10, 15))          # the world layer grid


def test_builtin_matches_curaengine_with_matching_settings(mission, chunk):
    for changes in ({"perimeters": 1}, {"perimeters": 2}):
        s = with_slicer(mission, **changes).slicer
        cura = interpret_gcode(slice_cura(chunk, s))
        ours = interpret_gcode(slice_builtin(chunk, s))
        assert ours.extruded_length == pytest.approx(cura.extruded_length, rel=0.02)
        assert ours.layer_indices() == cura.layer_indices()


def test_cura_backend_gives_a_timed_path(mission, chunk):
    m = with_slicer(mission, backend="cura")
    result = slice_chunk(chunk, m)
    assert result.backend == "cura"
    assert result.path.layers() == list(range(10, 15))
    assert result.material_ratio == pytest.approx(
        slice_chunk(chunk, with_slicer(m, backend="builtin")).material_ratio, rel=0.02)


def test_missing_slicers_name_their_package(mission, chunk):
    s = with_slicer(mission, cura_engine="/nonexistent/CuraEngine").slicer
    with pytest.raises(SlicingError, match="'cura-engine'"):
        slice_cura(chunk, s)
    with pytest.raises(SlicingError, match="Debian's package 'cura'"):
        _definitions_missing()
    s = with_slicer(mission, prusa_slicer="/nonexistent/prusa-slicer").slicer
    with pytest.raises(SlicingError, match="'prusa-slicer'"):
        slice_prusa(chunk, s)


def _definitions_missing() -> None:
    from groundstation.slicing import cura_backend

    saved = cura_backend._CANDIDATES
    saved_env = os.environ.pop(cura_backend.DEFINITIONS_ENV, None)
    cura_backend._CANDIDATES = ()
    try:
        cura_backend.find_definitions("/nonexistent")
    finally:
        cura_backend._CANDIDATES = saved
        if saved_env is not None:
            os.environ[cura_backend.DEFINITIONS_ENV] = saved_env


@pytest.mark.skipif(shutil.which("prusa-slicer") is None,
                    reason="PrusaSlicer (Debian 'prusa-slicer', optional) is not installed")
def test_prusa_backend_keeps_the_world_grid(mission, chunk):
    s = mission.slicer
    tp = interpret_gcode(slice_prusa(chunk, s))
    ours = interpret_gcode(slice_builtin(chunk, s))
    assert tp.extruded_length == pytest.approx(ours.extruded_length, rel=0.05)
    z = sorted({round(float(v), 6) for v in tp.end[tp.extrude, 2]})
    assert z[0] == pytest.approx(11 * s.layer_height)
