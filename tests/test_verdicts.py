"""Verdicts that rest on facts (issue 12): CAMotics projects read as CAMotics reads them, tool
descriptions read from the comments CAM posts write, assumed tools and stock giving warnings
that say so, programs that select no tool, files that are not milling programs, and a findings
table in the README that lists every code the source can emit."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from orthoglide_cam import job
from orthoglide_cam.sim import stock, tooling
from orthoglide_cam.cli import main
from orthoglide_cam.sim.toolcomments import read_tool_comments

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / ".." / "shared" / "corpus"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def report(tmp_path, *args):
    out = tmp_path / "r.json"
    r = run(*args, "--json", out, "-q")
    return r, json.loads(out.read_text()) if out.exists() else None


def codes(rep, severity):
    return sorted({f["code"] for f in rep["findings"] if f["severity"] == severity})


# ------------------------------------------------------------------------ CAMotics projects
def test_inch_camotics_project_bounds_are_millimetres_and_tools_in_their_own_units(tmp_path):
    # an inch project (units only sets CAMotics' display): a 71 mm ring stays 71 mm, not 1.8 m
    project = tmp_path / "ring.camotics.json"
    project.write_text(json.dumps({
        "units": "imperial",
        "tools": {"1": {"shape": "cylindrical", "diameter": 0.125, "length": 1},      # project's inches
                  "2": {"units": "metric", "shape": "ballnose", "diameter": 6, "length": 20}},
        "workpiece": {"automatic": False, "margin": 5,
                      "bounds": {"min": [-35.5, -35.5, -6.35], "max": [35.5, 35.5, 0]}}}))
    s = stock.stock_from_camotics(project)
    assert s.box_mm.tolist() == [-35.5, -35.5, -6.35, 35.5, 35.5, 0.0] and not s.assumed
    tools = tooling.tools_from_camotics(project)
    assert tools[1].diameter_mm == pytest.approx(3.175) and tools[1].flute_length_mm == pytest.approx(25.4)
    assert tools[2].diameter_mm == 6.0


def _write(path, text):
    path.write_text(text)
    return path


def test_automatic_workpiece_follows_camotics_rule(tmp_path):
    # CAMotics' Workpiece::update: the cutting moves' sweep boxes (tool radius sideways), top at
    # Z0, at least 2 mm thick, widened by margin % of its size on every side but the top; an inch
    # program (G20) and an inch project whose stored bounds are stale and must not be read
    prog = _write(tmp_path / "part.nc", "G20 G90\nT1 M6\nM3 S10000\nG0 X0 Y0 Z0.2\n"
                                          "G1 Z-0.02 F10\nG1 X2 Y1\nG0 Z0.2\nM2\n")
    (tmp_path / "part.camotics.json").write_text(json.dumps({
        "units": "imperial", "tools": {"1": {"shape": "cylindrical", "diameter": 0.25, "length": 1}},
        "workpiece": {"automatic": True, "margin": 10,
                      "bounds": {"min": [-999, -999, -999], "max": [999, 999, 0]}}}))
    opts = job.JobOptions()
    tools = tooling.known_tools(opts.machine, prog, opts.tools, opts.tool_table)[0]
    motions = job.interpret(prog, opts, tools).motions
    s = stock.stock_from_camotics(tmp_path / "part.camotics.json", motions, tools)
    r = 0.125 * 25.4
    lo = np.array([-r, -r, -0.02 * 25.4])          # from the plunge and the cut, radius sideways
    hi = np.array([2 * 25.4 + r, 25.4 + r, 0.0])   # the feed from Z0.2 down reaches above Z0: top Z0
    lo[2] -= 2.0                                   # 0.508 mm thick: 2 mm more below
    m = (hi - lo) * 0.10
    expect = np.concatenate([lo - m, hi + [m[0], m[1], 0]])
    assert s.box_mm == pytest.approx(expect, abs=1e-9)
    assert "automatic" in s.source and s.assumed


@pytest.mark.skipif(not (CORPUS / "programs" / "slant_test.camotics.json").exists(), reason="corpus absent")
def test_automatic_workpiece_matches_the_bounds_camotics_wrote():
    # slant_test.camotics.json is automatic (margin 1 %); CAMotics stored the bounds it computed
    prog = CORPUS / "programs" / "slant_test.nc"
    project = CORPUS / "programs" / "slant_test.camotics.json"
    opts = job.JobOptions()
    tools = tooling.known_tools(opts.machine, prog, opts.tools, opts.tool_table)[0]
    motions = job.interpret(prog, opts, tools).motions
    tools = tooling.with_assumed_tools(tools, motions, [])
    b = json.loads(project.read_text())["workpiece"]["bounds"]
    assert stock.stock_from_camotics(project, motions, tools).box_mm == \
        pytest.approx(b["min"] + b["max"], abs=1e-6)


# --------------------------------------------------------------- tool descriptions in comments
# each as the post writes it (real files: the corpus, Fusion posts' output, Carvera's docs, ...)
STYLES = {
    "fusion": ("%\n(1001)\n(T12 D=1.4 CR=0 - ZMIN=-1 - flat end mill)\nG90 G94\nG17\nG21\n"
               "(2D Contour1)\nT12 M6\n", {12: ("flat", 1.4)}, "Fusion 360 / HSM"),
    "fusion-ball": ("(T2  D=6. CR=3. - ZMIN=-5. - ball end mill)\n(T3  D=12. CR=0. TAPER=45deg - ZMIN=-1. "
                    "- chamfer mill)\nG21\nT2 M6\n", {2: ("ball", 6.0), 3: ("vee", 12.0)}, "Fusion 360 / HSM"),
    "cambam": ("( Made using CamBam - http://www.cambam.co.uk )\n( TNG_Communicator_3thick.stl 10/15/2012 )\n"
               "( T0 : 3.175 )\nG21 G90 G64 G40\nG0 Z3.0\n( T0 : 3.175 )\nT0 M6\n", {0: ("flat", 3.175)},
               "CamBam"),
    "cambam-inch": ("N1 ( Made using CamBam - http://www.cambam.co.uk )\nN3 ( T1 : 0.04 )\nN4 G20 G90 G64 G40\n"
                    "N6 ( T1 : 0.04 )\nN7 T1 M6\n", {1: ("flat", 1.016)}, "CamBam"),
    "apt": ("%\n(TOOL/MILL,0.1,0.05,0.000,0)\n(FILENAME: )\n()\nG21\nG90\nG0X0.000Y0.000Z10.000\n"
            "(TOOL/MILL,1.5875,0,1.0000,0.0)\nM6 T112\nM3 S10000\n", {112: ("flat", 1.5875)}, "APT TOOL/MILL"),
    "vectric": ("( Material Size)\n( X= 200.0, Y= 100.0, Z= 19.05)\n(T2 = End Mill {0.5 inches})\nT2 M06\n"
                "(Tool: End Mill {0.5 inches})\nG43 H2 Z44.4754\nM03 S18000\n", {2: ("flat", 12.7)}, "Vectric"),
    "vectric-numberless": ("N100G00G20G17G90G40G49G80\nN120T5M06\nN130 (Tool: Ball Nose {0.2500 inch})\n"
                           "N140G00G43Z2.0000H5\n", {5: ("ball", 6.35)}, "Vectric"),
    "vectric-vbit": ("N220 ()\nN230 (Change to tool V-Bit {60 deg 1/2\"})\nN240 T3 M06\n",
                     {3: ("vee", 12.7)}, "Vectric"),
    "estlcam": ("(Project 100)\n(Created by Estlcam version 11 build 11.245)\n(Machining time about 00:00:08 hours)\n\n"
                "(Required tools:)\n(End mill 3mm)\nG21\nG90\nG94\nM03 S24000\nG00 Z5.0000\n",
                {0: ("flat", 3.0)}, "Estlcam"),
    "estlcam-change": ("(Required tools:)\n(End mill 3mm)\n(Ball nose 2mm)\nG21\nM05\nT2 M06 (Change tool: Ball nose 2mm)\n",
                       {2: ("ball", 2.0)}, "Estlcam"),
    "freecad": ("(Exported by FreeCAD)\n(Post Processor: mach3_mach4_post)\n(begin preamble)\nG17 G54 G40 G49 G80 G90\n"
                "G21\n(begin operation: TC: 3.175mm Endmill)\n(machine: mach3_4, mm/min)\n(TC: 3.175mm Endmill)\n"
                "M5\nM6 T2 \nG43 H2\n", {2: ("flat", 3.175)}, "FreeCAD"),
    "sheetcam": ("(Filename: part.tap)\n(Post processor: Mach3 mill.scpost)\nG21 (Units: Metric)\nG53 G90 G91.1 G40\n"
                 "(Part: part)\n(Operation: Inside Offset, Layer 0, T1: 6mm end mill, 3 mm Deep)\nM06 T1 (6mm end mill)\n",
                 {1: ("flat", 6.0)}, "SheetCam"),
    "pcb2gcode": ("G94 ( Millimeters per minute feed rate. )\nG21 ( Units == Millimeters. )\n"
                  "G00 Z10.00000 (Retract to tool change height)\nT9\nM5      (Spindle stop.)\nG04 P1.00000\n"
                  "(MSG, Change tool bit to drill size 0.4mm)\nM6      (Tool change.)\nM0\nG81 R1 Z-2 X1 Y1 F100\n"
                  "G00 Z15.00000 (Retract to tool change height)\nT1\nM5      (Spindle stop.)\n"
                  "(MSG, Change tool bit to mill diameter 0.20000in)\nM6      (Tool change.)\n",
                  {9: ("drill", 0.4), 1: ("flat", 5.08)}, "pcb2gcode"),
}


@pytest.mark.parametrize("name", sorted(STYLES))
def test_tool_descriptions_read_from_each_post_style(name):
    text, expect, style = STYLES[name]
    got = read_tool_comments(text)
    assert {n: (t.shape, pytest.approx(t.diameter_mm)) for n, t in got.items()} == expect
    assert {t.style for t in got.values()} == {style}


def test_fusion_chamfer_taper_is_the_half_angle_and_apt_gives_the_flute_length():
    chamfer = read_tool_comments(STYLES["fusion-ball"][0])[3]
    assert chamfer.tip_angle_deg == 90.0
    apt = read_tool_comments("G21\n(TOOL/MILL,6.35, 3.175, 19.05, 0.00)\nT201 M6\n")[201]
    assert (apt.shape, apt.flute_length_mm) == ("ball", pytest.approx(19.05))


PROGRAM = ("(T1 D=3. CR=0. - ZMIN=-2. - flat end mill)\nG21 G90\nT1 M6\nM3 S10000\nG0 X0 Y0 Z5\n"
           "G1 Z-2 F100\nG1 X20 F300\nG0 Z5\nM2\n")


def test_tool_sources_and_precedence(tmp_path):
    prog = _write(tmp_path / "p.nc", PROGRAM)
    r, rep = report(tmp_path, prog, "--check")
    t1 = rep["tools"]["1"]
    assert (t1["shape"], t1["diameter_mm"], t1["source"], t1["line"], t1["style"]) == \
        ("flat", 3.0, "program comment", 1, "Fusion 360 / HSM")
    assert "flute length" in t1["assumed"] and "TOOL_ASSUMED" not in codes(rep, "warning")
    assert "tools: T1 3 mm flat (program comment line 1 (Fusion 360 / HSM)" in run(prog, "--check", "--no-sim").output
    # an explicit --tool wins over the comment
    r, rep = report(tmp_path, prog, "--check", "--no-sim", "--tool", "1:ball:4")
    assert (rep["tools"]["1"]["shape"], rep["tools"]["1"]["source"]) == ("ball", "--tool")


# ------------------------------------------------------- assumptions give warnings, never errors
DEEP = "G21 G90\nM3 S10000\nG0 X0 Y0 Z5\nG1 Z-40 F100\nG1 X20 F300\nG0 Z5\nM2\n"


def test_holder_collision_on_an_assumed_tool_is_a_warning(tmp_path):
    prog = _write(tmp_path / "deep.nc", DEEP)       # never selects a tool, 40 mm deep in a stated box
    r, rep = report(tmp_path, prog, "--check", "--stock", "-20,-20,-50,40,20,0")
    assert r.exit_code == 0, r.output
    holder = [f for f in rep["findings"] if f["code"] == "HOLDER_COLLISION"]
    assert holder and all(f["severity"] == "warning" and "rests on an assumed tool T0" in f["message"]
                          for f in holder)
    assert rep["tools"]["0"]["source"] == "assumed"
    # a --tool states shape and diameter, not the flute length: still a warning, saying why
    r, rep = report(tmp_path, prog, "--check", "--stock", "-20,-20,-50,40,20,0", "--tool", "0:flat:6")
    holder = [f for f in rep["findings"] if f["code"] == "HOLDER_COLLISION"]
    assert r.exit_code == 0 and holder and "assumed flute length" in holder[0]["message"]
    # a machine file that states the flute length makes it a fact: an error
    machine = _write(tmp_path / "m.toml", "[[tools]]\nnumber = 0\nshape = \"flat\"\ndiameter_mm = 6.0\n"
                                          "flute_length_mm = 20.0\n")
    r, rep = report(tmp_path, prog, "--check", "--stock", "-20,-20,-50,40,20,0", "--machine", machine)
    assert r.exit_code == 1 and "HOLDER_COLLISION" in codes(rep, "error")


def test_auto_stock_margin_alone_is_no_stock_outside_cube_error(tmp_path):
    # the path runs to 2 mm inside the cube's +X face (cube centre origin, 200 mm cube); the
    # guessed box's 5 mm margin and the tool radius stick out: a warning that says so
    prog = _write(tmp_path / "edge.nc", "G21 G90\nT1 M6\nM3 S10000\nG0 X60 Y0 Z5\nG1 Z-2 F100\n"
                                          "G1 X98 F300\nG0 Z5\nM2\n")
    r, rep = report(tmp_path, prog, "--check", "--no-sim", "--tool", "1:flat:3")
    fit = [f for f in rep["findings"] if f["code"] == "STOCK_OUTSIDE_CUBE"]
    assert r.exit_code == 0, r.output
    assert fit and fit[0]["severity"] == "warning" and "guessed stock" in fit[0]["message"]
    # the same box stated by the user, program zero stated too: a fact, an error
    from orthoglide_cam.machine import Machine
    centre = ",".join(f"{v:.6f}" for v in Machine.default().cube_centre)
    r, rep = report(tmp_path, prog, "--check", "--no-sim", "--tool", "1:flat:3", "--stock", "55,-5,-7,104,5,0",
                    "--origin", centre)
    assert r.exit_code == 1 and "STOCK_OUTSIDE_CUBE" in codes(rep, "error")
    # program zero not stated: the stated stock is placed where it fits, and the warning says so
    r, rep = report(tmp_path, prog, "--check", "--no-sim", "--tool", "1:flat:3", "--stock", "55,-5,-7,104,5,0")
    assert r.exit_code == 0 and codes(rep, "warning") == ["ORIGIN_ASSUMED"]


def test_program_selecting_no_tool_is_checked_with_a_machine_tool_table(tmp_path):
    prog = _write(tmp_path / "t0.nc", "G21 G90\nG0 X0 Y0 Z5\nM3 S10000\nG1 Z-1 F100\nG1 X10\nG0 Z5\nM2\n")
    machine = _write(tmp_path / "m.toml", "[[tools]]\nnumber = 1\nshape = \"flat\"\ndiameter_mm = 3\n"
                                          "[[tools]]\nnumber = 2\nshape = \"ball\"\ndiameter_mm = 6\n")
    r, rep = report(tmp_path, prog, "--check", "--machine", machine)
    assert r.exit_code == 0, r.output
    assert any(f["code"] == "TOOL_ASSUMED" and "never selects a tool (T0)" in f["message"]
               for f in rep["findings"])
    # nor is a program refused that selects a tool the machine file does not describe
    prog3 = _write(tmp_path / "t3.nc", "G21 G90\nT3 M6\nG0 X0 Y0 Z5\nM3 S10000\nG1 Z-1 F100\nG1 X10\nG0 Z5\nM2\n")
    r = run(prog3, "--check", "--no-sim", "--machine", machine, "-q")
    assert r.exit_code == 0, r.output


# ------------------------------------------------------------------ files that are not programs
def test_3d_printer_gcode_is_named_as_such(tmp_path):
    prog = _write(tmp_path / "print.gcode", "; generated by a slicer\nM140 S60\nM104 S200\nG28\nM190 S60\n"
                                              "M109 S200\nG21\nG90\nG92 E0\nG1 X10 Y10 Z0.2 E1.5 F1200\n")
    r = run(prog, "--check", "--no-sim")
    assert r.exit_code == 2
    assert "print.gcode is a 3D printer's G-code, not a milling program" in r.output
    assert "M140 bed temperature at line 2" in r.output and "extruder E words from line 9" in r.output
    assert re.search(r"print\.gcode:\d+: error: ", r.output)


@pytest.mark.skipif(not (CORPUS / "programs-more" / "cncjs__octocat.gcode").exists(), reason="corpus absent")
def test_corpus_3d_printer_file_is_named_as_such():
    r = run(CORPUS / "programs-more" / "cncjs__octocat.gcode", "--check", "--no-sim")
    assert r.exit_code == 2 and "cncjs__octocat.gcode:2: error: E word with no g code that uses it: " \
        "cncjs__octocat.gcode is a 3D printer's G-code" in r.output


# ------------------------------------------------------------------------- the findings table
def emitted_codes() -> set[str]:
    found = set()
    for p in (ROOT / "orthoglide_cam").rglob("*.py"):
        text = p.read_text()
        found |= set(re.findall(r"Finding\(\s*\w+\s*,\s*\"([A-Z][A-Z_]+)\"", text))
        found |= set(re.findall(r"\badd\(\s*\"([A-Z][A-Z_]+)\"", text))
    return found


def readme_findings_table() -> dict[str, str]:
    text = (ROOT / "docs" / "reference.md").read_text()
    section = text.split("### Findings", 1)[1].split("\n### ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and len(cells) >= 4 and cells[0].startswith("`"):
            for code in re.findall(r"`([A-Z_]+)`", cells[0]):
                rows[code] = cells[3]
    return rows


def test_readme_findings_table_lists_every_code_the_source_can_emit():
    emitted = emitted_codes()
    assert {"OUT_OF_WORKSPACE", "HOLDER_COLLISION", "DESIGN_GOUGE", "DESIGN_EXCESS",
            "TOOL_ASSUMED", "NOT_PLANNED"} <= emitted        # the scan finds them
    table = readme_findings_table()
    assert sorted(emitted - set(table)) == []
    assert all(table[c] for c in emitted)                     # each says what it rests on


def test_length_offset_without_a_tool_table_is_assumed_zero_and_said(tmp_path):
    # LinuxCNC reads G43 H1 from its tool table; without one we take 0 mm and say so, not exit 2
    prog = _write(tmp_path / "g43.nc", "G21 G90\nT1 M6\nG43 H1\nG0 X0 Y0 Z5\nM3 S1000\nG1 Z-1 F100\nG0 Z5\nM2\n")
    r, rep = report(tmp_path, prog, "--check", "--no-sim")
    assert r.exit_code == 0, r.output
    assert [(f["line"], f["severity"]) for f in rep["findings"] if f["code"] == "TOOL_OFFSET_ASSUMED"] == \
        [(3, "warning")]
    tbl = _write(tmp_path / "t.tbl", "T1 P1 D3 Z10\n")
    r, rep = report(tmp_path, prog, "--check", "--no-sim", "--tool-table", tbl)
    assert "TOOL_OFFSET_ASSUMED" not in {f["code"] for f in rep["findings"]}


def test_cutter_compensation_needs_a_known_diameter(tmp_path):
    # G41 D1 offsets by the tool's radius: with tool 1 only named by a T word its diameter is
    # unknown, so the program is refused at the G41 line, not compensated with a made-up radius
    prog = _write(tmp_path / "comp.nc", "G21 G90\nT1 M6\nM3 S1000\nG0 X0 Y-10 Z1\nG41 D1\n"
                  "G1 X0 Y0 F100\nG1 X20\nG1 Y20\nG1 X0\nG1 Y0\nG40\nG0 X0 Y-10\nM2\n")
    r, rep = report(tmp_path, prog, "--check", "--no-sim")
    assert r.exit_code == 2, r.output
    assert "comp.nc:5:" in r.output and "G41 D1: the diameter of tool 1 is unknown" in r.output
    r, rep = report(tmp_path, prog, "--check", "--no-sim", "--tool", "1:flat:6")
    assert r.exit_code == 0, r.output
