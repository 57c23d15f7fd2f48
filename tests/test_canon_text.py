"""rs274 canonical text: reading LinuxCNC's output and printing ours in the same shape and frame."""
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.gcode.canon_text import format_canon
from orthoglide_cam.gcode import interpret
from orthoglide_cam.sim.tooltable import parse_tbl, read_tbl

from canon_reader import read_canon, read_canon_run
from conftest import (LINUXCNC_BUGS, MOTION_CALLS, OUT_OF_SCOPE, ROTARY_AXES, assert_same_motions,
                      canon_cli)
from rs274_reference import run_locked

CORPUS = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus"
PROGRAMS = CORPUS / "programs"
INTERP = CORPUS / "linuxcnc-interp"
RS274 = shutil.which("rs274")

# rs274's real shape: inverse time is a comment plus a rate for the move's length
SAMPLE = """\
    1 N..... USE_LENGTH_UNITS(CANON_UNITS_INCHES)
    2 N..... SELECT_PLANE(CANON_PLANE_XZ)
    3 N..... STRAIGHT_TRAVERSE(1.0000, 2.0000, 3.0000, 0.0000, 0.0000, 0.0000)
    4 N..... SET_FEED_RATE(10.0000)
    5 N..... ARC_FEED(3.0000, 2.0000, 3.0000, 1.5000, -2, 4.0000, 0.0000, 0.0000, 0.0000)
    6 N..... COMMENT("interpreter: feed mode set to inverse time")
    7 N..... SET_FEED_MODE(0, 0)
    8 N..... SET_FEED_RATE(30.0000)
    9 N..... STRAIGHT_FEED(0.0000, 4.0000, 0.0000, 0.0000, 0.0000, 0.0000)
   10 N..... DWELL(1.5000)
   11 N..... MESSAGE("hello")
   12 N..... PROGRAM_END()
"""

OFFSETS = """\
    1 N..... USE_LENGTH_UNITS(CANON_UNITS_MM)
    2 N..... SET_G5X_OFFSET(2, 10.0000, 20.0000, 5.0000, 0.0000, 0.0000, 0.0000)
    3 N..... SET_XY_ROTATION(90.0000)
    4 N..... SET_G92_OFFSET(1.0000, 0.0000, 3.0000, 0.0000, 0.0000, 0.0000)
    5 N..... USE_TOOL_LENGTH_OFFSET(0.0000 0.0000 2.0000, 0.0000 0.0000 0.0000, 0.0000 0.0000 0.0000)
    6 N..... STRAIGHT_TRAVERSE(1.0000, 2.0000, 3.0000, 0.0000, 0.0000, 0.0000)
    7 N..... PROGRAM_END()
"""


def moves(p):
    return p.motions[np.isin(p.motions["kind"], canon.MOTION_KINDS)]


def test_read_units_planes_arcs_and_inverse_time():
    run = read_canon_run(SAMPLE)
    m = run.program.motions
    assert run.ended and [x.text for x in run.program.messages] == ["hello"]
    assert list(m["kind"]) == [canon.RAPID, canon.ARC, canon.FEED, canon.DWELL, canon.END]
    assert np.allclose(m[0]["end"], [25.4, 50.8, 76.2])
    arc = m[1]
    # G18: first axis z, second x, axis y
    assert arc["plane"] == 18 and arc["turns"] == -2
    assert np.allclose(arc["end"], [2 * 25.4, 4 * 25.4, 3 * 25.4])
    assert np.allclose(arc["center"], [1.5 * 25.4, 50.8, 3 * 25.4])
    assert np.isclose(arc["feed_mm_s"], 10 * 25.4 / 60)
    # from (2, 4, 3) in to (0, 4, 0): sqrt(13) in at 30 in/min
    assert np.isclose(m[2]["duration_s"], 2 * np.sqrt(13)) and np.isnan(m[2]["feed_mm_s"])
    assert np.isclose(m[3]["duration_s"], 1.5)
    assert np.all(run.unit_mm == 25.4)


def test_read_applies_offsets_like_linuxcnc():
    """absolute = R(rot) (program + G92) + G5x + tool offset, and the frame fields are kept."""
    m = read_canon(OFFSETS).motions[0]
    # (1+1, 2, 3+3) rotated 90 deg: (-2, 2, 6); + (10, 20, 5) + (0, 0, 2)
    assert np.allclose(m["end"], [8, 22, 13])
    assert np.allclose(m["work_offset"], [10, 21, 8]) and m["xy_rotation_deg"] == 90
    assert np.allclose(m["tool_offset"], [0, 0, 2])
    assert "SET_G5X_OFFSET" in "\n".join(format_canon(read_canon(OFFSETS)))
    # printed back in rs274's frame
    text = "\n".join(format_canon(read_canon(OFFSETS)))
    assert "STRAIGHT_TRAVERSE(1.000000, 2.000000, 3.000000," in text


def test_format_round_trips():
    p = read_canon(SAMPLE)
    q = read_canon("\n".join(format_canon(p)))
    assert list(p.motions["kind"]) == list(q.motions["kind"])
    for f in ("end", "center"):
        np.testing.assert_allclose(moves(p)[f], moves(q)[f], atol=2e-6)
    assert list(moves(p)["turns"]) == list(moves(q)["turns"])
    for f in ("feed_mm_s", "duration_s"):
        np.testing.assert_allclose(moves(p)[f], moves(q)[f], rtol=1e-6, equal_nan=True)


def test_only_motions_are_bare_lines(tmp_path):
    src = tmp_path / "p.ngc"
    src.write_text("G20 G10 L2 P1 X1 Z-0.1\nG54 G92 X0.5\nG0 X1 Y1\nS100 M3\nG93 G1 X2 F4\nG94 G18\n"
                   "G2 X2.5 Z0.1 I0.25 K0.25 F10\nG4 P1\nM0\nT2 M6\nG61\nG1 Y2\nM2\n")
    p = interpret(src)
    text = "\n".join(format_canon(p))
    lines = text.splitlines()
    assert lines[0] == "USE_LENGTH_UNITS(CANON_UNITS_MM)"
    for ln in lines[1:]:
        assert ln.startswith("#") or ln.split("(")[0] in MOTION_CALLS, ln
    # what the planner needs survives the round trip, positions absolute
    q = read_canon(text)
    assert list(q.motions["kind"]) == list(p.motions["kind"])
    np.testing.assert_allclose(q.motions["end"], p.motions["end"], atol=2e-6)
    np.testing.assert_allclose(moves(q)["center"], moves(p)["center"], atol=2e-6)
    for f in ("feed_mm_s", "duration_s", "spindle_rpm", "blend_tol_mm"):
        np.testing.assert_allclose(q.motions[f], p.motions[f], rtol=1e-6, equal_nan=True,
                                   err_msg=f)
    for f in ("path_mode", "tool", "plane"):
        np.testing.assert_array_equal(moves(q)[f], moves(p)[f], err_msg=f)


def test_splines_print_as_rs274_and_read_back(tmp_path):
    """A spline prints as rs274's NURBS_FEED(n, ...) (n control points), its chords after it as
    ``#`` lines; reading the text back gives the chords and their marks again."""
    src = tmp_path / "s.ngc"
    src.write_text("G21 G17 G90 F300\nG0 X0 Y0 Z0\nG5 I5 J0 P-5 Q0 X10 Y10\nG5 P-5 Q0 X20 Y0\n"
                   "G5.1 I5 J5 X30 Y0\nG5.2 X35 Y5 P1 L4\nX40 Y0 P1\nX45 Y5 P2\nX50 Y0 P1\nG5.3\n"
                   "G1 X0\nM2\n")
    p = interpret(src)
    text = "\n".join(format_canon(p))
    bare = [ln for ln in text.splitlines()[1:] if not ln.startswith("#")]
    assert bare[1:5] == ["NURBS_FEED(4, ...)", "NURBS_FEED(4, ...)", "NURBS_FEED(3, ...)",
                         "NURBS_FEED(5, ...)"]
    marks = p.motions["spline"][p.motions["kind"] == canon.FEED]
    assert list(marks[marks > 0]) == [4, 4, 3, 5] and (marks < 0).sum() > 20
    q = read_canon(text)
    np.testing.assert_array_equal(q.motions["spline"], p.motions["spline"])
    np.testing.assert_allclose(q.motions["end"], p.motions["end"], atol=2e-6)
    np.testing.assert_allclose(q.motions["feed_mm_s"], p.motions["feed_mm_s"], rtol=1e-6,
                               equal_nan=True)


def test_chunks_join_to_the_same_text(tmp_path):
    src = tmp_path / "p.ngc"
    body = "".join(f"G1 X{i % 7} Y{i % 5} F{100 + i % 3}\nG2 X{i % 7} Y{i % 5} I1\n"
                   for i in range(40))
    src.write_text("G21 G10 L2 P1 X3 R10\n" + body + "G43.1 Z1\nG1 Z-1\nM2\n")
    p = interpret(src)
    assert "\n".join(format_canon(p, chunk_size=7)) == "\n".join(format_canon(p))


@pytest.mark.skipif(not PROGRAMS.exists(), reason="shared corpus absent")
@pytest.mark.parametrize("name", ["tort.ngc", "bear.nc", "hole-circle.ngc"])
def test_corpus_canon_round_trip(name):
    p = read_canon(PROGRAMS / f"{name}.canon")
    q = read_canon("\n".join(format_canon(p)))
    assert len(moves(p)) == len(moves(q)) > 0
    assert np.abs(moves(p)["end"] - moves(q)["end"]).max() < 2e-6
    arcs = moves(p)["kind"] == canon.ARC
    assert np.abs(moves(p)["center"][arcs] - moves(q)["center"][arcs]).max(initial=0) < 2e-6


# -- --canon against rs274 -g, motion by motion ----------------------------------------------------
# (rs274_motions, canon_cli and assert_same_motions are in conftest.py: other modules use them)
OFFSET_PROGRAMS = {
    "g5x_g92_rotation_g43": """G21 G17 G90
G10 L2 P1 X10 Y20 Z5 R30
G10 L2 P2 X-7.5 Y3 Z1
G54 G0 X1 Y2 Z3
G92 X0 Y0 Z0
G1 X5 F100
G52 X1
G1 Y4
G2 X6 Y5 I1 J0
G3 X4 Y7 R2.5
G43.1 Z2
G1 Z1
G55 G0 X3 Y3
G91 G1 X1 Y-1 Z-0.5
G90 G53 G0 Z20
G92.1 G1 X2 F300
M2
""",
    "inch_offsets_planes": """G20 G17 G90
G10 L2 P1 X1 Y-2 Z0.5
G0 X0.1 Y0.2 Z0.3
G92 X1 Y1
G18 G2 X1.5 Z0.8 I0.5 F10
G19 G3 Y1.4 Z0.8 J0.2
G17 G43.1 Z-0.25
G93 G1 X2 Y2 F30
G94 G1 X0 F40
G21 G1 X10 Y10
G92.2 G0 Z1
M2
""",
    "rotation_arcs_cycles": """G21 G90 G17
G10 L2 P1 X50 Y-20 Z0 R-45
G0 X0 Y0 Z5
G1 Z-1 F200
G2 X10 Y0 I5 J0
G3 X0 Y0 R5
G2 X0 Y0 I-3 J0 P2
G81 X5 Y5 Z-2 R1
G0 Z10
G28 X0
M2
""",
}


@pytest.mark.skipif(RS274 is None, reason="rs274 not installed")
@pytest.mark.parametrize("name", sorted(OFFSET_PROGRAMS))
def test_canon_matches_live_rs274_with_offsets(name, tmp_path):
    src = tmp_path / f"{name}.ngc"
    src.write_text(OFFSET_PROGRAMS[name])
    ref = run_locked([RS274, "-g", str(src)], capture_output=True, text=True, timeout=60,
                     stdin=subprocess.DEVNULL, cwd=tmp_path).stdout
    assert "PROGRAM_END" in ref
    ours = canon_cli(src)
    assert_same_motions(ours, ref, feeds=True)
    # and the offsets really were in force (the test is not about a frame with none)
    prog = interpret(src)
    assert np.abs(prog.motions["work_offset"]).max() > 0.5


def _has_offsets(text):
    for call, args in re.findall(r"(SET_G5X_OFFSET|SET_G92_OFFSET|SET_XY_ROTATION|"
                                 r"USE_TOOL_LENGTH_OFFSET)\(([^)]*)\)", text):
        v = [float(x) for x in re.split(r"[,\s]+", args.strip()) if x]
        v = v[1:4] if call == "SET_G5X_OFFSET" else v[:3]
        if any(abs(x) > 0 for x in v):
            return True
    return False


def _interp_offset_cases():
    """linuxcnc-interp cases with a plain program and rs274 arguments, whose expected output
    shows non-zero work offsets, rotation or tool length offsets."""
    if not INTERP.is_dir():
        return []
    out = []
    for row in (INTERP / "cases.tsv").read_text().splitlines():
        name, _, args = row.partition("\t")
        d = INTERP / name
        exp = d / "expected"
        if not exp.exists() or "-i" in args.split():
            continue
        a = args.split()
        tbl = a[a.index("-t") + 1] if "-t" in a else None
        words = [w for w in a if not w.startswith("-") and w != tbl]
        if len(words) != 1 or not (d / words[0]).exists():
            continue
        text = exp.read_text(errors="replace")
        if text.count("program:") > 1 or "PROGRAM_END" not in text:
            continue
        if name in OUT_OF_SCOPE or name in LINUXCNC_BUGS or name in ROTARY_AXES:
            continue
        if _has_offsets(text) and re.search(r"(STRAIGHT_TRAVERSE|STRAIGHT_FEED|ARC_FEED)\(", text):
            out.append((name, words[0], tbl))
    return out


@pytest.mark.skipif(not CORPUS.is_dir(), reason="shared corpus absent")
@pytest.mark.parametrize("name", ["3dtest.ngc", "bear.nc", "hole-circle.ngc", "tort.ngc",
                                  "flowsnake.ngc", "engrave.ngc", "cds.ngc", "systems.ngc"])
def test_canon_matches_corpus_canon_files(name):
    prog = PROGRAMS / name
    if not prog.exists():
        pytest.skip(f"{name} not in the corpus")
    ours = canon_cli(prog, "--tool-table", PROGRAMS / "tools.tbl")
    assert_same_motions(ours, (PROGRAMS / f"{name}.canon").read_text(), feeds=True)


@pytest.mark.skipif(not CORPUS.is_dir(), reason="shared corpus absent")
@pytest.mark.parametrize("name", ["pcb2gcode__example_board_al_linuxcnc__front.ngc",
                                  "pcb2gcode__example_board_al_custom__back.ngc"])
def test_canon_matches_corpus_probing_programs(name):
    """pcb2gcode's autoleveling: G38.2 probes whose #5063 the later Z moves are built from, and
    a G10 L20 taken at rs274's rest point after the first probe (0.254 mm above its target)."""
    more = CORPUS / "programs-more"
    ours = canon_cli(more / name, "--tool-table", more / "tools.tbl", "--search-path", more)
    assert ours.count("STRAIGHT_PROBE(") >= 2
    assert ours.count("# TURN_PROBE_ON()") == ours.count("STRAIGHT_PROBE(")
    assert_same_motions(ours, (more / f"{name}.canon").read_text(), feeds=True)


@pytest.mark.skipif(not INTERP.is_dir(), reason="shared corpus absent")
@pytest.mark.parametrize("name,program,tbl", _interp_offset_cases())
def test_canon_matches_interp_expected_with_offsets(name, program, tbl):
    d = INTERP / name
    ours = canon_cli(d / program, "--search-path", d / "subs", "--search-path", d,
                     *(("--tool-table", d / tbl) if tbl else ()))
    assert_same_motions(ours, (d / "expected").read_text())


def test_offset_cases_found():
    if INTERP.is_dir():
        assert len(_interp_offset_cases()) >= 3


def test_tool_table(tmp_path):
    tools = parse_tbl("T1 P1 D3.175 Z0 ;generic tool 1\nT7 P3 Z-12.5 D6\n\n; comment only\n")
    assert tools[1].diameter_mm == 3.175 and tools[1].comment == "generic tool 1"
    assert tools[7].z_offset_mm == -12.5 and tools[7].pocket == 3
    f = tmp_path / "t.tbl"
    f.write_text("T2 P2 D0.25 Z1\n")
    assert read_tbl(f, mm_per_unit=25.4)[2].diameter_mm == pytest.approx(6.35)
    from orthoglide_cam import OrthoglideError
    with pytest.raises(OrthoglideError, match=":2: error"):
        f.write_text("T1 P1 D3\nT2 garbage\n")
        read_tbl(f)
