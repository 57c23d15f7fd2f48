"""Bad input: every program LinuxCNC rejects, and the ways real files go wrong (issue 7).

Each must end in a GCodeError naming the file and the line, worded like LinuxCNC where it has
words for it.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from orthoglide_cam.errors import GCodeError
from orthoglide_cam.gcode import interpret

BAD = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus" / "linuxcnc-bad"

# line of the rejection; rs274 prints the offending line's text, these are its numbers. Where we
# reject earlier on purpose the reason is given.
EXPECTED_LINE = {
    "a-in-canned-cycle.ngc": 3, "a-in-canned-cycle2.ngc": 2,
    "bad-arc.big.imperial.center-format.ngc": 6, "bad-arc.big.metric.center-format.ngc": 6,
    "bad-arc.medium.imperial.center-format.ngc": 6,
    "bad-arc.medium.metric.center-format.ngc": 6,
    "bad-arc.small.imperial.center-format.ngc": 6, "bad-arc.small.metric.center-format.ngc": 6,
    "exists-1.ngc": 2, "exists-2.ngc": 2, "exists-3.ngc": 3, "exists-4.ngc": 2,
    "exists-5.ngc": 2, "exists-6.ngc": 2, "exists-7.ngc": 2,
    # rs274 itself only fails at the end of this file; line 1 gives the intended error
    "g64-m19-r-ambiguous.ngc": 2,
    "g64-r-on-g61.ngc": 2, "nested.ngc": 6, "no-feed-rate.ngc": 2, "no-ijr.ngc": 2,
    "probe-no-axes.ngc": 2,
    # cutter compensation: the arc after G40, the inside corner that gouges (as rs274)
    "ccomp-arcexit.ngc": 7, "ccomp-gouging.ngc": 7,
}
OUR_WORDING: dict[str, str] = {}


def _bad_files():
    return sorted(p.name for p in BAD.glob("*.ngc")) if BAD.is_dir() else []


@pytest.mark.skipif(not BAD.is_dir(), reason="shared corpus absent")
@pytest.mark.parametrize("name", _bad_files())
def test_linuxcnc_bad_program_rejected_with_line(name):
    path = BAD / name
    first = path.read_text().splitlines()[0].strip().lstrip(";").strip().strip("()")
    with pytest.raises(GCodeError) as ei:
        interpret(path)
    e = ei.value
    assert e.file == str(path)
    assert e.line == EXPECTED_LINE[name]
    if name in OUR_WORDING:
        assert e.message.startswith(OUR_WORDING[name])
    else:
        assert e.message == first
    assert str(e).startswith(f"{path}:{e.line}: error: ")


def test_every_bad_file_has_an_expected_line():
    assert set(_bad_files()) <= set(EXPECTED_LINE)


def _write(tmp_path, text, name="p.ngc", mode="w"):
    p = tmp_path / name
    if mode == "wb":
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


def _reject(path, **kw) -> GCodeError:
    with pytest.raises(GCodeError) as ei:
        interpret(path, **kw)
    assert ei.value.file == str(path)
    return ei.value


@pytest.mark.parametrize("text,line,words", [
    ("G21\nG12 X1\nM2\n", 2, "Unknown g code used: G12"),
    ("G21\nM123\nM2\n", 2, "Unknown m code used: M123"),
    ("G21\nG1 X1.2.3 F100\nM2\n", 2, "Bad character '.' used"),
    ("G21\nG1 X F100\nM2\n", 2, "Unknown word starting with f"),
    ("G21\nG1 X--1 F100\nM2\n", 2, "bad number format"),
    ("G21\nG0 X[10**300]\nM2\n", 2, "out of range"),
    ("G21\nG0 X[10**400]\nM2\n", 2, "out of range"),
    ("G21\nG0 X[SQRT[-1]]\nM2\n", 2, "Negative argument to sqrt"),
    ("G21\nG0 X[1/0]\nM2\n", 2, "Attempt to divide by zero"),
    ("G21\nG0 X[LN[0]]\nM2\n", 2, "Zero or negative argument to ln"),
    ("G21\nG0 X[EXP[1000]]\nM2\n", 2, "Argument to exp too large"),
    ("G21\nG0 X[ASIN[2]]\nM2\n", 2, "Argument to asin out of range"),
    ("G21\nF100\nG2 X10 Y0 I4 J0\nM2\n", 3, "Radius to end of arc differs from radius to start"),
    ("G21\nF100\nG2 X0 Y0 I0 J0\nM2\n", 3, "Zero-radius arc"),
    ("G21\nF100\nG2 X0 Y0 R5\nM2\n", 3, "Current point same as end point of arc"),
    ("G21\nF100\nG2 X10 Y0 R2\nM2\n", 3, "Arc radius too small to reach end point"),
    ("G21\nG1 X1\nM2\n", 2, "Cannot do g1 with zero feed rate"),
    ("G21\nF0\nG1 X1\nM2\n", 3, "Cannot do g1 with zero feed rate"),
    ("G21\nG3 X1 Y1 I1\nM2\n", 2, "Cannot make arc with zero feed rate"),
    ("G21 G93\nG1 X1\nM2\n", 2, "F word missing with inverse time g1 move"),
    ("G21\nG0 X#<depth>\nM2\n", 2, "Named parameter #<depth> not defined"),
    ("G21\n#<_nothing> = [#<_nope> + 1]\nM2\n", 2, "Named parameter #<_nope> not defined"),
    ("G21\nG0 X#9999\nM2\n", 2, "Parameter number out of range"),
    ("G21\nG0 X1 X2\nM2\n", 2, "Multiple X words on one line"),
    ("G21\nG0 G1 X1\nM2\n", 2, "Two G codes used from same modal group"),
    ("G21\nM3 M4\nM2\n", 2, "Two M codes used from same modal group"),
    # cutter radius compensation: LinuxCNC's errors, wording and line checked against rs274
    ("G21\nG41 D1 G1 X1 F10\nM2\n", 2, "G41 D1: the diameter of tool 1 is unknown"),
    ("G21 G19\nG41.1 D2\nM2\n", 2, "Cutter radius compensation allowed only in XY, XZ planes"),
    ("G21\nG41.1 D2\nG41.1 D2\nM2\n", 3, "Cannot turn cutter radius comp on when on"),
    ("G21\nG41.1 D2\nG18\nM2\n", 3, "Cannot change planes with cutter radius compensation on"),
    ("G21\nT1 G41.1 D2\nM6\nM2\n", 3, "Cannot change tools with cutter radius compensation on"),
    ("G21 F100\nG41.1 D4\nG1 X1\nM2\n", 3,
     "Length of cutter compensation entry move is not greater than the tool radius"),
    ("G21 F100\nG41.1 D4\nG1 X10\nG3 X10 Y2 J1\nM2\n", 4,
     "Tool radius not less than arc radius with comp"),
    ("G21 F100\nG42.1 D4\nG1 X10\nG2 X10 Y-2 R1\nM2\n", 4,
     "Tool radius not less than arc radius with comp"),
    ("G21 F100\nG41.1 D2\nG1 X10\nG64 P0.1\nM2\n", 4,
     "Cannot change control mode with cutter radius compensation on"),
    ("G21 F100\nG41.1 D2\nG1 X10\nG81 X1 Y1 Z-1 R1\nM2\n", 4,
     "Cannot use canned cycles with cutter compensation on"),
    ("G21 F100\nG41.1 D2\nG1 X10\nG28\nM2\n", 4, "Cannot use g28 or g30 with cutter radius comp"),
    ("G21 F100\nG41.1 D2\nG1 X10\nG92 X0\nM2\n", 4,
     "Cannot change axis offsets with cutter radius comp"),
    ("G21 F100\nG41.1 D2\nG1 X10\nG55\nM2\n", 4,
     "Cannot change coordinate systems with cutter radius compensation on"),
    ("G21 F100\nG41.1 D2\nG1 X10\nG43 H0\nM2\n", 4,
     "Cannot change tool offset with cutter radius compensation on"),
    ("G21 F100\nG41.1 D2 L3\nM2\n", 2, "G41.1 with L word, but plane is not G18"),
    ("G21 F100\nG41 D1.5\nM2\n", 2, "G41 requires D word to be a whole number"),
    ("G21 F100\nG41.1 D2\nG1 X10\nG53 G1 X20\nM2\n", 4, "Cannot use g53 with cutter radius comp"),
    ("G21 F100\nG41.1 D2\nG1 X10\nG10 L2 P1 X1\nM2\n", 4,
     "Cannot change the active coordinate system with cutter radius compensation on"),
    ("G21 F100\nG41.1 D2\nG1 X10\nG10 L20 P0 X1\nM2\n", 4,
     "Cannot change the active coordinate system with cutter radius compensation on"),
    # splines: LinuxCNC 2.9's errors, checked against rs274
    ("G21 F100\nG41.1 D2\nG1 X10\nG5.1 X20 I1 J1\nM2\n", 4,
     "Cannot convert spline with cutter radius compensation"),
    ("G21 F100\nG5.3\nM2\n", 2, "Cannot use G5.3 without G5.2 first"),
    ("G21 F100\nG5.2 X1 Y1 P1\nG5.3\nM2\n", 3,
     "You must specify a number of control points at least equal to the order L = 3"),
    ("G21 F100\nG5 X1 Y1 I1 J1\nM2\n", 2, "Must specify both P and Q with G5"),
    ("G21 F100\nG5.1 X1 Y1 I1\nM2\n", 2, "Must specify both I and J with G5.1"),
    ("G21 F100\nG5 X1 Y1 I1 P1 Q1\nM2\n", 2, "Must specify both I and J, or neither"),
    ("G21 F100\nG5.2 X1 Y1 P1\nX2 Y0\nG5.3\nM2\n", 3,
     "Must specify positive weight P for every Control Point"),
    ("G21 F100\nG5.2 X1 P1\nG5.3\nM2\n", 2,
     "You must specify both X and Y coordinates for Control Points"),
    ("G21 F100\nG18 G5.1 X1 Z1 I1 J0\nM2\n", 2, "Splines must be in the XY plane"),
    ("G21 F100\nG5.1 X1 Y1 I1 J0\nX2 Y2\nM2\n", 3,
     "Cannot use axis values without a g code that uses them"),
    ("G21\nG76 P1 Z-1\nM2\n", 2, "lathe threading cycle G76 is not supported"),
    ("G21\nG0 A10\nM2\n", 2, "A axis word"),
    ("G21\nG0 X1 (unclosed\nM2\n", 2, "Unclosed comment found"),
    ("G21\nG81 X1 Y1 Z-1 F10\nM2\n", 2, "R clearance plane unspecified in canned cycle"),
    ("G21\nG83 X1 Y1 Z-1 R1 F10\nM2\n", 2, "Q word missing with G83"),
    ("G21\nG81 X1 Y1 Z2 R1 F10\nM2\n", 2, "R value less than Z value in canned cycle"),
    ("G21\nX1\nM2\n", 2, "Cannot use axis values without a g code that uses them"),
    ("G21\nG0 X1 I3\nM2\n", 2, "I word with no g code that uses it"),
    ("G21\n(abort, operator said no)\nM2\n", 2, "operator said no"),
    ("G21\no<x> sub\nG0 X1\n", 2, "File ended inside the definition of o<x> sub"),
    ("G21\no100 if [1]\nG0 X1\n", 2, None),   # missing endif is harmless: runs to the end
])
def test_bad_program_text(tmp_path, text, line, words):
    p = _write(tmp_path, text)
    if words is None:
        prog = interpret(p)
        assert len(prog.moves) == 1
        return
    e = _reject(p)
    assert e.line == line, e
    assert words in e.message, e


def test_g43_of_a_tool_missing_from_the_controllers_table(tmp_path):
    """With the controller's tool table (a .tbl) a G43 of a tool it lacks is LinuxCNC's error;
    without one nobody stated the offsets: 0 mm, with the TOOL_OFFSET_ASSUMED warning, also for
    a tool number computed at run time (offsets.ngc: M61 Q#<n> G43)."""
    from orthoglide_cam.sim.tooltable import parse_tbl
    p = _write(tmp_path, "G21\nG43 H7\nG0 Z1\nM2\n")
    e = _reject(p, tool_table=parse_tbl("T1 P1 Z2 D3\n"))
    assert (e.line, e.message) == (2, "Tool 7 not in the tool table (G43 H7)")
    p = _write(tmp_path, "G21\n#<n> = 3\nM61 Q#<n> G43\nG0 Z1\nG43.2 H5\nM2\n")
    prog = interpret(p)
    assert [(w.line, w.code) for w in prog.warnings] == [(3, "TOOL_OFFSET_ASSUMED")]
    assert "taken as 0 mm" in prog.warnings[0].text
    assert prog.moves["tool_offset"].tolist() == [[0.0, 0.0, 0.0]]


def test_column_points_into_the_source_line(tmp_path):
    e = _reject(_write(tmp_path, "G21\nG1 (feed) X 1.2.3 F100\nM2\n"))
    assert (e.line, e.column) == (2, 16)     # the second '.' of "1.2.3"


def test_missing_file_and_directory(tmp_path):
    e = _reject(tmp_path / "nothere.ngc")
    assert "Unable to open file" in e.message
    e = _reject(tmp_path)
    assert "directory" in e.message


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file(tmp_path):
    p = _write(tmp_path, "G0 X1\nM2\n")
    p.chmod(0)
    try:
        e = _reject(p)
        assert "Unable to open file" in e.message
    finally:
        p.chmod(0o600)


def test_binary_file(tmp_path):
    p = _write(tmp_path, b"G21\nG0 X1\n\x7fELF\x02\x01\x00\x00junk\n", mode="wb")
    e = _reject(p)
    assert e.line == 3 and "Binary data" in e.message


def test_wrong_encoding(tmp_path):
    p = _write(tmp_path, "G21\n(Fr\xe4ser 6mm)\nG0 X1\nM2\n".encode("latin-1"), mode="wb")
    e = _reject(p)
    assert e.line == 2 and "UTF-8" in e.message and e.column == 4
    p = _write(tmp_path, "G21\nG0 X1\nM2\n".encode("utf-16"), name="u16.ngc", mode="wb")
    e = _reject(p)
    assert e.line == 1 and "UTF-16" in e.message


def test_utf8_with_bom_and_crlf_is_fine(tmp_path):
    p = _write(tmp_path, "\ufeffG21\r\n(Fräser)\r\nG0 X1\r\nM2\r\n".encode("utf-8"), mode="wb")
    prog = interpret(p)
    assert prog.moves["end"][0][0] == 1.0


def test_empty_program(tmp_path):
    for text in ("", "\n\n   \n"):
        e = _reject(_write(tmp_path, text))
        assert e.line == 1 and "Empty program" in e.message


def test_runaway_loop(tmp_path):
    p = _write(tmp_path, "G21\n#1=0\no7 while [1]\n#1=[#1+1]\no7 endwhile\nM2\n")
    e = _reject(p, max_loop_iterations=500)
    assert e.line == 5 and "more than 500" in e.message
    p = _write(tmp_path, "G21\no8 do\nG0 X1\no8 while [1]\nM2\n", name="do.ngc")
    e = _reject(p, max_loop_iterations=50)
    assert e.line == 4


def test_missing_subroutine_file(tmp_path):
    p = _write(tmp_path, "G21\nG0 X0\no<drill_pattern> call [3]\nM2\n")
    e = _reject(p, search_path=[tmp_path / "lib"])
    assert e.line == 3 and "o<drill_pattern>" in e.message


def test_error_in_subroutine_file_names_that_file(tmp_path):
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "bad.ngc").write_text("o<bad> sub\nG0 X[1/0]\no<bad> endsub\n")
    p = _write(tmp_path, "G21\no<bad> call\nM2\n")
    with pytest.raises(GCodeError) as ei:
        interpret(p, search_path=[lib])
    assert ei.value.file == str(lib / "bad.ngc") and ei.value.line == 2


def test_tool_not_in_table(tmp_path):
    from types import SimpleNamespace
    p = _write(tmp_path, "G21\nT7 M6\nM2\n")
    e = _reject(p, tool_table={1: SimpleNamespace(z_offset_mm=0.0, diameter_mm=3.0)})
    assert e.line == 2 and e.message == "Requested tool 7 not found in the tool table"
    assert interpret(p).motions["tool"][0] == 7     # no table given: any tool number


def test_unknown_code_downgraded_to_warning(tmp_path):
    p = _write(tmp_path, "G21\nG0 X1\nM123\nG12\nG0 X2\nM2\n")
    _reject(p)
    prog = interpret(p, warn_codes=("M123", "g12"))
    assert len(prog.moves) == 2
    texts = [(w.line, w.text) for w in prog.warnings]
    assert any(line == 3 and "M123" in t for line, t in texts)
    assert any(line == 4 and "G12" in t for line, t in texts)
    with pytest.raises(ValueError):
        interpret(p, warn_codes=("X1",))
