"""A, B, C words on a machine with rotary axes (issue #16: the Orthoglide with a tilting rotary
table), checked against LinuxCNC's rs274 as the oracle: live runs of small programs that exercise
each rule, the corpus programs that turn a rotary axis, and LinuxCNC's own 5-axis demo programs.
On a machine without the axis the old behaviour stays: a moving word is refused, naming the axis.
"""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.gcode.canon_text import format_canon
from orthoglide_cam.errors import GCodeError
from orthoglide_cam.gcode import Interpreter, interpret
from orthoglide_cam.gcode.interpreter import program_from_chunks

from canon_reader import read_canon
from conftest import assert_same_motions, canon_cli
from motions import assert_same_records
from rs274_reference import compare_motions, read_rs274, run_locked, run_rs274

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "samples" / "machine-5axis.toml"        # an AC table
CORPUS = ROOT / ".." / "shared" / "corpus"
DEMOS = Path("/usr/share/doc/linuxcnc/examples/sample-configs/sim/axis/vismach/5axis")
RS274 = shutil.which("rs274")
needs_rs274 = pytest.mark.skipif(RS274 is None, reason="rs274 (linuxcnc-uspace) absent")


def bc_machine(tmp_path) -> Path:
    """The sample machine with a BC table (B tilts about Y; LinuxCNC's xyzbc-trt)."""
    text = SAMPLE.read_text().replace('layout = "AC"', 'layout = "BC"')
    text = text.replace("\na_", "\nb_").replace("\ny_offset_mm", "\nx_offset_mm")
    p = tmp_path / "machine-bc.toml"
    p.write_text(text)
    return p


def run(path, rotary, fast=True):
    it = Interpreter(path, rotary_axes=rotary, fast_path=fast, fast_min_run=1)
    return program_from_chunks(it, it.chunks())


def write(tmp_path, text, name="p.ngc") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def rs274_text(path, *args) -> str:
    return run_locked([RS274, *map(str, args), "-g", str(path)], capture_output=True,
                      text=True, timeout=120, stdin=subprocess.DEVNULL,
                      cwd=Path(path).parent).stdout


def assert_like_rs274(path, rotary, *rs274_args, **interp):
    """Records (ends, angles, centres, feeds, durations), (DEBUG,...) messages and --canon's
    printed numbers, all as rs274 has them."""
    prog = interpret(path, rotary_axes=rotary, **interp)
    ref = read_rs274(rs274_text(path, *rs274_args))
    assert ref.ended
    problems = compare_motions(prog.motions, ref)
    assert not problems, "\n".join(problems)
    mine = [" ".join(m.text.split()) for m in prog.messages if m.kind in ("MSG", "DEBUG")]
    assert mine == [" ".join(m.split()) for m in ref.messages]
    # (our text prints every rate per minute; rs274 prints F itself under G95)
    assert_same_motions("\n".join(format_canon(prog)), rs274_text(path, *rs274_args),
                        feeds="G95" not in Path(path).read_text())
    return prog


# -- each rule against live rs274 --------------------------------------------------------------
LIVE = {
    # distance modes, arcs with angles, inverse time, G20 (angles not scaled), G5x / G92 / G52
    # offsets of the angles, G10 L20, G28 with its stored angles, G53, a probe, the parameters
    "ac_rules": ("ac", """G21 G90
G0 X1 Y2 Z3 A10
G1 A20 F100
G1 X5 A30 C40 F200
G91 G1 A5
G90 G2 X10 Y2 I2.5 J0 A90 C10
G93 G1 A100 F2
G93 G1 X0 A0 F2
G94
G20 G0 A5 X1
G1 A7 F10
G1 X1.5 A9
G21
G1 A12
G10 L2 P1 A3 C4
G0 X0 A0
G92 A1
G0 A2
G52 C5
G0 C0
G92.1
G10 L20 P1 A7
G0 A0
G28 A1
G30.1
G53 G0 A4
G38.2 Z-1 A3 F50
(debug, #5061 #5064 #5420 #5423 #5424 #5425 #5161 #5164 #5166)
(debug, #5221 #5224 #5226 #5211 #5214 #<_a> #<_abs_a> #<_c> #<_abs_c>)
G0 X3
G30
G92 A5 C6
G1 X1 A1
G92.2
G1 X2 A2
G92.3
G1 X3 A3
#5164 = 12
#5246 = 30
G55 G0 X0 C0
G54
G28
G38.3 A40
G1 X2
M2
"""),
    # B and C, other planes' arcs, G10 L2 of another system, G95 per revolution
    "bc_planes": ("bc", """G21 G90 G17
G0 X0 Y0 Z0 B0 C0
G18 G3 X4 Z0 I2 K0 B15 F120
G19 G2 Y4 Z0 J2 K0 C-30
G17
G10 L2 P2 B-10 C45 X5
G55 G0 X0 B0 C0
(debug, #5245 #5246 #5425 #5424)
M3 S1000
G95 G1 B20 F0.5
G1 X3 C60 F0.01
G94 F300
G91 G1 B-5 C5
G90 G54 G0 B0 C0
M2
"""),
}


@needs_rs274
@pytest.mark.parametrize("name", sorted(LIVE))
def test_rules_match_live_rs274(name, tmp_path):
    rotary, text = LIVE[name]
    prog = assert_like_rs274(write(tmp_path, text), rotary)
    # the angles really moved and had offsets (the test is not about all-zero columns)
    m = prog.moves
    assert np.abs(m["end_abc"]).max() > 20 and np.abs(m["abc_offset"]).max() > 2


@needs_rs274
@pytest.mark.parametrize("rotary", ["", "ac"])
def test_short_inverse_time_moves_take_linuxcncs_floor_rate(rotary, tmp_path):
    """G93: LinuxCNC sets the rate to the move's length x F but at least 0.1 units (deg) per
    minute, so these moves (length x F below it) take less than 1/F; on a 3-axis machine too."""
    a = "A" if rotary else "Z"
    p = write(tmp_path, f"G21 G90 G0 X0 Y0 Z0\nG93 G1 X0.01 F1\nG1 {a}1 F0.01\n"
                        f"G1 X0.02 {a}5 F1\nG2 X0.02 Y0.02 I0 J0.01 F1\nG20\nG1 X0.04 F2\nM2\n")
    prog = assert_like_rs274(p, rotary)
    d = prog.moves["duration_s"][1:]
    assert (d[[0, 1, 3, 4]] < 60.0 / np.array([1, 0.01, 1, 2]) - 1).all()


def test_records_carry_the_angles(tmp_path):
    """Every record starts at the angles the one before ended at; events carry them too; the
    program angle rs274 prints is absolute - abc_offset."""
    p = write(tmp_path, "G21 G90 F100\nG0 X0 Y0 Z0 A10\nG10 L2 P1 A5\nG1 X1 A20\nG4 P1\n"
              "M3 S100\nG2 X3 Y0 I1 J0 C90\nG92 C0\nG0 X0\nM2\n")
    prog = interpret(p, rotary_axes="ac")
    m = prog.motions
    assert np.array_equal(m["start_abc"][1:], m["end_abc"][:-1])
    dwell = m[m["kind"] == canon.DWELL][0]
    # G10 L2 P1 A5 then A20: absolute 25
    assert list(dwell["end_abc"]) == [25.0, 0.0, 0.0] and list(dwell["abc_offset"]) == [5.0, 0, 0]
    last = prog.moves[-1]
    assert list(last["end_abc"]) == [25.0, 0.0, 90.0]
    assert list(last["end_abc"] - last["abc_offset"]) == [20.0, 0.0, 0.0]   # G92 C0 at C90


def test_rotary_only_feed_is_degrees_per_minute(tmp_path):
    """LinuxCNC's rule: F along X, Y, Z when they move, else in degrees per minute of
    sqrt(dA^2 + dC^2); under G20 a length rate is inches per minute, an angle rate still
    degrees; G93 is the move's time either way."""
    p = write(tmp_path, "G21 G90 G0 X0 Y0 Z0\nG1 A30 C40 F120\nG1 X1 A0 F120\nG20\nF10\n"
              "G1 A5\nG1 X1 A6\nG21\nG1 C10\nG93 G1 A50 F2\nM2\n")
    f = interpret(p, rotary_axes="ac").moves[1:]
    assert f["feed_mm_s"][:4].tolist() == pytest.approx([2.0, 2.0, 10 / 60, 10 * 25.4 / 60])
    # F10 set under G20 stays 10 deg/min after G21 (the canon layer's angular rate)
    assert f["feed_mm_s"][4] == pytest.approx(10 / 60)
    assert np.isnan(f["feed_mm_s"][5]) and f["duration_s"][5] == pytest.approx(30.0)
    # G95: degrees per revolution
    p = write(tmp_path, "G21 G90 G0 X0 Y0 Z0\nM3 S200\nG95 G1 A30 F0.5\nM2\n")
    assert interpret(p, rotary_axes="ac").moves["feed_mm_s"][1] == pytest.approx(100 / 60)


def test_both_paths_agree_on_rotary_lines_between_plain_runs(tmp_path):
    """Lines with A/B/C words take the full interpreter, the plain runs between them the fast
    path: the records (the angles they keep included) are the same as the full path's alone."""
    lines = ["G21 G90 F600", "G0 X0 Y0 Z0 A0 C0"]
    for k in range(6):
        lines += [f"G1 X{i} Y{k}" for i in range(20)]
        lines += [f"G1 A{10 * k} C{-5 * k}", f"G10 L2 P1 C{k}"]
    lines.append("M2")
    p = write(tmp_path, "\n".join(lines) + "\n")
    fast, full = run(p, "ac"), run(p, "ac", fast=False)
    assert_same_records(fast.motions, full.motions)
    assert np.abs(fast.motions["abc_offset"]).max() == 5.0


# -- machines without the axis -----------------------------------------------------------------
@pytest.mark.parametrize("rotary,text,needle", [
    ("", "G21\nG0 X1 A5\nM2\n", "A axis word: this machine has only X, Y and Z axes"),
    ("ac", "G21\nG0 X1 B5\nM2\n", "B axis word: this machine has no B axis (its axes: X, Y, Z, A, C)"),
    ("bc", "G21\nG1 A-2 F9\nM2\n", "A axis word: this machine has no A axis (its axes: X, Y, Z, B, C)"),
    ("ac", "G21\nG0 U1\nM2\n", "U axis word: this machine has no U axis"),
    ("ac", "G21 G0 Z5\nG81 X1 Y1 Z-1 R1 A1 F100\nM2\n", "Cannot put an a in canned cycle"),
    ("ac", "G21\nG43.1 A5\nM2\n", "G43.1 with an A word"),
    ("ac", "G21\nG10 L1 P1 C3\nM2\n", "G10 L1 with a C word: a tool offset on a rotary axis is not supported"),
    ("ac", "G21 F100\nG41.1 D1 G1 X5 A3\nM2\n", "cutter radius compensation"),
    ("ac", "G21 F100\nG5.1 X1 Y1 I1 J0 A4\nM2\n", "Splines may not have motion in Z, A, B, or C"),
])
def test_refused(rotary, text, needle, tmp_path):
    with pytest.raises(GCodeError) as e:
        interpret(write(tmp_path, text), rotary_axes=rotary)
    assert needle in e.value.message and e.value.line == text.count("\n") - 1


def test_zero_word_of_a_missing_axis_is_dropped_with_a_warning(tmp_path):
    prog = interpret(write(tmp_path, "G21\nG0 X1 A0 B0\nG0 X2 B0\nM2\n"), rotary_axes="ac")
    assert [w.text for w in prog.warnings] == ["B0 ignored: this machine has no B axis"]
    assert prog.moves["end_abc"].max() == 0.0


# -- the corpus programs that turn a rotary axis --------------------------------------------------
@pytest.mark.skipif(not CORPUS.is_dir(), reason="shared corpus absent")
@pytest.mark.parametrize("program,layout", [("programs-more/ugs__rotation.ngc", "AC"),
                                            ("programs/b-index.ngc", "BC")])
def test_corpus_rotary_programs_match_rs274(program, layout, tmp_path):
    prog = CORPUS / program
    machine = SAMPLE if layout == "AC" else bc_machine(tmp_path)
    expected = Path(str(prog) + ".canon").read_text()
    ours = canon_cli(prog, "--machine", machine)
    assert_same_motions(ours, expected, feeds=True)
    mine = read_canon(ours)
    assert not compare_motions(mine.motions, read_rs274(expected))
    assert np.abs(mine.moves["end_abc"]).max() >= 45
    # and on the 3-axis machine the axis is named
    with pytest.raises(GCodeError, match=f"{layout[0]} axis word: this machine has only X, Y"):
        interpret(prog)


# -- LinuxCNC's 5-axis demos ------------------------------------------------------------------
TILTING = DEMOS / "table-rotary-tilting" / "demos"
DEMO_PROGRAMS = [("boat-xyzac.ngc", "AC"), ("boat-xyzbc.ngc", "BC"),
                 ("impeller-7bl-xyzac.ngc", "AC")]


def without_kinematics_switch(src: Path, tmp_path: Path) -> Path:
    """A copy without its M428 / M429 lines: LinuxCNC's sample configuration remaps them to
    switch its kinematics module into and out of tool centre point mode; rs274 has no such remap
    and stops there ("M-code greater than 199"). Our machine file is in that mode throughout, so
    the programs' motion is the rest of the file. Its G43 H1 becomes G49 (no offset: what a tool
    of length 0 gives, which is what we take without a table): rs274 keeps its tool table in memory shared by every rs274 running on the machine,
    so a table given with -t is not reliably the one it reads while others run."""
    lines = [ln.replace("G43 H1 ", "G49 ") for ln in src.read_text().splitlines(keepends=True)
             if not ln.strip().upper().startswith(("M428", "M429"))]
    dst = tmp_path / src.name
    dst.write_text("".join(lines))
    return dst


@needs_rs274
@pytest.mark.skipif(not TILTING.is_dir(), reason="LinuxCNC's 5-axis demos (linuxcnc-uspace) absent")
@pytest.mark.parametrize("name,layout", DEMO_PROGRAMS)
def test_linuxcnc_5axis_demos_match_live_rs274(name, layout, tmp_path):
    prog = without_kinematics_switch(TILTING / name, tmp_path)
    machine = SAMPLE if layout == "AC" else bc_machine(tmp_path)
    expected = rs274_text(prog)
    assert "PROGRAM_END" in expected
    ours = canon_cli(prog, "--machine", machine)
    assert_same_motions(ours, expected, feeds=True)
    mine = read_canon(ours)
    assert not compare_motions(mine.motions, read_rs274(expected))
    assert len(mine.moves) > 1000 and np.ptp(mine.moves["end_abc"], axis=0).max() > 45
    # the same program on the 3-axis machine, and a B program on the AC table: refused with
    # the axis named (the first moving word of the other axis)
    with pytest.raises(GCodeError, match=f"{layout[0]} axis word: this machine has only X, Y"):
        interpret(prog)
    if layout == "BC":
        with pytest.raises(GCodeError, match="B axis word: this machine has no B axis"):
            interpret(prog, rotary_axes="ac")


@needs_rs274
@pytest.mark.skipif(not TILTING.is_dir(), reason="LinuxCNC's 5-axis demos (linuxcnc-uspace) absent")
def test_kinematics_switch_codes_are_unknown_as_in_rs274_unless_downgraded(tmp_path):
    """M428 / M429 are remaps of LinuxCNC's sample configuration, not G-code: as rs274 we stop
    at them, and ``--warn-code M428 --warn-code M429`` runs the file as rs274 runs it without
    them (our machine file is in tool centre point mode throughout)."""
    src = TILTING / "impeller-7bl-xyzac.ngc"
    with pytest.raises(GCodeError, match="Unknown m code used: M428") as e:
        interpret(src, rotary_axes="ac")
    assert e.value.line == 4
    assert not run_rs274(src).ended          # rs274: "M-code greater than 199: M428"
    ours = canon_cli(src, "--machine", SAMPLE, "--warn-code", "M428", "--warn-code", "M429")
    assert_same_motions(ours, rs274_text(without_kinematics_switch(src, tmp_path)), feeds=True)


@needs_rs274
def test_dual_rotary_demo_on_an_interpreter_with_a_and_b(tmp_path):
    """xyzab-tdr-demo.ngc turns A and B: no table layout of ours has both, so it runs on the
    interpreter with ``rotary_axes="ab"``. Its G10 L20 reads the kinematics module's HAL pins
    (#<_hal[...]>), which only a running LinuxCNC has: the copy has stand-in numbers in their
    place, no m428/m429 (see ``without_kinematics_switch``) and G49 for its G43 H2 (rs274's
    shared tool table)."""
    demo = DEMOS / "table-dual-rotary" / "demos" / "xyzab-tdr-demo.ngc"
    if not demo.exists():
        pytest.skip("LinuxCNC's 5-axis demos absent")
    pins = {"x-rot-point": "12.5", "x-offset": "-3", "z-rot-point": "-40", "z-offset": "7"}
    text = "".join(ln for ln in demo.read_text().splitlines(keepends=True)
                   if ln.strip().lower() not in ("m428", "m429"))
    for pin, value in pins.items():
        text = text.replace(f"#<_hal[xyzab_tdr_kins.{pin}]>", value)
    assert "_hal[" not in text
    p = write(tmp_path, text.replace("G43 H2", "G49"), "xyzab-tdr-demo.ngc")
    prog = assert_like_rs274(p, "ab")
    assert np.abs(prog.moves["end_abc"][:, :2]).max() >= 180 and \
        np.abs(prog.moves["abc_offset"]).max() == 0.0     # (L20 A0 B0 at A = B = 0)


# -- the command -------------------------------------------------------------------------------
def test_canon_and_the_check_run_on_a_table_machine(tmp_path):
    from click.testing import CliRunner

    from orthoglide_cam.cli import main
    p = write(tmp_path, "G21 G90 G0 X0 Y0 Z0 A0 C0\nG1 A30 C90 F900\nM2\n")
    out = canon_cli(p, "--machine", SAMPLE)
    assert "STRAIGHT_FEED(0.000000, 0.000000, 0.000000, 30.000000, 0.000000, 90.000000)" in out
    res = CliRunner().invoke(main, [str(p), "--machine", str(SAMPLE), "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    header = next(tmp_path.glob("*.setpoints.csv")).read_text().splitlines()[0]
    assert header == "t,rho1,rho2,rho3,a,c,line"
