"""The G-code interpreter on the tricky cases every slicer produces, and on malformed input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.errors import GcodeError
from groundstation.slicing.gcode_interpreter import interpret_gcode
from groundstation.slicing.gcode_lexer import checksum, lex_line
from groundstation.slicing.gcode_summary import summarise_toolpath

MM = 1e-3


def run(text: str, **kw):
    return interpret_gcode(text, filament_diameter_mm=kw.pop("d", 1.75), **kw)


def test_words_without_spaces_lower_case_comments_and_line_numbers():
    line = lex_line("n10 g1x90y30.5E2 (move) f600 ; tail", 3)
    assert line.words == (("G", 1.0), ("X", 90.0), ("Y", 30.5), ("E", 2.0), ("F", 600.0))
    assert line.comment == "tail move"
    tp = run("G21\nG90\nM83\nG0 X0 Y0 Z0.2\ng1x10y0e1\nN5 G1 X10 Y10 E1*" +
             str(checksum("N5 G1 X10 Y10 E1")) + "\n")
    assert len(tp) == 3
    assert tp.extrude.tolist() == [False, True, True]
    assert tp.extruded_length == pytest.approx(0.020)


def test_no_exponent_notation_e_is_a_word():
    line = lex_line("G1 X1E3", 1)
    assert line.words == (("G", 1.0), ("X", 1.0), ("E", 3.0))


def test_bad_checksum_names_the_line():
    with pytest.raises(GcodeError, match=r"f.gcode:2: checksum mismatch"):
        interpret_gcode("G1 X1\nN2 G1 X2*99\n", source="f.gcode")


def test_modal_motion_relative_positions_and_e_modes():
    text = "\n".join([
        "G21", "G90", "M82", "G92 E0",
        "G0 X0 Y0 Z1",
        "G1 X10 E1",          # absolute E: +1
        "X20 E2",             # modal G1: +1
        "G91", "G1 X5 Y0 E0.5",   # relative axes and E (G91 switches E too)
        "M82", "G1 X5 E3",        # relative axes, absolute E: 3 - 2.5 = +0.5
        "G90", "M83", "G1 X40 E1",
    ])
    tp = run(text)
    np.testing.assert_allclose(tp.end[:, 0] / MM, [0, 10, 20, 25, 30, 40])
    np.testing.assert_allclose(tp.e_mm[tp.extrude], [1, 1, 0.5, 0.5, 1])


def test_g92_on_xyz_shifts_coordinates_and_retractions_do_not_count():
    text = "\n".join([
        "G90", "M83", "G0 X10 Y10 Z0.3",
        "G92 X0 Y0",          # here is now called 0,0
        "G1 X5 Y0 E1",        # physically x = 15
        "G1 E-2",             # retraction (E-only)
        "G0 X5 Y5",           # travel
        "G1 E2",              # unretract
        "G1 X0 Y5 E1",
        "G1 X0 Y0 E-0.5",     # moving while E goes down: a retracting travel
    ])
    tp = run(text)
    assert tp.end[1, 0] == pytest.approx(15 * MM)
    assert tp.extrude.tolist() == [False, True, False, True, False]
    assert tp.extruded_e_mm == pytest.approx(2.0)
    assert tp.retractions == 2


def test_inches_are_converted():
    tp = run("G20\nG90\nM83\nG0 X0 Y0 Z0\nG1 X1 E0.1\n")
    assert tp.extruded_length == pytest.approx(0.0254)
    assert tp.e_mm[tp.extrude][0] == pytest.approx(2.54)


def test_arcs_ij_and_r_are_linearised_within_the_chord_tolerance():
    # A half circle of radius 10 mm, clockwise from (0,0) to (20,0) through (10, 10).
    tol = 0.01 * MM
    tp = run("G90\nM83\nG0 X0 Y0 Z1\nG2 X20 Y0 I10 J0 E5\n", chord_tolerance=tol)
    arc = tp.extrude
    pts = np.vstack([tp.start[arc], tp.end[arc][-1:]]) / MM
    r = np.linalg.norm(pts[:, :2] - [10, 0], axis=1)
    np.testing.assert_allclose(r, 10, atol=1e-9)
    assert (pts[:, 1] >= -1e-9).all()                       # clockwise: over the top
    mids = (tp.start[arc] + tp.end[arc]) / 2 / MM
    sag = 10 - np.linalg.norm(mids[:, :2] - [10, 0], axis=1)
    assert sag.max() <= tol / MM + 1e-9
    assert tp.extruded_length == pytest.approx(math.pi * 10 * MM, rel=1e-3)
    assert tp.e_mm[arc].sum() == pytest.approx(5)
    # The same half circle with R (minor arc == half circle here) and CCW under the axis.
    tp_r = run("G90\nM83\nG0 X0 Y0 Z1\nG3 X20 Y0 R10 E5\n", chord_tolerance=tol)
    pts_r = tp_r.end[tp_r.extrude] / MM
    assert (pts_r[:, 1] <= 1e-9).all()
    assert tp_r.extruded_length == pytest.approx(math.pi * 10 * MM, rel=1e-3)


def test_full_circle_and_helix():
    tp = run("G90\nM83\nG0 X10 Y0 Z0\nG3 X10 Y0 Z2 I-10 J0 E1\n", chord_tolerance=0.001 * MM)
    assert tp.end[-1] / MM == pytest.approx([10, 0, 2])
    planar = 2 * math.pi * 10
    assert tp.extruded_length / MM == pytest.approx(math.hypot(planar, 2), rel=1e-3)


def test_layers_and_types_from_comments():
    text = ";LAYER:3\n;TYPE:WALL-OUTER\nG90\nM83\nG0 X0 Y0 Z0.08\nG1 X1 E1\n;TYPE:FILL\n" \
           "G1 X2 E1\n;LAYER:4\nG0 Z0.1\nG1 X3 E1\n"
    tp = run(text)
    assert tp.layer[tp.extrude].tolist() == [3, 3, 4]
    assert [tp.features[i] for i in tp.feature[tp.extrude]] == ["WALL-OUTER", "FILL", "FILL"]
    assert tp.layer_source == "LAYER comments"


def test_layers_from_z_when_there_are_no_comments():
    tp = run("G90\nM83\nG0 X0 Y0 Z0.2\nG1 X1 E1\nG0 Z0.4\nG1 X0 E1\nG1 Y1 E1\n")
    assert tp.layer[tp.extrude].tolist() == [0, 1, 1]
    assert tp.layer_source == "Z of extrusion"


def test_volumetric_e_and_filament_diameter_comment():
    tp = interpret_gcode("; filament_diameter = 2.85\nG90\nM83\nG0 X0 Y0 Z1\nG1 X10 E1\n")
    assert tp.filament_diameter_mm == 2.85
    assert tp.extruded_volume == pytest.approx(math.pi * 1.425 ** 2 * 1e-9)
    vol = run("G90\nM83\nM200 D1.75\nG0 X0 Y0 Z1\nG1 X10 E7\n")
    assert vol.extruded_volume == pytest.approx(7e-9)


@pytest.mark.parametrize("text, message", [
    ("G1 X10\nG1 X@5\n", r"t.gcode:2: cannot read 'X@5'"),
    ("G1 X1 X2\n", r"t.gcode:1: word X given twice"),
    ("G1 X1\n\nG2 X5 Y0\n", r"t.gcode:3: arc needs I/J/K centre offsets or R"),
    ("G1 X0 Y0\nG2 X10 Y0 I3 J0\n", r"t.gcode:2: arc end is not on its circle"),
    ("G1 X0 Y0\nG2 X10 Y0 R2\n", r"t.gcode:2: R arc radius"),
    ("G1 X0 (open comment\n", r"t.gcode:1: unbalanced parenthesis"),
    ("X5 Y5\n", r"t.gcode:1: coordinates without a motion command"),
])
def test_malformed_gcode_names_file_and_line(text, message):
    with pytest.raises(GcodeError, match=message):
        interpret_gcode(text, source="t.gcode", filament_diameter_mm=1.75)


def test_unknown_codes_warn_and_summary(tmp_path, capsys):
    text = ";LAYER:0\nG90\nM83\nG28\nG0 X0 Y0 Z0.2\nG1 X100 Y0 E5\nG1 X100 Y50 E2.5\nG0 X0\n"
    tp = run(text)
    summary = summarise_toolpath(tp)
    assert any("G28" in w for w in summary.warnings)
    assert summary.layers == 1
    assert summary.extruded_length_m == pytest.approx(0.15)
    assert summary.travel_length_m == pytest.approx(0.2 * MM + 0.1)
    assert summary.extrusion_bounds_max == pytest.approx([0.1, 0.05, 0.0002])
    path = tmp_path / "part.gcode"
    path.write_text(text)
    assert main(["gcode", str(path), "--json", "--filament-diameter", "1.75"]) == 0
    assert '"extruded_length_m": 0.15' in capsys.readouterr().out
    path.write_text("G1 X1\nG1 Y=2\n")
    assert main(["gcode", str(path)]) == 6
    assert f"{path}:2" in capsys.readouterr().err
