"""Issue #29 A1, A3, A6: the moment checks judge contact by facts of the geometry, not of the tool's
size or of what was assumed about it.

- A1: the contact threshold is one absolute volume (``moments.CONTACT_MM3``): a big cutter's
  crash is no smaller a crash (it grew with tolerance x pi r^2: a 50 mm end mill rapiding through
  75 mm^3 of a rib was OK), and grazing what the same tool cut is still no contact.
- A3: a tool whose shape is assumed but whose diameter is known (a .tbl's, a machine-file tool
  without ``shape``) crashes when its tip goes into the stated stock at rapid, whatever its shape.
- A6: PLUNGE_FLAT judges a descent by the depth of new material under the end face, and says it
  once per tool with counts, the deepest cases and the first lines.
"""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import Machine, Tool
from orthoglide_cam.sim import moments, simulation
from orthoglide_cam.sim import stock as st
from orthoglide_cam.sim.tooling import ToolSource

from conftest import join, path_moves, sim
from table_moves import Moves, table_machine

ROOT = Path(__file__).resolve().parents[1]


def run(tmp_path, text, *tools, stock, name="p.nc", **opts):
    p = tmp_path / name
    p.write_text(text)
    return run_job(p, JobOptions(tools=tools, stock=stock, origin=(0.0, 0.0, 0.0), write_setpoints=False,
                                 jerk_limit=False, **opts))


def found(res, severity=None):
    return [(f.severity, f.code, f.line) for f in res.findings
            if f.code in moments.MOMENT_CODES and (severity is None or f.severity == severity)]


# ------------------------------------------------------------------ A1: an absolute threshold
def test_contact_threshold_is_one_volume_for_every_tool():
    assert moments.CONTACT_MM3 == 0.01
    assert not hasattr(moments, "contact_threshold_mm3")


RIB = "-0.75,-30,-20,0.75,30,0"


def test_a_big_cutter_rapiding_through_a_thin_rib_is_a_crash(tmp_path):
    """The issue's case: 75 mm^3 met by a 50 mm end mill (its old threshold was 122 mm^3)."""
    res = run(tmp_path, "G21 G90\nT1 M6\nM3 S10000\nG0 X0 Y0 Z5\nG0 Z-1\nG0 Z5\nM5\nM2\n", "1:flat:50",
              stock=RIB)
    assert found(res) == [("error", "RAPID_INTO_STOCK", 5)]
    assert "75.000 mm^3" in res.findings[0].message


@pytest.mark.parametrize("diameter", [10.0, 50.0, 100.0, 200.0])
def test_a_rapid_dipping_into_a_block_is_a_crash_whatever_the_cutter(tmp_path, diameter):
    """A rapid down 0.2 mm into a 60 x 60 block: 720 mm^3 met for any cutter at least as wide;
    the 200 mm cutter is the issue's (its old threshold was 3927 mm^3)."""
    res = run(tmp_path, "G21 G90\nT1 M6\nM3 S10000\nG0 X0 Y0 Z5\nG0 Z-0.2\nG0 Z5\nM5\nM2\n",
              f"1:flat:{diameter:g}", stock="-30,-30,-20,30,30,0")
    assert found(res) == [("error", "RAPID_INTO_STOCK", 5)]


def test_a_big_cutter_through_a_rib_with_the_spindle_off_is_an_error(tmp_path):
    res = run(tmp_path, "G21 G90\nT1 M6\nG0 X-40 Y0 Z-1\nG1 X40 F500\nG0 Z5\nM2\n", "1:flat:50",
              stock="-1,-30,-20,1,30,0")
    assert found(res) == [("error", "SPINDLE_OFF_CUT", 4)]


def test_a_small_contact_of_a_small_tool_is_still_one():
    """0.13 mm^3 (a 1 mm end mill 0.17 mm into the stock at rapid) is a crash, as before."""
    tool = Tool(1, "flat", 1.0, flute_length_mm=5.0)
    r = sim(path_moves([[10, 10, 5], [10, 10, -0.17], [10, 10, 5]], kind=canon.RAPID), tool=tool)
    assert [(f.code, f.line) for f in r.findings] == [("RAPID_INTO_STOCK", 1)]


@pytest.mark.parametrize("diameter", [6.0, 50.0])
def test_grazing_what_the_tool_cut_and_the_stock_faces_is_no_contact(diameter):
    """At the simulation's default tolerance for the tool: back through a diagonal slot the same
    tool cut, along it at its floor, and past the stock's side face at one radius, all at depth:
    the enclosing polygon adds nothing there (its flats face +-x and +-y, its bottom is the tip's
    plane), so no contact however big the cutter."""
    r = diameter / 2
    tool = Tool(1, "flat", diameter, flute_length_mm=30.0)
    box = [0.0, 0.0, -20.0, 200.0, 120.0, 0.0]
    slot = path_moves([[20, 20, 5], [20, 20, -4], [150, 90, -4], [150, 90, 5]])
    back = path_moves([[150, 90, 5], [150, 90, -4], [20, 20, -4], [20, 20, -2], [150, 90, -2.0]], kind=canon.RAPID)
    side = path_moves([[-r, -10, -6], [-r, 120 + r, -6], [210, 120 + r, -6]], kind=canon.RAPID)
    res = sim(join(slot, back, side), tool=tool, box=box, tool_tolerance_mm=None, workers=1)
    assert [f.code for f in res.findings if f.code != "PLUNGE_FLAT"] == []


# --------------------------------------------------------- A3: the tip decides, not the shape
TBL_SOURCE = ToolSource("tools.tbl", assumed=("shape", "flute length", "holder"))


def sim_sourced(m, source, tool=Tool(1, "flat", 6.0, flute_length_mm=24.0), box=(0.0, 0.0, -10.0, 60.0, 40.0, 0.0),
                machine=None):
    return simulation.simulate(m, {1: tool}, st.Stock.from_box(list(box)), machine or Machine.default(),
                               workers=1, tool_sources={1: source})


@pytest.mark.parametrize("source", [TBL_SOURCE, ToolSource("machine file", assumed=("shape", "flute length",
                                                                                      "holder"))],
                         ids=["tbl", "machine-file-without-shape"])
def test_a_rapid_whose_tip_enters_the_stock_is_a_crash_whatever_the_shape(source):
    down = path_moves([[10, 10, 5], [10, 10, -1], [10, 10, 5]], kind=canon.RAPID)
    along = path_moves([[-10, 20, -0.5], [70, 20, -0.5]], kind=canon.RAPID)
    for m, line, run_mm in ((down, 1, 1.0), (along, 1, 60.0)):
        f = sim_sourced(m, source).findings
        assert [(x.severity, x.code, x.line) for x in f] == [("error", "RAPID_INTO_STOCK", line)]
        assert f"its tip runs {run_mm:.3f} mm through it, whatever the tool's shape" in f[0].message


def test_only_the_side_of_a_tool_of_unknown_shape_meeting_the_stock_is_a_warning():
    """The tip passes 1 mm beside the stock, its flat side 2 mm in: a ball of that diameter would
    miss at that height, so the finding rests on the shape and says so."""
    beside = path_moves([[-10, -1, -0.5], [70, -1, -0.5]], kind=canon.RAPID)
    f = sim_sourced(beside, TBL_SOURCE).findings
    assert [(x.severity, x.code) for x in f] == [("warning", "RAPID_INTO_STOCK")]
    assert "it rests on T1's assumed shape (from tools.tbl)" in f[0].message


def test_a_stated_shape_or_an_assumed_diameter_keep_their_verdicts():
    down = path_moves([[10, 10, 5], [10, 10, -1], [10, 10, 5]], kind=canon.RAPID)
    f = sim_sourced(down, ToolSource("--tool", assumed=("flute length", "holder"))).findings
    assert [(x.severity, x.code) for x in f] == [("error", "RAPID_INTO_STOCK")] and "tip" not in f[0].message
    f = sim_sourced(down, ToolSource("assumed", assumed=("shape", "diameter", "flute length", "holder"))).findings
    assert [(x.severity, x.code) for x in f] == [("warning", "RAPID_INTO_STOCK")]


def test_a_feed_with_the_spindle_off_whose_tip_is_in_the_stock_is_an_error():
    cut = path_moves([[-10, 20, -1], [70, 20, -1]], rpm=0.0)
    f = sim_sourced(cut, TBL_SOURCE).findings
    assert [(x.severity, x.code) for x in f] == [("error", "SPINDLE_OFF_CUT")]
    # the tip 1 mm beside the stock: what the side meets rests on the shape
    f = sim_sourced(path_moves([[-10, -1, -1], [70, -1, -1]], rpm=0.0), TBL_SOURCE).findings
    assert [(x.severity, x.code) for x in f] == [("warning", "SPINDLE_OFF_CUT")]
    # down beside the stock, then along into it, in one sweep (one vertical plane): what the
    # flat side cut going down (to X2) may be what a real tool of another shape left, so the
    # tip's path counts only beyond it
    f = sim_sourced(path_moves([[-1, 20, 5], [-1, 20, -2], [1.5, 20, -2]], rpm=0.0), TBL_SOURCE).findings
    f = [x for x in f if x.code == "SPINDLE_OFF_CUT"]
    assert [x.severity for x in f] == ["warning"]
    f = sim_sourced(path_moves([[-1, 20, 5], [-1, 20, -2], [10, 20, -2]], rpm=0.0), TBL_SOURCE).findings
    f = [x for x in f if x.code == "SPINDLE_OFF_CUT"]
    assert [x.severity for x in f] == ["error"]
    assert "its tip runs 8.00" in f[0].message


def test_the_table_machines_rapid_whose_tip_enters_the_part_is_a_crash():
    """The same on the 4-axis table, in the part frame: at A90 the tool axis is the part's +Y."""
    block = (-20.0, -20.0, -30.0, 20.0, 20.0, 0.0)
    mv = Moves(start=(0.0, 35.0, -15.0), abc=(90.0, 0.0, 0.0))
    mv.line(canon.RAPID, (0.0, 35.0, -15.0))
    mv.line(canon.RAPID, (0.0, 18.0, -15.0))       # down its axis, 2 mm into the +Y face
    mv.line(canon.RAPID, (0.0, 35.0, -15.0))
    f = sim_sourced(mv.array(), TBL_SOURCE, box=block, machine=table_machine("A")).findings
    assert [(x.severity, x.code, x.line) for x in f] == [("error", "RAPID_INTO_STOCK", 2)]
    assert "its tip runs at least" in f[0].message
    mv = Moves(start=(-21.0, 35.0, -15.0), abc=(90.0, 0.0, 0.0))
    mv.line(canon.RAPID, (-21.0, 35.0, -15.0))
    mv.line(canon.RAPID, (-21.0, 18.0, -15.0))     # the tip 1 mm beside the block: its side 2 mm in
    mv.line(canon.RAPID, (-21.0, 35.0, -15.0))
    f = sim_sourced(mv.array(), TBL_SOURCE, box=block, machine=table_machine("A")).findings
    assert [(x.severity, x.code) for x in f] == [("warning", "RAPID_INTO_STOCK")]


# --------------------------------------------- A6: plunges by the new material under the face
MACHINE = Machine.default()            # 5 deg ramps


def plunges(m, tool=Tool(1, "flat", 6.0, flute_length_mm=20.0), **kw):
    r = sim(m, tool=tool, machine=MACHINE, **{"tool_tolerance_mm": 0.02, **kw})
    return [f for f in r.findings if f.code == "PLUNGE_FLAT"]


def test_ramp_depth_is_what_a_ramp_at_the_machines_angle_puts_under_the_face():
    assert moments.ramp_depth_mm(6.0, 5.0) == pytest.approx(math.pi / 4 * 6 * math.tan(math.radians(5)))


def test_a_plunge_split_into_many_moves_is_one_descent_of_its_whole_depth():
    steps = [[10, 20, 5], [10, 20, 0]] + [[10, 20, -0.2 * (i + 1)] for i in range(10)] + [[30, 20, -2], [30, 20, 5]]
    f = plunges(path_moves(steps))
    assert len(f) == 1 and f[0].line == 2
    assert "into 2.000 mm of new material under its end face" in f[0].message


def test_shallow_descents_over_a_thin_skin_are_no_plunge_but_a_real_ramp_is():
    """A 10 deg descent taking 0.1 mm off a floor the tool cut 0.1 mm higher: no plunge. The same
    descent from the stock top into full material, 10 deg over 20 mm, is one."""
    floor = path_moves([[5, 20, 5], [5, 20, -1.0], [55, 20, -1.0]])
    run = 0.1 / math.tan(math.radians(10))
    skin = path_moves([[55, 20, -1.0], [55 - run, 20, -1.1], [55 - run, 20, 5]])
    # (the first line's straight plunge, 1 mm deep, is one)
    f = plunges(join(floor, skin))
    assert [x.line for x in f] == [1] and "into 1.000 mm" in f[0].message
    drop = 20 * math.tan(math.radians(10))
    f = plunges(path_moves([[5, 20, 5], [5, 20, 0], [25, 20, -drop], [25, 20, 5]]))
    assert [x.line for x in f] == [2] and "10.0 deg" in f[0].message


def test_a_helix_of_steep_pitch_into_full_material_is_a_plunge_and_a_gentle_one_is_not():
    def helix(pitch_mm, r=2.0, turns=3, n=48):
        t = np.linspace(0, 2 * math.pi * turns, n * turns + 1)
        pts = np.column_stack([30 + r * np.cos(t), 20 + r * np.sin(t), -pitch_mm * t / (2 * math.pi)])
        return path_moves(np.vstack([[[30 + r, 20, 5]], pts, [[30 + r, 20, 5]]]))
    assert len(plunges(helix(2 * math.pi * 2 * math.tan(math.radians(15))))) == 1   # 15 deg, r < R: the centre plunged
    # 4 deg: not steeper than the machine allows, never a candidate
    assert plunges(helix(2 * math.pi * 2 * math.tan(math.radians(4)))) == []


def test_many_plunges_of_one_tool_are_one_finding_with_counts_the_deepest_and_the_first_lines():
    parts = []
    for i in range(14):              # 14 holes, the 5th the deepest
        x, depth = 4 + 4 * i, (3.0 if i == 4 else 1.0 + 0.05 * i)
        parts.append(path_moves([[x, 20, 5], [x, 20, -depth], [x, 20, 5]]))
    f = plunges(join(*parts), tool=Tool(1, "flat", 3.0, flute_length_mm=20.0))
    assert len(f) == 1 and f[0].severity == "warning" and f[0].line == 1
    m = f[0].message
    assert "at 14 descents" in m and "the deepest 3.000 mm at line 9 (90.0 deg), 1.650 mm at line 27" in m
    assert "the first at lines 1, 3, 5, 7, 9, 11, 13, 15, 17, 19, ..." in m


def test_after_fifty_plunges_of_a_tool_the_rest_are_counted_not_judged():
    parts = [path_moves([[2 + 0.9 * i, 20, 5], [2 + 0.9 * i, 20, -1], [2 + 0.9 * i, 20, 5]]) for i in range(60)]
    f = plunges(join(*parts), tool=Tool(1, "flat", 0.5, flute_length_mm=20.0))
    assert len(f) == 1 and "at 50 descents (then 10 more descents steeper than 5 deg not judged)" in f[0].message


def test_two_tools_plunging_give_one_finding_each():
    a = path_moves([[10, 20, 5], [10, 20, -2], [10, 20, 5]], tool=1)
    b = path_moves([[40, 20, 5], [40, 20, -2], [40, 20, 5]], tool=2)
    tools = {1: Tool(1, "flat", 6.0, flute_length_mm=20.0), 2: Tool(2, "flat", 3.0, flute_length_mm=20.0)}
    r = simulation.simulate(join(a, b), tools, st.Stock.from_box([0, 0, -10, 60, 40, 0]), MACHINE, workers=1)
    f = [x for x in r.findings if x.code == "PLUNGE_FLAT"]
    assert [(x.line, x.message.split(" goes")[0]) for x in f] == [(1, "flat end mill T1"), (3, "flat end mill T2")]


def test_the_table_machines_plunges_are_judged_by_the_material_under_the_face():
    """Down the tilted axis (A90: the part's +Y) 2 mm into the face: a plunge; 0.1 mm into it: no
    deeper than a 5 deg ramp puts under a 6 mm end face (0.41 mm)."""
    block = (-20.0, -20.0, -30.0, 20.0, 20.0, 0.0)
    tools = {1: Tool(1, "flat", 6.0, flute_length_mm=20.0)}
    for into, expected in ((2.0, [2]), (0.1, [])):
        mv = Moves(start=(0.0, 35.0, -15.0), abc=(90.0, 0.0, 0.0))
        mv.line(canon.RAPID, (0.0, 35.0, -15.0))
        mv.line(canon.FEED, (0.0, 20.0 - into, -15.0))
        mv.line(canon.RAPID, (0.0, 35.0, -15.0))
        r = simulation.simulate(mv.array(), tools, st.Stock.from_box(list(block)), table_machine("A"), workers=1)
        assert [f.line for f in r.findings if f.code == "PLUNGE_FLAT"] == expected


@pytest.mark.slow
def test_a_relief_finishing_pass_is_no_flood_of_plunges(tmp_path):
    """bench/relief_program.py's job (ball-nose work) run with a flat end mill: its roughing and
    finishing rows go down the relief steeper than 5 deg some 800 times in these 2000 motions
    (each was a PLUNGE_FLAT before: 50 findings and '... more not checked'); the finishing skin
    is no plunge. What is left is one finding for T1: the first plunge into the stock at line 9
    and the roughing rows going down into full material."""
    spec = importlib.util.spec_from_file_location("relief_program", ROOT / "bench" / "relief_program.py")
    relief = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(relief)
    width = relief.width_for(2000)
    res = run(tmp_path, relief.program(width), "1:flat:3.175", stock=relief.stock_option(width))
    f = [x for x in res.findings if x.code == "PLUNGE_FLAT"]
    assert len(f) == 1 and f[0].line == 9 and f[0].message.startswith("flat end mill T1 goes down")
    n = int(f[0].message.split(" descents")[0].rsplit(" ", 1)[1]) if "descents" in f[0].message else 1
    assert n <= 10
