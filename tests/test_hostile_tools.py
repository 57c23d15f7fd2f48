"""Issue #29 A2 and A5: a tool is what the machine can hold, and a tool taken for another is said.

- A2: tool sizes outside a sane range for the machine (a diameter within [0.01 mm, the cube's
  side], flutes, stick-out and holder no longer than twice the side) are input errors, exit 2,
  naming the option or the file: a 1e7 mm end mill, a 1e8 mm CAMotics length, a 1e10 mm flute
  length in a machine file or a 1e-300 mm diameter were simulated (removing nothing) and OK.
- A5: a program that changes to T0 itself (``T0 M6``: an empty spindle in LinuxCNC) and cuts,
  with only T1 described, is simulated as T1 with a TOOL_ASSUMED warning, and what rests on it is
  a warning; likewise a program cutting with a number nobody described.
"""
from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from orthoglide_cam.cli import main
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import Machine, Tool, check_tool_size
from orthoglide_cam.errors import OrthoglideError

PROGRAM = "G21 G90\nT1 M6\nM3 S10000\nG0 X0 Y0 Z5\nG1 Z-1 F100\nG1 X10\nG0 Z5\nM5\nM2\n"


def command(tmp_path, *args, program=PROGRAM, name="p.nc", files=None):
    (tmp_path / name).write_text(program)
    for fname, text in (files or {}).items():
        (tmp_path / fname).write_text(text)
    import os
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        r = CliRunner().invoke(main, [name, "--check", "--origin", "0,0,0", *args])
    finally:
        os.chdir(cwd)
    return r


def refused(r, *words):
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1, r.output
    for w in words:
        assert w in r.output, (w, r.output)


# ------------------------------------------------------------------------ A2: tool sizes
@pytest.mark.parametrize("spec,words", [
    ("1:flat:1e7", ("--tool 1:flat:1e7", "diameter 1e+07 mm is outside [0.01, 200] mm")),
    ("1:flat:250", ("--tool 1:flat:250", "diameter 250 mm is outside [0.01, 200] mm")),
    ("1:ball:1e-300", ("--tool 1:ball:1e-300", "diameter 1e-300 mm is outside")),
    ("2:vee:0.005:60", ("--tool 2:vee:0.005:60", "diameter 0.005 mm is outside")),
])
def test_a_tool_option_the_machine_cannot_hold_is_refused(tmp_path, spec, words):
    refused(command(tmp_path, "--tool", spec, "--stock", "-10,-10,-5,20,10,0"), *words)


def test_tools_at_the_bounds_are_taken(tmp_path):
    for spec in ("1:flat:200", "1:flat:0.01"):
        r = command(tmp_path, "--tool", spec, "--stock", "-10,-10,-5,20,10,0", "--no-sim")
        assert r.exit_code in (0, 1), r.output


@pytest.mark.parametrize("tool,words", [
    ({"shape": "cylindrical", "diameter": 6, "length": 1e8}, ("p.camotics.json", "tool 1", "flute_length_mm")),
    ({"shape": "cylindrical", "diameter": 6, "length": 500}, ("p.camotics.json: error: tool 1: flute_length_mm 500 mm "
                                                             "is outside [0.01, 400] mm",)),
    ({"shape": "ballnose", "diameter": 1e-300, "length": 10}, ("p.camotics.json: error: tool 1: diameter 1e-300 mm",)),
    ({"shape": "cylindrical", "diameter": 20, "length": 5, "units": "imperial"},
     ("p.camotics.json: error: tool 1: diameter 508 mm is outside [0.01, 200] mm",)),
])
def test_a_camotics_tool_the_machine_cannot_hold_is_refused(tmp_path, tool, words):
    project = {"tools": {"1": tool}, "workpiece": {"automatic": False, "bounds": {"min": [-10, -10, -5],
                                                                                   "max": [20, 10, 0]}}}
    refused(command(tmp_path, files={"p.camotics.json": json.dumps(project)}), *words)


@pytest.mark.parametrize("tool,words", [
    ('number = 1\nshape = "flat"\ndiameter_mm = 6\nflute_length_mm = 1e10\n', ("m.toml", "tools[0] (T1)", "flute_length_mm")),
    ('number = 1\nshape = "flat"\ndiameter_mm = 6\nflute_length_mm = 401\n',
     ("m.toml: error: tools[0] (T1): flute_length_mm 401 mm is outside [0.01, 400] mm",)),
    ('number = 1\ndiameter_mm = 1e-300\n', ("m.toml: error: tools[0] (T1): diameter 1e-300 mm is outside",)),
    ('number = 1\ndiameter_mm = 6\nholder_diameter_mm = 40\nholder_length_mm = 900\n',
     ("m.toml: error: tools[0] (T1): holder_length_mm 900 mm",)),
])
def test_a_machine_file_tool_the_machine_cannot_hold_is_refused(tmp_path, tool, words):
    refused(command(tmp_path, "--machine", "m.toml", files={"m.toml": "[[tools]]\n" + tool}), *words)


def test_a_tool_table_row_the_machine_cannot_hold_is_refused(tmp_path):
    refused(command(tmp_path, "--tool-table", "t.tbl", files={"t.tbl": "T1 P1 D3 Z0\nT2 P2 D300\n"}),
            "t.tbl", "T2: diameter 300 mm is outside [0.01, 200] mm")


@pytest.mark.parametrize("z,shown", [("1e300", "1e+300"), ("-500", "-500"), ("401", "401")])
def test_a_tool_table_length_offset_the_machine_cannot_hold_is_refused(tmp_path, z, shown):
    # a length offset is a tool size too: Z1e300 swallowed every move (tool speed 0 % of F, OK)
    refused(command(tmp_path, "--tool-table", "t.tbl", files={"t.tbl": f"T1 P1 D3 Z{z}\n"}),
            "t.tbl:1", f"T1: length offset Z {shown} mm is outside [-400, 400] mm")


def test_a_tool_table_length_offset_within_the_machine_is_taken(tmp_path):
    r = command(tmp_path, "--tool-table", "t.tbl", files={"t.tbl": "T1 P1 D3 Z400\nT2 P2 D3 Z-25.5\n"})
    assert r.exit_code in (0, 1) and "length offset" not in r.output, r.output


def test_the_range_follows_the_machines_cube(tmp_path):
    """Relative to the cube: a 300 mm cutter on a 400 mm cube is a tool; on the default 200 mm
    cube it is not (above). ``check_tool_size`` says the same of a Tool."""
    m = Machine.from_dict({"design": {"cube_side_mm": 400.0}})
    span = m.cube_max - m.cube_min
    assert check_tool_size(Tool(1, "flat", 300.0, flute_length_mm=700.0), span).diameter_mm == 300.0
    with pytest.raises(OrthoglideError, match="flute_length_mm 900 mm is outside"):
        check_tool_size(Tool(1, "flat", 300.0, flute_length_mm=900.0), span)
    small = Machine.default()
    with pytest.raises(OrthoglideError, match="diameter 300 mm"):
        check_tool_size(Tool(1, "flat", 300.0), small.cube_max - small.cube_min)


def test_a_comment_tool_of_absurd_size_stays_undescribed(tmp_path):
    """A post's comment read as a 5000 mm tool is a misreading: the tool is assumed, said so."""
    r = command(tmp_path, "--stock", "-10,-10,-5,20,10,0", program="(T1 D=5000. CR=0. - flat end mill)\n" + PROGRAM)
    assert r.exit_code in (0, 1) and "TOOL_ASSUMED" in r.output, r.output


# -------------------------------------------------------------- A5: the tool taken for T0
def job(tmp_path, program, *tools, name="p.nc", stock="-10,-10,-5,20,10,0"):
    p = tmp_path / name
    p.write_text(program)
    return run_job(p, JobOptions(tools=tools, stock=stock, origin=(0.0, 0.0, 0.0), write_setpoints=False,
                                 jerk_limit=False))


CRASH = "G0 X0 Y0 Z5\nG0 Z-1\nG1 X10 F100\nG0 Z5\nM5\nM2\n"


@pytest.mark.parametrize("change", ["T0 M6", "M61 Q0"])
def test_changing_to_t0_and_cutting_with_only_t1_described_is_said_and_rests_on_it(tmp_path, change):
    res = job(tmp_path, f"G21 G90\n{change}\nM3 S10000\n" + CRASH, "1:flat:6")
    assumed = [f for f in res.findings if f.code == "TOOL_ASSUMED"]
    assert [(f.severity, f.line) for f in assumed] == [("warning", 2)]
    assert "changes to T0 here (no tool in LinuxCNC" in assumed[0].message
    assert "simulated as the only tool known, T1 (flat 6 mm)" in assumed[0].message
    crash = [f for f in res.findings if f.code == "RAPID_INTO_STOCK"]
    assert [f.severity for f in crash] == ["warning"]
    assert "T0's assumed shape and diameter (from --tool; that T0 is T1)" in crash[0].message
    assert {"shape", "diameter", "that T0 is T1"} <= set(res.tool_sources[0].assumed)


def test_a_program_that_never_selects_a_tool_takes_the_only_one_as_before(tmp_path):
    """No T word at all: the machinist loads the one tool described for it; no warning, and its
    crash stays an error."""
    res = job(tmp_path, "G21 G90\nM3 S10000\n" + CRASH, "1:flat:6")
    assert [f.code for f in res.findings if f.code == "TOOL_ASSUMED"] == []
    assert [f.severity for f in res.findings if f.code == "RAPID_INTO_STOCK"] == ["error"]


def test_cutting_with_an_undescribed_number_rests_on_the_only_tool_known(tmp_path):
    res = job(tmp_path, "G21 G90\nT5 M6\nM3 S10000\n" + CRASH, "1:flat:6")
    assert [f.severity for f in res.findings if f.code == "TOOL_ASSUMED"] == ["warning"]
    assert [f.severity for f in res.findings if f.code == "RAPID_INTO_STOCK"] == ["warning"]


def test_t0_with_two_tools_described_is_named_as_the_programs_change(tmp_path):
    res = job(tmp_path, "G21 G90\nT0 M6\nM3 S10000\n" + CRASH, "1:flat:6", "2:flat:3")
    assumed = [f for f in res.findings if f.code == "TOOL_ASSUMED"]
    assert [(f.line, "changes to T0 here" in f.message) for f in assumed] == [(2, True)]
    assert [f.severity for f in res.findings if f.code == "RAPID_INTO_STOCK"] == ["warning"]
