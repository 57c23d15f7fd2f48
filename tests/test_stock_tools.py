"""The automatic stock box (its top at program Z0 under CAM's usual convention, else at the
highest lateral cut) and the drill tool shape: its solid, its option and sidecar spelling, its
removal against the height map, and no PLUNGE_FLAT."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.sim import simulation, solids, stock, tooling
from orthoglide_cam.errors import OrthoglideError
from orthoglide_cam.machine import Machine, Tool, tool_from_dict

sys.path.insert(0, str(Path(__file__).resolve().parent))
import dexel  # noqa: E402
from conftest import FLAT6, join, path_moves, sim  # noqa: E402


# ------------------------------------------------------------------------------ auto stock box
def lifted(m, dz):
    """The same motions dz higher: program zero at the table, all cuts above Z0, where the
    stock top is found from the cuts themselves."""
    m = m.copy()
    for f in ("start", "end", "center"):
        m[f][:, 2] += dz
    return m


def test_auto_stock_top_is_program_zero_when_cam_convention_holds():
    # a Fusion-like contour: rapid down to Z5, feed to Z1 and plunge to Z-3, a lateral G1 at Z15
    # in the air (a post's G1 instead of G0), contour at Z-3, rapid retract from Z-3 to Z15
    m = join(path_moves([[0, 0, 15], [0, 0, 5]], kind=canon.RAPID),
             path_moves([[0, 0, 5], [0, 0, 1], [0, 0, -3], [30, 0, -3]]),
             path_moves([[30, 0, -3], [30, 0, 15]], kind=canon.RAPID),
             path_moves([[30, 0, 15], [60, 40, 15]]))
    box = stock.auto_stock_box(m, {1: FLAT6}, margin_mm=2.0)
    assert box.tolist() == pytest.approx([-5, -5, -5, 35, 5, 0])
    # a rapid that ends below Z0 breaks the convention: the top is the highest lateral cut
    # (here the feed at Z15 in the air, which shows why the convention is tried first)
    low = join(m, path_moves([[60, 40, 15], [60, 40, -1]], kind=canon.RAPID))
    assert stock.auto_stock_box(low, {1: FLAT6}, margin_mm=2.0)[5] == pytest.approx(15)
    # a program that never cuts below Z0 (zero at the table) finds its top from the cuts
    assert stock.auto_stock_box(lifted(m, 20), {1: FLAT6}, margin_mm=2.0)[5] == pytest.approx(35)


def test_auto_stock_top_is_the_highest_lateral_cut_not_the_plunge_start():
    # plunge G1 Z-1 from Z5, a slot at Z-1, a second pass at Z-3, retract by feed to Z5; all
    # 20 mm up (zero at the table)
    m = join(path_moves([[0, 0, 5], [0, 0, -1], [30, 0, -1]]),
             path_moves([[30, 0, -1], [30, 0, -3], [0, 0, -3], [0, 0, 5]]))
    box = stock.auto_stock_box(lifted(m, 20), {1: FLAT6}, margin_mm=2.0)
    assert box.tolist() == pytest.approx([-5, -5, 15, 35, 5, 19])


def test_auto_stock_top_of_a_ramp_and_a_helix_is_their_higher_end():
    ramp = path_moves([[0, 0, 1], [20, 0, -2], [40, 0, -2]])
    assert stock.auto_stock_box(lifted(ramp, 20), {1: FLAT6}, 1.0)[5] == pytest.approx(21.0)
    m = canon.empty(1)
    m["kind"], m["plane"], m["turns"] = canon.ARC, 17, 2
    m["start"], m["end"], m["center"] = [5, 0, 20.5], [5, 0, 18.0], [0, 0, 20.5]
    m["spindle_rpm"], m["tool"], m["feed_mm_s"] = 1000.0, 1, 10.0
    box = stock.auto_stock_box(m, {1: FLAT6}, 1.0)
    # chords stand inside the circle: the box is within the arc sagitta of the true one
    assert box[5] == pytest.approx(20.5) and box[:3].tolist() == pytest.approx([-9, -9, 17], abs=0.01)


def test_auto_stock_of_a_drilling_only_program_tops_at_the_r_plane():
    # what G81 R1 Z-8 gives at three holes: rapid to R, feed down, rapid out (Z10 clearance),
    # with zero at the table (all 20 mm up); with zero at the top, the top is Z0
    parts = []
    for x in (10.0, 20.0, 30.0):
        parts += [path_moves([[x, 5, 10], [x, 5, 1]], kind=canon.RAPID),
                  path_moves([[x, 5, 1], [x, 5, -8]]),
                  path_moves([[x, 5, -8], [x, 5, 10]], kind=canon.RAPID)]
    m = join(*parts)
    drill = tooling.parse_tool_option("1:drill:5")
    box = stock.auto_stock_box(lifted(m, 20), {1: drill}, margin_mm=3.0)
    assert box.tolist() == pytest.approx([4.5, -0.5, 9, 35.5, 10.5, 21])
    assert stock.auto_stock_box(m, {1: drill}, margin_mm=3.0)[5] == 0.0


def test_auto_stock_with_rounding_noise_at_the_top_level_is_finite():
    # arcs split into chords put some ends a hair above the level they cut at (samples/engrave.nc)
    top = 19.7
    m = path_moves([[0, 0, top], [5, 0, top + 4e-10], [5, 5, top + 2e-10], [0, 5, top - 1e-3]])
    box = stock.auto_stock_box(m, {1: FLAT6}, margin_mm=1.0)
    assert np.all(np.isfinite(box)) and box[5] == pytest.approx(top + 4e-10, abs=1e-12)
    assert box[:2].tolist() == pytest.approx([-4, -4]) and box[3:5].tolist() == pytest.approx([9, 9])


def test_auto_stock_feeds_wholly_above_the_top_do_not_widen_it():
    # a vertical feed in the air at X60 Y60, then a single-level cut at Z-1 (1 mm extra thickness)
    m = join(path_moves([[60, 60, 3], [60, 60, 2]]), path_moves([[0, 0, -1], [10, 0, -1]]))
    box = stock.auto_stock_box(lifted(m, 20), {1: FLAT6}, margin_mm=1.0)
    assert box.tolist() == pytest.approx([-4, -4, 17, 14, 4, 19])
    # with zero at the top the same holds: the feed in the air does not widen the box
    assert stock.auto_stock_box(m, {1: FLAT6}, margin_mm=1.0).tolist() == \
        pytest.approx([-4, -4, -2, 14, 4, 0])


# ---------------------------------------------------------------------------------------- drill
def test_drill_option_sidecar_and_machine_file_spellings(tmp_path):
    t = tooling.parse_tool_option("3:drill:5")
    assert (t.shape, t.diameter_mm, t.tip_angle_deg) == ("drill", 5.0, 118.0)
    assert tooling.parse_tool_option("3:drill:5:135").tip_angle_deg == 135.0
    with pytest.raises(OrthoglideError):
        tooling.parse_tool_option("3:drill:5:180")
    project = tmp_path / "p.camotics.json"
    project.write_text(json.dumps({"units": "metric", "tools": {
        "1": {"shape": "drill", "diameter": 4, "length": 30},
        "2": {"shape": "drill", "diameter": 0.25, "length": 1, "angle": 135, "units": "imperial"}},
        "workpiece": {"bounds": {"min": [0, 0, -10], "max": [10, 10, 0]}}}))
    tools = tooling.tools_from_camotics(project)
    assert (tools[1].shape, tools[1].tip_angle_deg, tools[1].flute_length_mm) == ("drill", 118.0, 30.0)
    assert (tools[2].diameter_mm, tools[2].tip_angle_deg) == (pytest.approx(6.35), 135.0)
    assert tool_from_dict({"number": 4, "shape": "drill", "diameter_mm": 3.0}).tip_angle_deg == 118.0


def test_drill_solid_circumscribes_the_point_and_the_body():
    from scipy.spatial import ConvexHull
    tool = Tool(1, "drill", 5.0, tip_angle_deg=118.0, flute_length_mm=15.0)
    solid = solids.tool_solid(tool, 0.05)
    hull = ConvexHull(solid.cutter_points)
    R, k = 2.5, 1.0 / math.tan(math.radians(59.0))
    h = np.linspace(0, 15.0, 300)
    r = np.minimum(h / k, R)
    th = np.linspace(0, 2 * np.pi, 721)
    true = np.column_stack([np.outer(r, np.cos(th)).ravel(), np.outer(r, np.sin(th)).ravel(),
                            np.repeat(h, len(th))])
    assert (true @ hull.equations[:, :3].T + hull.equations[:, 3]).max() <= 1e-9
    assert solid.cutter_points[:, 2].min() == 0.0      # the point is at the tip
    assert np.hypot(solid.cutter_points[:, 0], solid.cutter_points[:, 1]).max() <= R + 0.05 + 1e-9


def test_drilled_hole_volume_cylinder_and_cone():
    R, depth = 2.5, 6.0
    drill = Tool(1, "drill", 2 * R, tip_angle_deg=118.0, flute_length_mm=20.0)
    r = sim(path_moves([[20, 20, 2], [20, 20, -depth], [20, 20, 2]]), tool=drill)
    cone_h = R / math.tan(math.radians(59.0))
    exact = math.pi * R * R * (depth - cone_h) + math.pi * R * R * cone_h / 3
    assert r.removed_volume_mm3 == pytest.approx(exact, rel=2e-3)
    assert r.watertight and r.to_trimesh().is_watertight


def test_drill_removal_matches_the_height_map_and_never_warns_plunge_flat():
    drill = Tool(1, "drill", 4.0, tip_angle_deg=118.0, flute_length_mm=20.0)
    parts = []
    for i, x in enumerate((10.0, 14.0, 30.0)):       # two overlapping holes and a lone one
        parts += [path_moves([[x, 10 + i, 5], [x, 10 + i, 1]], kind=canon.RAPID),
                  path_moves([[x, 10 + i, 1], [x, 10 + i, -4 - i]]),
                  path_moves([[x, 10 + i, -4 - i], [x, 10 + i, 5]], kind=canon.RAPID)]
    m = join(*parts)
    box = [0.0, 0.0, -10.0, 40.0, 20.0, 0.0]
    r = sim(m, tool=drill, box=box, machine=Machine.default(), tool_tolerance_mm=0.01)
    reference = dexel.removed_volume(m, {1: drill}, np.array(box), 0.02)
    assert r.removed_volume_mm3 == pytest.approx(reference, rel=5e-3)
    assert "PLUNGE_FLAT" not in {f.code for f in r.findings}
    # the same plunges with a flat end mill of that diameter do warn
    flat = Tool(1, "flat", 4.0, flute_length_mm=20.0)
    r_flat = sim(m, tool=flat, box=box, machine=Machine.default())
    assert "PLUNGE_FLAT" in {f.code for f in r_flat.findings}


# ------------------------------------------------------------------------- default tolerance
def test_default_tool_tolerance_follows_the_mean_cut_depth():
    box = [0.0, 0.0, -20.0, 60.0, 40.0, 0.0]
    deep = path_moves([[10, 20, 5], [10, 20, -18], [50, 20, -18], [50, 20, 5]])
    medium = path_moves([[10, 20, 5], [10, 20, -6], [50, 20, -6], [50, 20, 5]])
    shallow = path_moves([[10, 20, 5], [10, 20, -0.9], [50, 20, -0.9], [50, 20, 5]])
    relief = path_moves([[10, 20, -0.5], [30, 20, -1.5], [50, 20, -0.5]])   # mean depth 1 mm
    assert stock.tool_tolerance_for(deep, box) == stock.MAX_TOOL_TOLERANCE_MM  # capped
    assert stock.tool_tolerance_for(medium, box) == pytest.approx(6.0 / 150)
    assert stock.tool_tolerance_for(shallow, box) == pytest.approx(0.9 / 150)  # plunge: no XY
    assert stock.tool_tolerance_for(relief, box) == pytest.approx(1.0 / 150)
    assert stock.tool_tolerance_for(path_moves([[0, 0, -0.1], [9, 0, -0.1]]), box) == \
        stock.MIN_TOOL_TOLERANCE_MM
    above = path_moves([[0, 0, 2], [9, 0, 2]])                                 # nothing below the top
    assert stock.tool_tolerance_for(above, box) == solids.TOOL_TOLERANCE_MM
    # never finer than 0.25 % of the largest cutter radius cutting below the top
    big_ball = {1: Tool(1, "ball", 12.0, flute_length_mm=30.0)}
    assert stock.tool_tolerance_for(relief, box, big_ball) == pytest.approx(0.0025 * 6.0)
    assert stock.tool_tolerance_for(relief, box, {1: Tool(1, "ball", 2.0)}) == pytest.approx(1.0 / 150)
    # simulate uses it when given none, and says so in its result
    ball = Tool(1, "ball", 4.0, flute_length_mm=20.0)
    r = simulation.simulate(relief, {1: ball}, stock.Stock.from_box(box), workers=1)
    assert r.tool_tolerance_mm == pytest.approx(1.0 / 150)
    assert r.summary()["tool_tolerance_mm"] == pytest.approx(1.0 / 150)


FUSION_STYLE = """%
(T1 D=6. CR=0. - ZMIN=-3. - flat end mill)
G90 G94 G17 G91.1
G21
G28 G91 Z0.
G90
T1 M6
S12000 M3
G54
G0 X10. Y5.
G43 Z15. H1
G0 Z5.
G1 Z1. F1000.
G1 Z-3. F300.
G1 X20. F1200.
G3 X25. Y10. I0. J5.
G1 Y20.
G3 X20. Y25. I-5. J0.
G1 X10.
G3 X5. Y20. I0. J-5.
G1 Y10.
G3 X10. Y5. I5. J0.
G0 Z15.
M5
G28 G91 Z0.
G90
M30
%
"""


def test_auto_stock_of_a_cam_contour_removes_its_groove(tmp_path):
    """Program zero at the stock top, as CAM posts write it: the contour's groove is removed
    (6 mm wide, 3 mm deep along a 20 mm square with R5 corners), and the plunge is flagged."""
    from orthoglide_cam.job import JobOptions, run_job
    p = tmp_path / "contour.nc"
    p.write_text(FUSION_STYLE)
    res = run_job(p, JobOptions(tools=("1:flat:6",), write_setpoints=False))
    assert res.stock.box_mm[5] == 0.0
    length = 4 * 10 + 2 * math.pi * 5
    assert res.sim.removed_volume_mm3 == pytest.approx(2 * 3 * length * 3, rel=2e-3)
    assert [f.line for f in res.findings if f.code == "PLUNGE_FLAT"] == [14]


def test_an_empty_spindle_before_the_first_tool_change_is_no_unknown_tool(tmp_path):
    """T0 is LinuxCNC's "no tool": a program's first rapids, before its first M6, with two tools
    described and none for T0 (CAMotics' engrave.ngc, buildbotics.gcode) are simulated as what
    they are, moves of an empty spindle, not refused as an unknown tool (exit 2)."""
    from orthoglide_cam.job import JobOptions, run_job
    p = tmp_path / "two_tools.ngc"
    p.write_text("G21 G90 G17\nG0 Z25\nG0 X5 Y5\nT1 M6\nM3 S10000\nG0 Z2\nG1 Z-1 F300\nG1 X25\n"
                 "G0 Z25\nT2 M6\nM3 S10000\nG0 X5 Y15 Z2\nG1 Z-1 F300\nG1 X25\nG0 Z25\nM5\nM2\n")
    res = run_job(p, JobOptions(tools=("1:flat:6", "2:flat:3"), stock="0,0,-5,30,20,0",
                                write_setpoints=False))
    assert res.ok, [f.message for f in res.findings]
    assert not [f for f in res.findings if f.code == "TOOL_ASSUMED"]
    # both slots, each of its own tool's width (6 mm and 3 mm wide, 20 mm long plus the ends, 1 deep)
    want = (20 * 6 + math.pi * 9) + (20 * 3 + math.pi * 2.25)
    assert res.sim.removed_volume_mm3 == pytest.approx(want, rel=0.02)
