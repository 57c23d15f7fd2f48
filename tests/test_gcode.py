"""The RS274/NGC interpreter, feature by feature, with values worked out by hand."""
from __future__ import annotations

import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.errors import GCodeError
from orthoglide_cam.gcode import Interpreter, interpret, iter_chunks
from orthoglide_cam.gcode.fastpath import read_plain_lines
from orthoglide_cam.gcode.interpreter import program_from_chunks
from motions import assert_same_records


def run(tmp_path, text, name="p.ngc", **kw):
    p = tmp_path / name
    p.write_text(text)
    return interpret(p, **kw)


def moves(prog):
    return prog.moves


def test_lexing_case_spaces_comments_line_numbers(tmp_path):
    prog = run(tmp_path, "g21 (metric) ; trailing comment\n"
                         "N10 G 0 1 X 1. 5 y-2 f 6 0 0\n"
                         "n20.5 G0 Z3\n"
                         "/G0 X99\n"
                         "M2\n")
    m = moves(prog)
    assert len(m) == 2
    assert m[0]["kind"] == canon.FEED and np.allclose(m[0]["end"], [1.5, -2, 0])
    assert m[0]["feed_mm_s"] == pytest.approx(10.0)
    assert m[0]["line"] == 2 and m[1]["line"] == 3
    assert np.allclose(m[1]["end"], [1.5, -2, 3])
    assert prog.warnings == []


def test_messages_keep_text_and_substitute_parameters(tmp_path):
    prog = run(tmp_path, "#1=2.5\n#<depth>=-3\n(MSG, Change to the 6 mm cutter)\n"
                         "(DEBUG, depth #<depth> pass #1)\n(print,x=#1)\nM2\n")
    got = [(m.kind, m.line, m.text.strip()) for m in prog.messages]
    assert got == [("MSG", 3, "Change to the 6 mm cutter"),
                   ("DEBUG", 4, "depth -3.000000 pass 2.500000"),
                   ("PRINT", 5, "x=2.500000")]


def test_percent_file_and_missing_end_are_warnings(tmp_path):
    prog = run(tmp_path, "%\nG21\nG0 X1\n%\nG0 X999\n")
    assert len(moves(prog)) == 1
    assert any("'%'" in w.text for w in prog.warnings)
    prog = run(tmp_path, "G21\nG0 X1\n", name="noend.ngc")
    assert len(moves(prog)) == 1
    assert any("no percent sign or program end" in w.text for w in prog.warnings)
    assert prog.motions["kind"][-1] == canon.RAPID   # no END event invented


def test_arcs_centre_radius_turns_and_planes(tmp_path):
    prog = run(tmp_path, "G21 G17 F60\nG0 X10 Y0 Z0\n"
                         "G3 X0 Y10 I-10 J0\n"          # quarter CCW about the origin
                         "G2 X10 Y0 R10\n"              # short CW arc back, centre at origin
                         "G2 X0 Y10 R-10\n"             # long CW arc (270 degrees)
                         "G3 X0 Y10 I0 J-5 P3 Z-2\n"    # helix, three full turns, centre (0,5)
                         "G18 G2 X10 Z-2 I5 K0\n"       # XZ plane
                         "G19 G3 Y0 Z-2 R5\n"           # YZ plane, radius format
                         "M2\n")
    m = moves(prog)
    a = m[m["kind"] == canon.ARC]
    assert np.allclose(a[0]["center"][:2], [0, 0]) and a[0]["turns"] == 1 and a[0]["plane"] == 17
    assert np.allclose(a[1]["center"][:2], [0, 0]) and a[1]["turns"] == -1
    # from (10,0) to (0,10) clockwise about the origin is the 270 degree (long, R < 0) arc
    assert np.allclose(a[2]["center"][:2], [0, 0])
    assert a[3]["turns"] == 3 and np.allclose(a[3]["center"][:2], [0, 5])
    assert np.allclose(a[3]["end"], [0, 10, -2])
    assert a[4]["plane"] == 18 and a[4]["turns"] == -1
    assert np.allclose(a[4]["center"][[0, 2]], [5, -2])
    assert a[5]["plane"] == 19 and a[5]["turns"] == 1
    for arc in a:
        r_start = np.linalg.norm(np.delete(arc["start"] - arc["center"],
                                           canon.PLANE_AXES[int(arc["plane"])][2]))
        r_end = np.linalg.norm(np.delete(arc["end"] - arc["center"],
                                         canon.PLANE_AXES[int(arc["plane"])][2]))
        assert r_start == pytest.approx(r_end, abs=1e-9)
    assert np.all(a["feed_mm_s"] == 1.0)


def test_absolute_arc_centres_g90_1(tmp_path):
    prog = run(tmp_path, "G21 F60 G90.1\nG0 X10 Y10\nG2 X20 Y10 I15 J10\nM2\n")
    arc = moves(prog)[-1]
    assert np.allclose(arc["center"][:2], [15, 10])


def test_radius_tolerance_rule_accepts_small_error(tmp_path):
    # metric threshold 2*0.01*sqrt(2) = 0.0283 mm absolute (radius 10: 0.28% relative)
    prog = run(tmp_path, "G21 F60\nG2 X20.02 Y0 I10 J0\nM2\n")
    assert len(moves(prog)) == 1
    with pytest.raises(GCodeError, match="Radius to end of arc differs"):
        run(tmp_path, "G21 F60\nG2 X20.04 Y0 I10 J0\nM2\n", name="b.ngc")


def test_units_incremental_inverse_time_feed_per_rev(tmp_path):
    prog = run(tmp_path, "G20\nF10\nG1 X1 Y2\nG91 G1 X1\nG21 G1 X10\n"
                         "G93 G1 X1 F2\nG94 G1 Y1 F120\n"
                         "M3 S1000 G95 G1 X1 F0.1\nM2\n")
    m = moves(prog)
    assert np.allclose(m[0]["end"], [25.4, 50.8, 0])
    assert m[0]["feed_mm_s"] == pytest.approx(10 * 25.4 / 60)
    assert np.allclose(m[1]["end"], [50.8, 50.8, 0])
    assert np.allclose(m[2]["end"], [60.8, 50.8, 0])
    assert m[2]["feed_mm_s"] == pytest.approx(10 * 25.4 / 60)  # F keeps its size over G21
    assert np.isnan(m[3]["feed_mm_s"]) and m[3]["duration_s"] == pytest.approx(30.0)
    assert m[4]["feed_mm_s"] == pytest.approx(2.0)
    assert m[5]["feed_mm_s"] == pytest.approx(0.1 * 1000 / 60)
    assert m[5]["spindle_rpm"] == 1000


def test_work_offsets_g10_g92_g52_g53_g28(tmp_path):
    prog = run(tmp_path, "G21\nG10 L2 P2 X100 Y50 Z-20\nG55 G0 X1 Y2 Z3\n"
                         "G92 X0 Y0 Z0\nG0 X1\n"        # G92 makes here (101,52,-17) zero
                         "G92.1\nG52 X5\nG0 X0 Y0 Z0\n"  # G52 local offset of 5 in X
                         "G52 X0\nG53 G0 X7 Y8 Z9\n"    # machine coordinates
                         "G28.1\nG0 X0 Y0 Z0\nG28\n"    # back to the stored (7,8,9)
                         "G54 G10 L20 P1 X10\nG0 X10\n"  # here is X10 in G54 now
                         "M2\n")
    e = moves(prog)["end"]
    assert np.allclose(e[0], [101, 52, -17])
    assert np.allclose(e[1], [102, 52, -17])
    assert np.allclose(e[2], [105, 50, -20])
    assert np.allclose(e[3], [7, 8, 9])
    assert np.allclose(e[4], [100, 50, -20])
    assert np.allclose(e[5], [100, 50, -20])   # G28 without words: intermediate is here
    assert np.allclose(e[6], [7, 8, 9])
    assert np.allclose(e[7], [7, 8, 9])


def test_rotated_coordinate_system(tmp_path):
    prog = run(tmp_path, "G21\nG10 L2 P1 X10 Y0 R90\nG0 X1 Y0\nM2\n")
    assert np.allclose(moves(prog)["end"][0], [10, 1, 0])


def test_tool_length_offset_from_table_and_tool_events(tmp_path):
    tools = {3: SimpleNamespace(z_offset_mm=42.0, diameter_mm=6.0)}
    prog = run(tmp_path, "G21\nT3 M6\nG43 H3\nG0 X0 Y0 Z1\nG43.1 Z5\nG0 Z1\nG49\nG0 Z1\n"
                         "M3 S8000\nG4 P1.5\nM0\nM5\nM30\n", tool_table=tools)
    mot = prog.motions
    m = moves(prog)
    assert np.allclose(m["end"][:, 2], [43, 6, 1])
    assert m["tool"][0] == 3 and m["tool_offset"][0][2] == 42.0
    kinds = [canon.KIND_NAMES[int(k)] for k in mot["kind"]]
    assert kinds == ["tool_change", "rapid", "rapid", "rapid", "spindle", "dwell", "pause",
                     "spindle", "end"]
    assert mot[mot["kind"] == canon.DWELL]["duration_s"][0] == 1.5
    assert list(mot[mot["kind"] == canon.SPINDLE]["spindle_rpm"]) == [8000, 0]


def test_path_control_modes(tmp_path):
    prog = run(tmp_path, "G21\nG0 X1\nG64 P0.05 Q0.01\nG0 X2\nG61\nG0 X3\nG61.1\nG0 X4\n"
                         "G20 G64 P0.001\nG0 X1\nM2\n")
    m = moves(prog)
    assert m["path_mode"].tolist() == [canon.BLEND, canon.BLEND, canon.EXACT_PATH,
                                       canon.EXACT_STOP, canon.BLEND]
    assert np.isnan(m["blend_tol_mm"][0])
    assert m["blend_tol_mm"][1] == pytest.approx(0.05) and m["naive_tol_mm"][1] == 0.01
    assert m["blend_tol_mm"][4] == pytest.approx(0.0254)


def test_canned_cycles_expand(tmp_path):
    prog = run(tmp_path, "G21 G17 G90 F120\nG0 X0 Y0 Z10\n"
                         "G98 G81 X5 Y5 Z-3 R2\n"            # rapid XY, down to R, feed, up
                         "G99 G83 X10 Y0 Z-5 R1 Q2\n"         # pecks at -1, -3, then -5
                         "G80\nG0 Z10\n"
                         "G91 G82 X5 Y0 Z-4 R-8 P0.5 L2\n"    # incremental, two holes
                         "M2\n")
    m = prog.motions
    g81 = m[m["line"] == 3]
    kinds = "".join("RFA dPETS"[int(k)] for k in g81["kind"])
    z = [round(float(v), 6) for v in g81["end"][:, 2]]
    # G81: XY at 10, to R 2, feed -3, back to 10 (G98)
    assert kinds[:4] == "RRFR" and z[:4] == [10, 2, -3, 10]
    assert np.allclose(g81["end"][0][:2], [5, 5])
    # G83 (G99: retract to R=1): XY at 10, down to R, then pecks with rapid retracts
    g83 = m[(m["line"] == 4)]
    assert [round(float(v), 6) for v in g83["end"][:, 2]] == \
        [10, 1, -1, 1, -0.746, -3, 1, -2.746, -5, 1]
    assert "".join("RFA"[int(k)] for k in g83["kind"]) == "RRFRRFRRFR"
    # G91 G82: R = 10-8 = 2, Z = R-4 = -2; holes at X 15 and 20, dwell after each bottom
    g82 = m[m["line"] == 7]
    assert g82["kind"].tolist().count(canon.DWELL) == 2
    ends = g82[np.isin(g82["kind"], canon.MOTION_KINDS)]["end"]
    assert np.allclose(ends[:, 0], [15, 15, 15, 15, 20, 20, 20])
    assert np.allclose(ends[:, 2], [10, 2, -2, 2, 2, -2, 2])
    assert np.all(g82[g82["kind"] == canon.DWELL]["duration_s"] == 0.5)
    assert np.all(prog.moves[prog.moves["line"] == 3]["path_mode"] == canon.EXACT_PATH)


@pytest.mark.parametrize("expr,value", [
    ("[2+3*4]", 14), ("[[2+3]*4]", 20), ("[2**3*2]", 16), ("[10-4-3]", 3), ("[12/3/2]", 2),
    ("[-7 MOD 3]", 2), ("[7 MOD 3]", 1), ("[1 EQ 1]", 1), ("[1 NE 1]", 0), ("[2 GT 1 AND 0]", 0),
    ("[1 OR 0]", 1), ("[1 XOR 1]", 0), ("[3 LT 2]", 0), ("[3 GE 3]", 1), ("[2 LE 1]", 0),
    ("ATAN[1]/[1]", 45), ("SIN[30]", 0.5), ("COS[60]", 0.5), ("TAN[45]", 1), ("ASIN[1]", 90),
    ("ACOS[0]", 90), ("SQRT[16]", 4), ("ABS[-3]", 3), ("FIX[-2.5]", -3), ("FUP[2.1]", 3),
    ("ROUND[2.5]", 3), ("ROUND[-2.5]", -3), ("EXP[0]", 1), ("LN[1]", 0), ("EXISTS[#<nope>]", 0),
    ("[1+2 EQ 3]", 1),
])
def test_expressions(tmp_path, expr, value):
    prog = run(tmp_path, f"G21\nG0 X{expr}\nM2\n")
    assert moves(prog)["end"][0][0] == pytest.approx(value)


def test_parameters_take_effect_after_the_line(tmp_path):
    prog = run(tmp_path, "G21\n#1=5\n#1=7 G0 X#1\n#<_g>=3\n#<loc>=[#<_g>*2] G0 Y#<_g>\n"
                         "G0 Z#<loc>\nG0 X#5420\nM2\n")
    e = moves(prog)["end"]
    assert e[0][0] == 5          # the line's own assignment is not visible yet
    assert e[1][1] == 3 and e[2][2] == 6
    assert e[3][0] == 5          # #5420: current X


def test_owords_control_flow_and_subroutines(tmp_path):
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "square.ngc").write_text("o<square> sub\nG1 X#1 F60\nG1 Y#1\no<square> endsub [#1*2]\n")
    prog = run(tmp_path, """G21
o<twice> sub
  o<twice> return [#1 * 2]
o<twice> endsub
o<twice> call [21]
G0 X#<_value>
#1 = 0
o10 while [#1 LT 5]
  #1 = [#1 + 1]
  o11 if [#1 EQ 2]
    o10 continue
  o11 elseif [#1 EQ 4]
    o10 break
  o11 else
    G0 Y#1
  o11 endif
o10 endwhile
#2 = 0
o12 do
  #2 = [#2 + 1]
o12 while [#2 LT 3]
G0 Z#2
o13 repeat [2]
  G0 Z[#2 + 1]
o13 endrepeat
o<square> call [4]
G0 X#<_value>
M2
""", search_path=[lib])
    e = moves(prog)["end"]
    assert e[0][0] == 42
    assert [float(v[1]) for v in e[1:3]] == [1, 3]      # 2 skipped by continue, break at 4
    assert e[3][2] == 3 and e[4][2] == 4 and e[5][2] == 4
    assert np.allclose(e[6], [4, 3, 4]) and np.allclose(e[7], [4, 4, 4])
    assert e[8][0] == 8
    assert prog.motions[-2]["line"] == 27
    assert prog.files[1].endswith("square.ngc") and moves(prog)["file"][6] == 1


def test_sub_defined_after_main(tmp_path):
    prog = run(tmp_path, "G21\no<later> call [3]\nM2\no<later> sub\nG0 X#1\no<later> endsub\n")
    assert moves(prog)["end"][0][0] == 3


def test_iter_chunks_streams_the_same_motions(tmp_path):
    lines = ["G21 F600"] + [f"G1 X{i % 17} Y{i % 5}" + (" (c)" if i % 50 == 0 else "")
                            for i in range(3000)] + ["M2"]
    p = tmp_path / "long.ngc"
    p.write_text("\n".join(lines) + "\n")
    chunks = list(iter_chunks(p, chunk_size=500))
    assert all(len(c) <= 500 for c in chunks) and len(chunks) >= 6
    whole = interpret(p).motions
    assert_same_records(np.concatenate(chunks), whole)
    assert len(whole) == 3001


def _both_paths(path, **kw):
    out = []
    for fast in (True, False):
        # fast_min_run=1: the fast path takes even one plain line, so it is really exercised
        it = Interpreter(path, fast_path=fast, fast_min_run=1, **kw)
        try:
            out.append(program_from_chunks(it, it.chunks()).motions)
        except GCodeError as e:
            out.append(str(e))
    return out


def test_fast_path_equals_full_interpreter(tmp_path):
    text = ("G21 G90 F300\nG0 X0 Y0 Z5\nG1 Z-1\nX10 Y0\nG2 X20 Y0 I5 J0\nG3 X10 Y0 R5\n"
            "N100 g1 x 1.5 y 2\n\nG91\nX1 Y1\nY-1\nG90 G20\nG1 X1 Y0 F10\nG3 X0 Y1 I-1\n"
            "G55\nG0 X1\nG10 L2 P2 R30\nG1 X2\nG0 Z1\nM2\n")
    p = tmp_path / "mix.ngc"
    p.write_text(text)
    fast, full = _both_paths(p)
    assert_same_records(fast, full)
    # a bad arc in a run of plain lines: same error, same line, from both paths
    p.write_text("G21 F300\nG1 X1\nG1 X2\nG2 X10 Y0 I1 J0\nG1 X3\nM2\n")
    fast, full = _both_paths(p)
    assert isinstance(fast, str) and fast == full and ":4: error: Radius to end" in fast


def test_fast_path_spindle_speeds_equal_full_interpreter(tmp_path):
    """S on motion lines (laser rasters): the spindle records, before their line's move and at
    the point reached, the speed the moves carry, and a repeated speed giving no record; then
    a negative S inside a run: the full path's error on both."""
    text = ("G21 G90 F300\nS500\nG0 X0 Y0 Z5\nG1 X1 S100\nS200\nG1 X2 S200\nX3 S300\n"
            "M3\nG1 X4 S400\nS400\nS450\nG1 X5 Y1 S0\nG2 X7 Y1 I1 J0 S10\nG1 X8\nS20\n"
            "M5\nG1 X9 S30\nM4 S40\nG1 X1 S50\nG20\nG1 X1 S60\nM2\n")
    p = tmp_path / "laser.ngc"
    p.write_text(text)
    fast, full = _both_paths(p)
    assert_same_records(fast, full)
    spindle = full[full["kind"] == canon.SPINDLE]
    # M3 at 300; new speeds while it turns; M5; S30 while stopped: none; M4 S40; S50; S60
    assert list(spindle["spindle_rpm"]) == [300, 400, 450, 0, 10, 20, 0, -40, -50, -60]
    assert not np.isin([4, 5, 6, 7, 10, 17], spindle["line"]).any()
    assert list(full["spindle_rpm"][full["line"] == 9]) == [400, 400]
    p.write_text("G21 F300\nM3 S1\nG1 X1 S2\nG1 X2 S-3\nG1 X3\nM2\n")
    fast, full = _both_paths(p)
    assert isinstance(fast, str) and fast == full and ":4: error: Negative spindle speed" in fast


@pytest.mark.parametrize("fast", [True, False])
def test_motions_carry_rs274s_frame(tmp_path, fast):
    """work_offset and xy_rotation_deg give back the programmed coordinates on both paths."""
    from orthoglide_cam.path.frames import records_to_program as to_program_frame
    plain = "".join(f"G1 X{i} Y{i % 3}\n" for i in range(20))
    text = ("G21 G90 G10 L2 P1 X10 Y20 Z5 R30\nG54 G0 X0 Y0 Z1\nG92 X2 Y-1\nG52 Z0.5\n"
            "G43.1 Z-3 F600\n" + plain + "G2 X3 Y1 I-8 J0\nM2\n")
    p = tmp_path / "frame.ngc"
    p.write_text(text)
    it = Interpreter(p, fast_path=fast, fast_min_run=1)
    prog = program_from_chunks(it, it.chunks())
    mv = prog.moves
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    # G92 X2 Y-1 at program (0, 0): offset (-2, 1, 0); G52 Z0.5 on top
    g92 = np.array([-2.0, 1.0, 0.5])
    want = np.array([c * g92[0] - s * g92[1] + 10, s * g92[0] + c * g92[1] + 20, g92[2] + 5])
    last = mv[-21:]
    np.testing.assert_allclose(last["work_offset"], np.broadcast_to(want, (21, 3)), atol=1e-12)
    assert np.all(last["xy_rotation_deg"] == 30) and np.all(last["tool_offset"][:, 2] == -3)
    prog_xyz = to_program_frame(last["end"], last)
    np.testing.assert_allclose(prog_xyz[:20, :2], [[i, i % 3] for i in range(20)], atol=1e-9)
    # G43.1 Z-3 leaves the tool where it is: program z goes from 0.5 to 3.5, as in rs274
    np.testing.assert_allclose(prog_xyz[-1], [3, 1, 3.5], atol=1e-9)
    # events and the first rapid: the frame of their time
    assert mv[0]["xy_rotation_deg"] == 30 and np.allclose(mv[0]["work_offset"], [10, 20, 5])
    empty = canon.empty(2)
    assert np.all(empty["work_offset"] == 0) and np.all(empty["xy_rotation_deg"] == 0)


# Lines the fast path reads itself, and lines it must leave to the full interpreter (which
# executes them or raises LinuxCNC's error): its number rules are checked on a few positions.
PLAIN_LINES = [b"N1G1", b"G1X1.", b"G1X.5", b"G1X+.5", b"N1.5G1X1", b"g1 x 1", b"", b"  \r",
               b"G1X1\t", b"G01X1", b"G1.0X1", b"X-1Y+2", b"G3X1Y1I-.5J0", b"G1 (c)",
               b"G1 X1 ;c", b"(a;b) G1 X1", b"G1 X1 ; (msg,no: a comment of a comment)",
               b"(Message)", b"(comment only)", b"G1X1S1000", b"s12000", b"S-1"]
NOT_PLAIN_LINES = [b"G1X1.2.3", b"G1X", b"G1X-", b"G1X1-2", b"X+.", b"G1N1", b"G1X1X2", b"1G1",
                   b"G1X1E2", b"G1X.", b"G1X+-1", b"G1X-.Y1", b"G1X-.5Y.", b"G4",
                   b"G1X1..", b"G1X.1.", b"+1", b".5", b"G1XY", b"M3", b"X1 X1",
                   b"G1G2", b"G2.5", b"N1N2", b"G1X1N", b"X1.5.", b"G1X1Y2Z", b"X1-", b"X-",
                   b"-1", b"G1X#1", b"G1X[1]", b"N-1G1X1", b"N+1", b"G1 X1 (msg,hi)",
                   b"G1 (DEBUG, #1)", b"(print,x) G1", b"(abort,stop)", b"G1 (a(b)c)",
                   b"G1 (open", b"G1 )", "G1 (Fr\u00e4ser)".encode(),
                   b"G1X1S", b"S1S2", b"G1X1S1000M3"]


@pytest.mark.parametrize("line", PLAIN_LINES + NOT_PLAIN_LINES)
def test_fast_path_reads_exactly_the_plain_lines(line):
    good = b"G1X1Y2\n"
    n, rows = read_plain_lines([good, good, line + b"\n", good])
    if line in PLAIN_LINES:
        assert n == 4 and rows.shape == (4, 9)
    else:
        assert n == 2 and rows.shape == (2, 9)
    # a bad first line: nothing for the fast path
    if line not in PLAIN_LINES:
        assert read_plain_lines([line + b"\n", good])[0] == 0


def test_fast_path_rows_hold_the_words():
    n, rows = read_plain_lines([b"G1 X-1 Y+2.5\n", b"\n", b"n10 g3 x.5 i-.25 j0 f1200 s9\n",
                                b"Z3"])
    assert n == 4
    nan = np.nan
    np.testing.assert_array_equal(rows, [[1, -1, 2.5, nan, nan, nan, nan, nan, nan],
                                         [nan] * 9,
                                         [3, 0.5, nan, nan, -0.25, 0, nan, 1200, 9],
                                         [nan, nan, nan, 3, nan, nan, nan, nan, nan]])


def test_fast_path_attempts_stay_bounded_on_lines_of_other_kinds(tmp_path, monkeypatch):
    """Before every line the full interpreter takes, the fast path looks ahead; that look must
    not copy the read-ahead block (it made a 100k-line program with comments take 12 s instead
    of 2). Counted as raw lines handed out, not timed."""
    from orthoglide_cam.gcode import source
    handed = []
    real = source.SourceFile.raw_block

    def counting(self, limit):
        out = real(self, limit)
        handed.append(len(out))
        return out
    monkeypatch.setattr(source.SourceFile, "raw_block", counting)
    n = 6000
    p = tmp_path / "comments.ngc"
    p.write_text("G21 G90 F600\n" + "".join(f"G1 X{i % 50} Y{i % 7} (c{i})\n" for i in range(n))
                 + "".join(f"G1 X{i % 50} Y{i % 7}\n" for i in range(n)) + "M2\n")
    prog = interpret(p)
    assert len(prog.moves) == 2 * n
    assert max(handed) <= 4 * n           # the plain half is read in growing windows
    assert sum(handed) <= 16 * 2 * n + 8 * n, "look-ahead work grew faster than the program"


def test_cam_header_codes_that_linuxcnc_accepts(tmp_path):
    """A Mastercam-style header: G80 shares a line with G0 (LinuxCNC ignores the G80, and lets
    another motion code replace it), and A0 on a 3-axis machine is no motion (dropped with one
    warning); a moving A stays an error, and two real motion codes still are."""
    p = tmp_path / "mc.nc"
    p.write_text("G20\nG0 G17 G40 G49 G80 G90\nG0 G90 G54 X-.5 Y-.5 A0. S5000 M3\n"
                 "G80 G1 X1 F10\nG91 G28 Z0.\nG28 X0. Y0. A0.\nM30\n")
    prog = interpret(p)
    mv = prog.moves
    # as rs274 prints it: "G0 G80" alone is a traverse to where the tool is (line 2)
    assert mv["line"].tolist()[:3] == [2, 3, 4]
    assert mv["kind"].tolist()[:3] == [canon.RAPID, canon.RAPID, canon.FEED]
    assert np.allclose(mv["end"][1], [-12.7, -12.7, 0]) and np.allclose(mv["end"][2], [25.4, -12.7, 0])
    assert [(w.line, w.text) for w in prog.warnings] == [(3, "A0 ignored: this machine has no A axis")]
    for text, needle in (("G21\nG0 X1 A5\nM2\n", "A axis word"),
                         ("G21\nG0 G80 G1 X1 F10\nM2\n", "Two G codes used from same modal group")):
        p.write_text(text)
        with pytest.raises(GCodeError, match=needle):
            interpret(p)


def test_fast_path_needs_only_the_machine_state_and_the_records(tmp_path):
    """The fast path's seam: a Setup, the Records and a callback for the lines it leaves; no
    interpreter. Its records equal the full interpreter's for the same lines."""
    from orthoglide_cam.gcode.fastpath import FastPath
    from orthoglide_cam.gcode.output import Records
    from orthoglide_cam.gcode.source import SourceFile
    from orthoglide_cam.gcode.state import Setup
    lines = ["G0 X1 Y2 Z3", "G1 X5 F600", "G2 X7 Y4 I0 J2", "Y9", "G1 Y9", "G91 X1"]
    p = tmp_path / "plain.ngc"
    p.write_text("\n".join(lines) + "\n")
    setup = Setup()
    setup.origins[0][0] = 10.0             # a G54 origin in force: the run applies it
    left = []
    records = Records(setup, 100, ValueError)
    src = SourceFile(p, 0)
    # the run ends before G91 (not a fast-path code); the arc without a centre inside it is
    # handed to the full path (there: the error, or the rarity, as LinuxCNC has it)
    assert FastPath(setup, records, left.append, min_run=1).bulk(src, 10**9) == 5
    src.close()
    assert left == ["Y9"]
    recs = np.concatenate(list(records.drain(final=True)))
    q = tmp_path / "ref.ngc"
    q.write_text("G10 L2 P1 X10\n" + "\n".join(lines[:3] + lines[4:5]) + "\nM2\n")
    ref = interpret(q).moves
    assert list(recs["kind"]) == list(ref["kind"])
    for name in ("start", "end", "center", "feed_mm_s", "work_offset"):
        np.testing.assert_allclose(recs[name], ref[name], err_msg=name)
    assert setup.pos == list(ref["end"][-1]) and setup.motion == 10 and setup.feed == 600


# ------------------------------------------------------------------------------------- splines
def _bernstein(ctrl, u):
    """Bezier curve of the (n, 2) control points at parameters u (independent of the module)."""
    n = len(ctrl) - 1
    u = np.asarray(u)[:, None]
    return sum(math.comb(n, i) * u ** i * (1 - u) ** (n - i) * ctrl[i] for i in range(n + 1))


def _nurbs(ctrl, weights, order, u):
    """LinuxCNC's NURBS (clamped uniform integer knots), by the Cox-de Boor recursion."""
    n = len(ctrl) - 1
    knots = [0] * order + list(range(1, n - order + 2)) + [n - order + 2] * order

    def basis(i, k, x):
        if k == 1:
            last = x == knots[-1] and knots[i] < knots[i + 1] == knots[-1]
            return 1.0 if knots[i] <= x < knots[i + 1] or last else 0.0
        a = 0.0 if knots[i + k - 1] == knots[i] else \
            (x - knots[i]) / (knots[i + k - 1] - knots[i]) * basis(i, k - 1, x)
        b = 0.0 if knots[i + k] == knots[i + 1] else \
            (knots[i + k] - x) / (knots[i + k] - knots[i + 1]) * basis(i + 1, k - 1, x)
        return a + b
    out = []
    for x in np.asarray(u) * knots[-1]:
        nw = np.array([basis(i, order, x) * weights[i] for i in range(n + 1)])
        out.append((nw[:, None] * ctrl).sum(axis=0) / nw.sum())
    return np.array(out)


def _distance_to_polyline(points, vertices):
    a, b = vertices[:-1], vertices[1:]
    d = b - a
    best = np.full(len(points), np.inf)
    for k in range(len(a)):
        L2 = float(d[k] @ d[k])
        t = np.clip(((points - a[k]) @ d[k]) / L2, 0, 1) if L2 > 0 else np.zeros(len(points))
        best = np.minimum(best, np.hypot(*(a[k] + t[:, None] * d[k] - points).T))
    return best


def test_spline_chords_follow_the_curve_within_the_tolerance(tmp_path):
    from orthoglide_cam.gcode.spline import SPLINE_TOLERANCE_MM
    p = tmp_path / "splines.ngc"
    p.write_text("G21 G17 G90 F600\nG0 X0 Y0 Z1\n"
                 "G5 I0 J30 P-10 Q0 X40 Y20\n"          # cubic
                 "G5 P0 Q-25 X60 Y-10\n"                # cubic, tangent to the one before
                 "G5.1 I10 J-30 X90 Y0\n"               # quadratic
                 "G5.2 X100 Y30 P1 L4\nX120 Y-20 P3\nX140 Y20 P0.5\nX150 Y0 P1\nG5.3\n"
                 "G1 X0 Y0\nM2\n")
    m = interpret(p).moves
    z = m["end"][:, 2]
    assert np.all(z == 1.0)                          # the normal coordinate stays
    expected = {
        3: _bernstein(np.array([[0, 0], [0, 30], [30, 20], [40, 20]], float), np.linspace(0, 1, 4001)),
        4: _bernstein(np.array([[40, 20], [50, 20], [60, -35], [60, -10]], float), np.linspace(0, 1, 4001)),
        5: _bernstein(np.array([[60, -10], [70, -40], [90, 0]], float), np.linspace(0, 1, 4001)),
        10: _nurbs(np.array([[90, 0], [100, 30], [120, -20], [140, 20], [150, 0]], float),
                   [1, 1, 3, 0.5, 1], 4, np.linspace(0, 1, 2001)),
    }
    for line, curve in expected.items():
        seg = m[m["line"] == line]
        assert len(seg) > 10 and np.all(seg["kind"] == canon.FEED)
        vertices = np.vstack([seg["start"][:1, :2], seg["end"][:, :2]])
        assert np.allclose(vertices[0], curve[0], atol=1e-9)
        assert np.allclose(vertices[-1], curve[-1], atol=1e-9)
        assert np.all(np.diff(np.vstack([seg["start"][1:], seg["end"][:-1]]).reshape(2, -1, 3),
                              axis=0) == 0)         # continuous
        # the vertices lie on the curve, the curve within the tolerance of the chords
        assert _distance_to_polyline(vertices[1:-1], curve).max() < 1e-4
        assert _distance_to_polyline(curve, vertices).max() <= SPLINE_TOLERANCE_MM * 1.01


def test_parse_progress_follows_the_main_file(tmp_path):
    """``interpret(progress=...)`` reports the main file's bytes read after each chunk: never
    backwards (a loop jumps back), ending at the file's size."""
    p = tmp_path / "loop.ngc"
    p.write_text("G21 G90 F600\n#1=0\no100 while [#1 LT 300]\nG1 X[#1 MOD 7] Y[#1 MOD 5]\n"
                 "#1=[#1+1]\no100 endwhile\n" + "".join(f"G1 X{i % 9} Y{i % 4}\n" for i in range(5000))
                 + "M2\n")
    seen = []
    prog = interpret(p, chunk_size=256, progress=lambda done, total: seen.append((done, total)))
    assert len(prog.moves) == 5300
    assert len(seen) > 10 and seen == sorted(seen)
    assert seen[-1] == (p.stat().st_size, p.stat().st_size)


def test_the_interpreter_and_canon_command_do_not_import_scipy(tmp_path):
    """scipy.interpolate takes about half a second to import: `--canon` on a program without
    splines must not pay for it (it did, through gcode.spline, until the import moved inside)."""
    from conftest import modules_a_command_imports
    p = tmp_path / "p.ngc"
    p.write_text("G21 G90 F600\nG1 X10 Y5\nG2 X20 Y5 I5 J0\nM2\n")
    mods, printed = modules_a_command_imports([p, "--canon"], ("scipy",), timeout_s=120)
    assert "ARC_FEED" in printed, printed
    assert mods == []


# LinuxCNC evaluates while it reads: an error of evaluation before unreadable text is the one
# reported (rs274's messages for these lines), the first time a line is read and from its kept
# form after
@pytest.mark.parametrize("line, message", [
    ("G1 X[1/0] Y[", "Attempt to divide by zero"),
    ("G1 X[1/0 + ]", "Attempt to divide by zero"),
    ("G1 X[#<nope> + 1/0]", "Named parameter #<nope> not defined"),
    ("#1=[1/0] #2=", "Attempt to divide by zero"),
    ("G1 X[2 * [3 - #<zz>] Y", "Named parameter #<zz> not defined"),
    ("o[1/0] if [1]", "Attempt to divide by zero"),
    ("o100 if [1/0] junk", "Attempt to divide by zero"),
    ("G[1/0] X1 Y", "Attempt to divide by zero"),
    ("G1 X[exists[#[1/0]]", "Attempt to divide by zero"),
    ("G1 X[sqrt[-1] +", "Negative argument to sqrt"),
    ("G1 X#[1/0", "Unclosed expression"),
])
def test_reading_errors_come_in_linuxcncs_order(line, message):
    from orthoglide_cam.gcode.parameters import Params
    from orthoglide_cam.gcode.read import LineReader
    from orthoglide_cam.gcode.state import Setup
    reader = LineReader(Params(Setup(), None), "t.ngc")
    for _ in range(2):
        with pytest.raises(GCodeError, match=re.escape(message)):
            reader.read(line, 2)


def test_a_kept_line_form_reads_the_parameters_of_each_pass(tmp_path):
    p = tmp_path / "passes.ngc"
    p.write_text("G21 F100\n#<z> = 1\no1 repeat [3]\nG1 X[1/#<z>] Y#<z> Z-#<z>\n"
                 "#<z> = [#<z> * 4]\no1 endrepeat\n#<z> = 2\no2 repeat [2]\nG1 X[1/#<z>]\n"
                 "#<z> = [#<z> - 2]\no2 endrepeat\nM2\n")
    # the second pass of line 9 divides by zero: its kept form evaluates, it is not a copy
    with pytest.raises(GCodeError, match=r":9: error: Attempt to divide by zero"):
        interpret(p)
    p.write_text(p.read_text().replace("#<z> = 2\n", "#<z> = 4\n"))
    mv = interpret(p).motions
    np.testing.assert_allclose(mv["end"][mv["kind"] == canon.FEED],
                               [[1, 1, -1], [0.25, 4, -4], [1 / 16, 16, -16],
                                [0.25, 16, -16], [0.5, 16, -16]])
