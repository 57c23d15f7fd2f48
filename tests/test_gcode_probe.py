"""G38.2-G38.5: the STRAIGHT_PROBE record, rs274's simulated result in #5061-#5070 and the rest
point, and LinuxCNC's errors with their line (compared with live rs274 when it is installed)."""
from __future__ import annotations

import math
import shutil
import subprocess

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.errors import GCodeError
from orthoglide_cam.gcode import interpret

from rs274_reference import run_locked

RS274 = shutil.which("rs274")

PARAMETERS = """G21 G90
G0 X0 Y0 Z10
F100
G38.2 Z-5
(DEBUG, #5061 #5062 #5063 #5064 #5070 #5420 #5421 #5422)
G1 Z[#5063 + 1]
G38.3 X5 Y5 Z0
(DEBUG, #5061 #5062 #5063 #5070 #5420 #5421 #5422)
G38.4 Z5
(DEBUG, #5061 #5062 #5063 #5070 #5420 #5421 #5422)
G38.5 Z7
(DEBUG, #5061 #5062 #5063 #5070)
M2
"""
# what rs274 -g prints for PARAMETERS (LinuxCNC 2.9): the trip is the target, #5070 = 0, and the
# tool rests 0.254 mm back from the target towards the start
PARAMETERS_RS274 = [
    "0.000000 0.000000 -5.000000 0.000000 0.000000 0.000000 0.000000 -4.746000",
    "5.000000 5.000000 0.000000 0.000000 4.843674 4.843674 -0.125061",
    "4.843674 4.843674 5.000000 0.000000 4.843674 4.843674 4.746000",
    "4.843674 4.843674 7.000000 0.000000",
]


def run(tmp_path, text):
    p = tmp_path / "p.ngc"
    p.write_text(text)
    return interpret(p)


def debug_texts(prog):
    return [" ".join(m.text.split()) for m in prog.messages if m.kind == "DEBUG"]


def test_probe_records_parameters_and_rest_point(tmp_path):
    prog = run(tmp_path, PARAMETERS)
    assert debug_texts(prog) == PARAMETERS_RS274
    probes = prog.motions[prog.motions["kind"] == canon.PROBE]
    assert probes["turns"].tolist() == [2, 3, 4, 5]
    assert probes["line"].tolist() == [4, 7, 9, 11]
    np.testing.assert_allclose(probes["end"][0], [0, 0, -5])
    assert probes["feed_mm_s"][0] == pytest.approx(100 / 60)
    # the move after a probe starts at the rest point, not at the target
    after = prog.motions[np.flatnonzero(prog.motions["kind"] == canon.PROBE)[0] + 1]
    np.testing.assert_allclose(after["start"], [0, 0, -4.746])


def test_inch_rest_point_is_a_hundredth_of_an_inch(tmp_path):
    prog = run(tmp_path, "G20 G0 Z1\nF10\nG38.2 Z-1\n(DEBUG, #5063 #5422)\nM2\n")
    assert debug_texts(prog) == ["-1.000000 -0.990000"]


def test_parameters_in_program_frame_with_offsets(tmp_path):
    """pcb2gcode's pattern: probe, set Z0 at the rest point with G10 L20, probe again."""
    prog = run(tmp_path, "G21 G0 X4 Y-3 Z2\nG38.2 Z-2 F60\nG10 L20 P0 Z0\nG38.2 Z-2\n"
                         "(DEBUG, #5063 #5422 #5223)\nM2\n")
    assert debug_texts(prog) == ["-2.000000 -1.746000 -1.746000"]


# rs274's canon layer keeps the last motion's printed position, moved only by G5x/G92 changes:
# after a rotation or a tool length offset change the rest point is backed off towards that
FRAME_CHANGES = {
    "rotation": ("G0 Z1\nG10 L2 P1 X3 R30\nF100\nG38.2 X2 Y1.5 Z-1\n(DEBUG, #5420 #5421 #5422)\nM2\n",
                 "1.772815 1.431845 -0.909126"),
    "tool_offset": ("G0 X1 Z10\nG43.1 Z2\nF100\nG38.2 X5 Z-5\n(DEBUG, #5420 #5421 #5422)\nM2\n",
                    "4.934554 0.000000 -4.754576"),
    "g92": ("G0 X1 Z10\nG92 X0 Z0\nF100\nG38.2 X5 Z-5\n(DEBUG, #5420 #5421 #5422)\nM2\n",
            "4.820395 0.000000 -4.820395"),
}


@pytest.mark.parametrize("name", sorted(FRAME_CHANGES))
def test_rest_point_after_frame_changes_as_rs274(tmp_path, name):
    text, expected = FRAME_CHANGES[name]
    assert debug_texts(run(tmp_path, text)) == [expected]
    if RS274:
        out = run_locked([RS274, "-g", str(tmp_path / "p.ngc")], capture_output=True, text=True,
                         timeout=60, stdin=subprocess.DEVNULL, cwd=tmp_path).stdout
        assert f'MESSAGE(" {expected}")' in out


@pytest.mark.parametrize("text,line,message", [
    ("G0 Z1\nF100\nG38.2 Z1\nM2\n", 3, "Start point too close to probe point"),
    ("G0 Z1\nF100\nG38.4 Z1\nM2\n", 3, "Start point too close to probe point"),
    ("G0 Z1\nG38.2 Z-1\nM2\n", 2, "Cannot probe with zero feed rate"),
    ("G0 Z1\nG93\nG38.2 Z-1 F2\nM2\n", 3, "Cannot probe with zero feed rate"),
    ("G0 Z1\nF100 G95\nG38.2 Z-1\nM2\n", 3, "Cannot probe with feed per rev mode"),
    ("G0 Z1\nF100\nG41.1 D2 G38.2 Z-1\nM2\n", 3, "Cannot probe with cutter radius comp on"),
    # compensation turned on before (live rs274: this error comes before the feed's and G93's)
    ("G0 Z1\nF100\nG41.1 D2 G1 X5\nG38.2 Z-1\nM2\n", 4, "Cannot probe with cutter radius comp on"),
    ("G0 Z1\nF100\nG41.1 D2 G1 X5\nG93\nG38.2 Z-1 F1\nM2\n", 5, "Cannot probe with cutter radius comp on"),
    ("G0 Z1\nF100\nG38.2\nM2\n", 3, "All axes missing with motion code"),
    ("G0 Z1\nF100\nG38.2 G53 Z-1\nM2\n", 3, "Must use G0 or G1 with G53"),
])
def test_linuxcnc_errors_with_their_line(tmp_path, text, line, message):
    with pytest.raises(GCodeError) as e:
        run(tmp_path, text)
    assert e.value.message == message and e.value.line == line
    if RS274:
        p = tmp_path / "p.ngc"
        out = run_locked([RS274, "-g", str(p)], capture_output=True, text=True, timeout=60,
                         stdin=subprocess.DEVNULL, cwd=tmp_path)
        said = out.stdout + out.stderr
        assert message.lower() in said.lower() and "PROGRAM_END" not in said


def test_no_error_variants_accept_a_move_that_does_not_move(tmp_path):
    prog = run(tmp_path, "G0 Z1\nF100\nG38.3 Z1\nG38.5 Z1\n(DEBUG, #5063 #5422)\nM2\n")
    assert debug_texts(prog) == ["1.000000 1.000000"]
    assert (prog.motions["kind"] == canon.PROBE).sum() == 2


@pytest.mark.skipif(RS274 is None, reason="rs274 not installed")
def test_parameters_match_live_rs274(tmp_path):
    p = tmp_path / "p.ngc"
    p.write_text(PARAMETERS)
    out = run_locked([RS274, "-g", str(p)], capture_output=True, text=True, timeout=60,
                     stdin=subprocess.DEVNULL, cwd=tmp_path).stdout
    said = [" ".join(ln.split('MESSAGE("')[1].rstrip('")').split()) for ln in out.splitlines()
            if "MESSAGE(" in ln]
    assert said == PARAMETERS_RS274


# -- end to end: a pcb2gcode autoleveling program through the command ------------------------------
MORE = __import__("pathlib").Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus" / "programs-more"
AL = "pcb2gcode__example_board_al_linuxcnc__front.ngc"


@pytest.mark.skipif(not (MORE / AL).exists(), reason="shared corpus absent")
def test_autoleveling_program_end_to_end(tmp_path):
    """``orthoglide-post FILE --json``: the 24 probes counted and planned as feeds to their
    targets; the verdict NOT OK for one reason only, PROBE_NOT_STREAMABLE (a stream cannot stop on
    the probe), beside the PROBE_RESULT_ASSUMED warning: no setpoint file; ``--force`` writes one,
    flagged in its header, with the probe moves streamed."""
    import csv
    import json

    from click.testing import CliRunner

    from orthoglide_cam.cli import main
    from orthoglide_cam.job import JobOptions, run_job
    from orthoglide_cam.machine import Machine

    prog = tmp_path / AL
    prog.write_bytes((MORE / AL).read_bytes())
    args = [str(prog), "--tool-table", str(MORE / "tools.tbl"), "--search-path", str(MORE),
            "--origin", "auto", "--no-sim", "--json", str(tmp_path / "r.json"), "-q"]
    r = CliRunner().invoke(main, args, catch_exceptions=False)
    assert r.exit_code == 1, r.output
    rep = json.loads((tmp_path / "r.json").read_text())
    assert not rep["ok"] and rep["motion"]["probes"] == 24 and rep["motion"]["planned"]
    probe = [f for f in rep["findings"] if f["code"] == "PROBE_RESULT_ASSUMED"]
    assert len(probe) == 1 and probe[0]["severity"] == "warning" and "24 time(s)" in probe[0]["message"]
    errors = [f for f in rep["findings"] if f["severity"] == "error"]
    assert [(f["code"], f["line"]) for f in errors] == [("PROBE_NOT_STREAMABLE", 56)]
    assert "--force" in errors[0]["message"]
    sp = tmp_path / (AL + ".setpoints.csv")
    assert not sp.exists()
    # forced: the probe lines (56: the reference probe, 32: the grid's, in a subroutine) are
    # streamed, and the header names the verdict
    r = CliRunner().invoke(main, [*args, "--force"], catch_exceptions=False)
    assert r.exit_code == 1, r.output
    head = sp.read_text().splitlines()[:4]
    assert any("PROBE_NOT_STREAMABLE" in h for h in head if h.startswith("#")), head
    with open(sp) as fh:
        lines = {int(row["line"]) for row in csv.DictReader(ln for ln in fh if not ln.startswith("#"))}
    assert {32, 56} <= lines
    # and planned as straight feeds at the probe feed to the programmed target
    res = run_job(prog, JobOptions(machine=Machine.default(), origin="auto", simulate=False,
                                   write_setpoints=False, tool_table=str(MORE / "tools.tbl"),
                                   search_path=(str(MORE),)))
    tp = res.plan.toolpath
    m = res.program.motions
    on_probe = m["kind"][tp.motion] == canon.PROBE
    assert len(np.unique(tp.motion[on_probe])) == 24
    assert not tp.rapid[on_probe].any()
    assert np.allclose(tp.feed_mm_s[on_probe], 2.362205 * 25.4 / 60)
    # the first probe move: one segment, stopped at both ends (never blended)
    first = int(np.flatnonzero(on_probe)[0])
    assert np.count_nonzero(tp.motion == tp.motion[first]) == 1
    assert tp.stop_after[first] and tp.stop_after[first - 1]
    from orthoglide_cam.path import frames
    rec = m[tp.motion[first]]
    gauge = frames.gauge_lengths(np.array([rec["tool"]]), res.machine.gauge_length)
    target = res.machine.to_machine((rec["end"] - rec["tool_offset"])[None, :], gauge)[0]
    end = tp.position(np.array([tp.s0[first + 1]]), np.array([first]))[0]
    assert np.allclose(end, target, atol=1e-6)


def test_reach_check_covers_the_probe_move_to_its_target(tmp_path):
    """The stream drives a probe move to its programmed target, so the reach check takes all of
    it: a probe whose target lies below the cube is OUT_OF_WORKSPACE, named as a probe."""
    from orthoglide_cam.checks import reach
    from orthoglide_cam.machine import Machine
    ok = run(tmp_path, "G21 G90\nG0 X0 Y0 Z10\nG38.3 Z-10 F100\nG0 Z10\nM2\n")
    assert reach.check(ok.motions, Machine.default()).inside
    far = run(tmp_path, "G21 G90\nG0 X0 Y0 Z10\nG38.3 Z-900 F100\nG0 Z10\nM2\n")
    r = reach.check(far.motions, Machine.default())
    assert not r.inside
    assert r.findings[0].code == "OUT_OF_WORKSPACE" and r.findings[0].line == 3
    assert "probe reaches" in r.findings[0].message


def test_probing_with_a_stated_stock_through_the_command(tmp_path):
    """``--stock`` box, ``--json``: the probe ends on the stock's top within the simulated tool's
    tolerance (``--tool-tolerance 0.01``; the JSON's stock.probes), the program cuts after it, and
    the verdict's only error is that a stream cannot probe (PROBE_NOT_STREAMABLE)."""
    import json

    from click.testing import CliRunner

    from orthoglide_cam.cli import main
    prog = tmp_path / "probe_then_cut.ngc"
    prog.write_text("G21 G90 G17\nT1 M6\nM3 S10000\nG0 X10 Y10 Z5\nG38.2 Z-10 F100\n"
                    "G0 Z5\nG1 Z-1 F200\nG1 X30\nG0 Z5\nM5\nM2\n")
    r = CliRunner().invoke(main, [str(prog), "--stock", "0,0,-20,40,40,0", "--tool", "1:flat:6",
                                  "--tool-tolerance", "0.01", "--check", "--json", str(tmp_path / "r.json"), "-q"],
                           catch_exceptions=False)
    assert r.exit_code == 1, r.output
    rep = json.loads((tmp_path / "r.json").read_text())
    assert [f["code"] for f in rep["findings"] if f["severity"] == "error"] == ["PROBE_NOT_STREAMABLE"]
    assert {f["code"] for f in rep["findings"]} >= {"PROBE_RESULT_ASSUMED"}
    assert not [f for f in rep["findings"] if f["code"] in ("PROBE_NO_CONTACT", "RAPID_INTO_STOCK")]
    probe, = rep["stock"]["probes"]
    assert (probe["line"], probe["code"], probe["tripped"], probe["problem"]) == (5, "G38.2", True, None)
    assert probe["target_mm"][2] == pytest.approx(-10.0)
    from orthoglide_cam.sim import probes
    assert probe["end_mm"][2] == pytest.approx(0.0, abs=0.01 + probes.PROBE_CONTACT_STEP_MM)
    # the slot after it removes its own 20 mm x 6 mm x 1 mm (and the plunge), nothing for the probe
    assert rep["stock"]["removed_volume_mm3"] == pytest.approx(20 * 6 * 1 + math.pi * 9 * 1, rel=0.02)
