"""Stock removal: tools, stock, exact volumes of analytic cases, the checks (each made to fire by a
small program and silent on a clean one)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.sim import design, probes, removal, segments, simulation, solids, stock, tooling
from orthoglide_cam.errors import OrthoglideError
from orthoglide_cam.machine import Machine, Tool

from conftest import BOX, FINE, FLAT6, join, path_moves, sim

CORPUS = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus" / "programs"


def helix(center, radius, z0, z1, turns, rpm=10000.0, tool=1):
    """One ARC motion: a helix (or a circle when z0 == z1) starting and ending at +x of centre."""
    m = canon.empty(1)
    c = np.asarray(center, float)
    m["kind"], m["plane"], m["turns"] = canon.ARC, 17, turns
    m["start"] = [c[0] + radius, c[1], z0]
    m["end"] = [c[0] + radius, c[1], z1]
    m["center"] = [c[0], c[1], z0]
    m["spindle_rpm"], m["tool"], m["feed_mm_s"] = rpm, tool, 10.0
    return m


def codes(findings):
    return sorted({f.code for f in findings})


# ------------------------------------------------------------------------------------- options
def test_parse_tool_option_shapes_and_errors():
    t = tooling.parse_tool_option("3:flat:6")
    assert (t.number, t.shape, t.diameter_mm) == (3, "flat", 6.0)
    b = tooling.parse_tool_option("2:bull:8:1.5")
    assert b.shape == "bull" and b.corner_radius_mm == 1.5
    v = tooling.parse_tool_option("4:vee:3:60")
    assert v.shape == "vee" and v.tip_angle_deg == 60.0
    assert tooling.parse_tool_option("1:ballnose:3.175").shape == "ball"
    for bad in ("1:flat", "x:flat:6", "1:spade:6", "1:bull:6", "1:flat:-2", "1:bull:6:4", "1:ball:6:2"):
        with pytest.raises(OrthoglideError):
            tooling.parse_tool_option(bad)


def test_parse_stock_option_box_auto_and_errors():
    s = stock.parse_stock_option("0,0,-10,60,40,0")
    assert s.box_mm.tolist() == BOX and s.volume_mm3 == pytest.approx(60 * 40 * 10)
    m = path_moves([[10, 20, 5], [10, 20, -2], [50, 20, -2], [50, 20, 5]])
    auto = stock.parse_stock_option("auto", m, {1: FLAT6}, margin_mm=5.0)
    # cutting moves span x 10..50, y 20, z -2..5; the program cuts below Z0 and has no rapid
    # below it, so program zero is the stock top (CAM's convention)
    assert auto.box_mm.tolist() == pytest.approx([2, 12, -7, 58, 28, 0])
    for bad in ("1,2,3", "0,0,0,-1,1,1", "a,b,c,d,e,f"):
        with pytest.raises(OrthoglideError):
            stock.parse_stock_option(bad)


def test_stock_from_mesh_file(tmp_path):
    import trimesh
    box = trimesh.creation.box(extents=(20, 10, 5))
    box.apply_translation((10, 5, -2.5))
    p = tmp_path / "stock.stl"
    box.export(str(p))
    s = stock.parse_stock_option(str(p))
    assert s.volume_mm3 == pytest.approx(1000.0)
    assert s.box_mm.tolist() == pytest.approx([0, 0, -5, 20, 10, 0])


@pytest.mark.skipif(not CORPUS.exists(), reason="shared corpus not present")
def test_camotics_tools_and_stock():
    bear = tooling.tools_from_camotics(CORPUS / "bear.camotics.json")
    assert bear[1].shape == "ball" and bear[1].diameter_mm == pytest.approx(3.175)
    assert bear[1].flute_length_mm == pytest.approx(25.4)
    wave = tooling.tools_from_camotics(CORPUS / "wave.camotics.json")
    assert wave[1].shape == "vee" and wave[1].tip_angle_deg == pytest.approx(45.0, abs=1e-4)
    assert wave[2].shape == "flat" and wave[3].shape == "ball"
    snub = tooling.tools_from_camotics(CORPUS / "slant_test.camotics.json")[1]
    assert (snub.shape, snub.diameter_mm) == ("flat", 4.0)     # contains the truncated cone
    s = stock.stock_from_camotics(CORPUS / "bear.camotics.json")
    assert s.box_mm.tolist() == [0, 0, -20, 80, 80, 0]


# --------------------------------------------------------------------------------- tool solids
@pytest.mark.parametrize("tool", [
    Tool(1, "flat", 6.0, flute_length_mm=10.0),
    Tool(1, "ball", 3.175, flute_length_mm=12.0),
    Tool(1, "bull", 8.0, corner_radius_mm=1.5, flute_length_mm=10.0),
    Tool(1, "vee", 4.0, tip_angle_deg=60.0, flute_length_mm=8.0),
])
def test_polygonal_tool_circumscribes_the_real_tool(tool):
    from scipy.spatial import ConvexHull
    import manifold3d as mf
    tol = 0.05
    solid = solids.tool_solid(tool, tol)
    hull = ConvexHull(solid.cutter_points)
    # dense points on the true surface of revolution: all inside every face plane of the hull
    R = tool.diameter_mm / 2
    h = np.linspace(0, tool.flute_length_mm, 400)
    if tool.shape == "flat":
        r = np.full_like(h, R)
    elif tool.shape == "ball":
        r = np.where(h < R, np.sqrt(np.maximum(R * R - (R - h) ** 2, 0)), R)
    elif tool.shape == "bull":
        rc = tool.corner_radius_mm
        r = np.where(h < rc, R - rc + np.sqrt(np.maximum(rc * rc - (rc - h) ** 2, 0)), R)
    else:
        r = np.minimum(h * math.tan(math.radians(tool.tip_angle_deg / 2)), R)
    th = np.linspace(0, 2 * np.pi, 721)
    true = np.column_stack([np.outer(r, np.cos(th)).ravel(), np.outer(r, np.sin(th)).ravel(),
                            np.repeat(h, len(th))])
    outside = true @ hull.equations[:, :3].T + hull.equations[:, 3]
    assert outside.max() <= 1e-9
    # manifold's hull of a sweep (two positions) is that same convex solid
    pts = np.vstack([solid.cutter_points, solid.cutter_points + [0.7, 0.2, -0.1]])
    assert mf.Manifold.hull_points(pts).volume() == pytest.approx(ConvexHull(pts).volume, rel=1e-12)
    # and not much bigger: every vertex within the stated tolerance of the true surface
    rv = np.hypot(solid.cutter_points[:, 0], solid.cutter_points[:, 1])
    if tool.shape == "ball":
        excess = np.linalg.norm(solid.cutter_points - [0, 0, R], axis=1)[solid.cutter_points[:, 2] < R] - R
        assert excess.max() <= tol + 1e-9
    assert rv.max() <= R + tol + 1e-9


# ---------------------------------------------------------------------------- analytic volumes
def test_slot_volume_and_watertight():
    R, depth, L = 3.0, 2.0, 40.0
    r = sim(path_moves([[10, 20, 5], [10, 20, -depth], [10 + L, 20, -depth], [10 + L, 20, 5]]))
    exact = (L * 2 * R + math.pi * R * R) * depth
    assert r.removed_volume_mm3 == pytest.approx(exact, rel=2e-3)
    assert r.removed_volume_mm3 >= exact * (1 - 1e-9)          # circumscribed: never less
    assert r.part_volume_mm3 == pytest.approx(60 * 40 * 10 - r.removed_volume_mm3)
    assert r.part.status().name == "NoError" and r.to_trimesh().is_watertight
    assert r.part_bbox_mm.tolist() == pytest.approx(BOX)


def test_pocket_volume():
    # raster of centres over [15, 45] x [10, 30] at 4 mm stepover, then the contour: the removed
    # region is that rectangle grown by the tool radius (rounded corners)
    R, depth = 3.0, 3.0
    x0, x1, y0, y1 = 15.0, 45.0, 10.0, 30.0
    pts = [[x0, y0, 5.0], [x0, y0, -depth]]
    ys = np.arange(y0, y1 + 1e-9, 4.0)
    for i, y in enumerate(ys):
        xa, xb = (x0, x1) if i % 2 == 0 else (x1, x0)
        pts += [[xa, y, -depth], [xb, y, -depth]]
    pts += [[pts[-1][0], y1, -depth], [x1, y1, -depth], [x1, y0, -depth], [x0, y0, -depth],
            [x0, y1, -depth], [x0, y1, 5.0]]
    r = sim(path_moves(pts))
    w, h = x1 - x0, y1 - y0
    exact = (w * h + 2 * R * (w + h) + math.pi * R * R) * depth
    assert r.removed_volume_mm3 == pytest.approx(exact, rel=2e-3)
    assert r.to_trimesh().is_watertight


def test_ball_nose_groove_volume():
    R, d, L = 3.0, 1.5, 30.0
    ball = Tool(1, "ball", 2 * R, flute_length_mm=20.0)
    r = sim(path_moves([[15, 20, 5], [15, 20, -d], [15 + L, 20, -d], [15 + L, 20, 5]]), tool=ball)
    segment = R * R * math.acos((R - d) / R) - (R - d) * math.sqrt(2 * R * d - d * d)
    cap = math.pi * d * d * (3 * R - d) / 3
    exact = L * segment + cap
    assert r.removed_volume_mm3 == pytest.approx(exact, rel=2e-3)


def test_helix_bored_hole_volume():
    # a 6 mm end mill on a 2 mm radius helix, 1 mm a turn (4.5 deg, within the machine's 5), 4 mm
    # deep, then a floor circle: a cylinder of radius 5 (the centre stays covered because 2 < 3)
    R, rh, D = 3.0, 2.0, 4.0
    m = join(path_moves([[32, 20, 3], [32, 20, 0]], kind=canon.RAPID),
             helix([30, 20], rh, 0.0, -D, 4), helix([30, 20], rh, -D, -D, 1),
             path_moves([[32, 20, -D], [30, 20, -D], [30, 20, 5]]))
    r = sim(m, tool_tolerance_mm=0.005, arc_tolerance_mm=0.002)
    exact = math.pi * (rh + R) ** 2 * D
    assert r.removed_volume_mm3 == pytest.approx(exact, rel=2e-3)
    assert r.to_trimesh().is_watertight
    assert codes(r.findings) == []            # a helix entry is not a plunge


def test_convex_run_merge_equals_separate_hulls():
    # a valley path (convex from below) becomes one hull; the same path with a bump (not convex)
    # is split; both must match the per-segment union
    import manifold3d as mf
    ball = Tool(1, "ball", 4.0, flute_length_mm=20.0)
    valley = [[10, 20, 0.5], [20, 20, -2], [30, 20, -3], [40, 20, -2.5], [50, 20, 0.5]]
    ridge = [[10, 20, -3], [20, 20, -1], [30, 20, -3], [40, 20, -1], [50, 20, -3]]
    for pts in (valley, ridge):
        m = path_moves(pts)
        r = sim(m, tool=ball)
        solid = solids.tool_solid(ball, FINE["tool_tolerance_mm"])
        hulls = [solids.hull_of(solid.cutter_points, np.array([a, b])) for a, b in zip(pts[:-1], pts[1:])]
        ref = stock.Stock.from_box(BOX).solid - mf.Manifold.batch_boolean(hulls, mf.OpType.Add)
        assert r.part_volume_mm3 == pytest.approx(ref.volume(), rel=1e-9)
    assert sim(path_moves(valley), tool=ball).sweeps == 1
    assert sim(path_moves(ridge), tool=ball).sweeps == 3      # the middle valley is one hull


def test_parallel_workers_give_the_same_part():
    # many short segments in several chunks, unioned in two worker processes
    xs = np.linspace(5, 55, 60)
    pts = [[5, 20, 3]] + [[x, 20 + 6 * math.sin(x / 5), -1 - 0.5 * math.cos(x / 3)] for x in xs] + [[55, 20, 3]]
    m = path_moves(pts)
    a = sim(m, workers=1, chunk_sweeps=16, tool_tolerance_mm=0.05)
    b = sim(m, workers=2, chunk_sweeps=16, tool_tolerance_mm=0.05)
    assert b.removed_volume_mm3 == pytest.approx(a.removed_volume_mm3, rel=1e-9)


def test_culling_ignores_moves_away_from_the_stock():
    m = join(path_moves([[10, 20, 5], [10, 20, -2], [40, 20, -2], [40, 20, 5]]),
             path_moves([[100, 100, -2], [150, 100, -2]]))
    r = sim(m)
    assert r.cutting_segments == 3


# ------------------------------------------------------------------------------- fit/workspace
def test_check_fit_overhang_per_face():
    m = Machine.default()                    # 200 mm cube centred on the program origin
    assert simulation.check_fit(stock.Stock.from_box([-50, -50, -20, 50, 50, 0]), m) == []
    f = simulation.check_fit(stock.Stock.from_box([-150, -50, -20, 50, 120, 0]), m)
    assert codes(f) == ["STOCK_OUTSIDE_CUBE"]
    assert "-X 50.000 mm" in f[0].message and "+Y 20.000 mm" in f[0].message
    assert "+X" not in f[0].message


# ------------------------------------------------------------------------------ moment checks
def test_rapid_into_stock_only_when_material_is_still_there():
    slot = path_moves([[10, 20, 5], [10, 20, -3], [50, 20, -3], [50, 20, -1]])
    back = path_moves([[50, 20, -1], [10, 20, -1]], kind=canon.RAPID)   # inside the cut slot
    r = sim(join(slot, back))
    assert codes(r.findings) == ["PLUNGE_FLAT"]          # the straight plunge, not the rapid
    crash = path_moves([[10, 10, -1], [50, 10, -1]], kind=canon.RAPID)   # beside the slot
    r = sim(join(slot, crash))
    rapid = [f for f in r.findings if f.code == "RAPID_INTO_STOCK"]
    assert len(rapid) == 1 and rapid[0].line == 4
    # the same rapid before the slot is cut is a crash; after it, not
    early = path_moves([[50, 20, -1], [10, 20, -1]], kind=canon.RAPID)
    r = sim(join(early, slot))
    assert [f.line for f in r.findings if f.code == "RAPID_INTO_STOCK"] == [1]


def test_spindle_off_cut():
    cut = path_moves([[10, 20, 5], [10, 20, 0.5], [10, 20, -1], [40, 20, -1], [40, 20, 5]], rpm=0.0)
    r = sim(cut, tool=Tool(1, "ball", 6.0, flute_length_mm=20.0))
    assert codes(r.findings) == ["SPINDLE_OFF_CUT"]
    on = cut.copy()
    on["spindle_rpm"] = 12000.0
    assert sim(on, tool=Tool(1, "ball", 6.0, flute_length_mm=20.0)).findings == []
    air = path_moves([[10, 20, 5], [40, 20, 5]], rpm=0.0)
    assert sim(air).findings == []


def test_holder_collision_when_cut_deeper_than_the_flutes():
    short = Tool(1, "ball", 6.0, flute_length_mm=5.0, stick_out_mm=15.0, holder_diameter_mm=30.0,
                 holder_length_mm=20.0)
    deep = path_moves([[10, 20, 5], [10, 20, -8], [40, 20, -8], [40, 20, 5]])
    r = sim(deep, tool=short)
    hc = [f for f in r.findings if f.code == "HOLDER_COLLISION"]
    # the plunge is where the shank first meets material; the moves after it are named with it
    assert len(hc) == 1 and hc[0].line == 1 and "shank" in hc[0].message and "through line 3" in hc[0].message
    shallow = path_moves([[10, 20, 5], [10, 20, -3], [40, 20, -3], [40, 20, 5]])
    assert sim(shallow, tool=short).findings == []
    # holder: stick-out shorter than the depth
    stubby = Tool(1, "ball", 6.0, flute_length_mm=5.0, stick_out_mm=6.0, holder_diameter_mm=30.0,
                  holder_length_mm=20.0)
    r = sim(path_moves([[10, 20, 5], [10, 20, -7], [40, 20, -7], [40, 20, 5]]), tool=stubby)
    assert codes(r.findings) == ["HOLDER_COLLISION"]


def test_plunge_flat_warning_and_ramps():
    m = Machine.default()
    plunge = path_moves([[10, 20, 5], [10, 20, 0], [10, 20, -2], [40, 20, -2], [40, 20, 5]])
    f = sim(plunge, machine=m).findings
    assert codes(f) == ["PLUNGE_FLAT"] and f[0].severity == "warning" and f[0].line == 2
    # a 3 degree ramp is within the machine's 5 degrees
    run = 2.0 / math.tan(math.radians(3.0))
    ramp = path_moves([[10, 20, 5], [10, 20, 0], [10 + run, 20, -2], [10, 20, -2], [40, 20, -2], [40, 20, 5]])
    assert sim(ramp, machine=m).findings == []
    # a ball nose plunging is fine; so is a flat plunging into a hole already cut
    assert sim(plunge, tool=Tool(1, "ball", 6.0, flute_length_mm=20.0), machine=m).findings == []
    again = join(plunge, path_moves([[40, 20, 5], [40, 20, -2], [40, 20, 5]]))
    assert [x.line for x in sim(again, machine=m).findings] == [2]


def test_clean_program_is_silent():
    ball = Tool(1, "ball", 6.0, flute_length_mm=20.0)
    m = join(path_moves([[10, 20, 20], [10, 20, 2]], kind=canon.RAPID),
             path_moves([[10, 20, 2], [10, 20, -1], [50, 20, -1], [50, 30, -1.5], [10, 30, -1.5],
                         [10, 30, 2]]),
             path_moves([[10, 30, 2], [10, 30, 20]], kind=canon.RAPID))
    r = sim(m, tool=ball)
    assert r.findings == []
    assert simulation.check_fit(r.stock, Machine.default()) == []


def test_tool_without_m6_uses_the_only_tool_and_unknown_tool_is_an_error():
    m = path_moves([[10, 20, 5], [10, 20, -1], [40, 20, -1]], tool=0)
    assert sim(m).removed_volume_mm3 > 0
    with pytest.raises(OrthoglideError, match="T0"):
        simulation.simulate(m, {1: FLAT6, 2: FLAT6}, stock.Stock.from_box(BOX), workers=1)


# ------------------------------------------------------------------------------------- outputs
def test_write_stl_is_atomic_and_watertight(tmp_path):
    import trimesh
    r = sim(path_moves([[10, 20, 5], [10, 20, -2], [50, 20, -2], [50, 20, 5]]))
    out = tmp_path / "part.stl"
    removal.write_stl(r, out)
    mesh = trimesh.load(str(out))
    assert mesh.is_watertight and mesh.volume == pytest.approx(r.part_volume_mm3, rel=1e-6)
    assert [p.name for p in tmp_path.iterdir()] == ["part.stl"]


def test_compare_design_gouge_and_excess(tmp_path):
    # cut a 40 mm slot 2 mm deep with a 6 mm end mill
    r = sim(path_moves([[10, 20, 5], [10, 20, -2], [50, 20, -2], [50, 20, 5]]), tool_tolerance_mm=0.01)

    def design_with_pocket(depth, name):
        import manifold3d as mf
        # the design: the block less a stadium pocket (round ends, 6 mm wide, x 10..50)
        pocket = mf.Manifold.batch_hull([mf.Manifold.cylinder(depth + 5, 3.0, 3.0, 256).translate((x, 20, -depth))
                                         for x in (10, 50)])
        d = stock.Stock.from_box(BOX).solid - pocket
        p = tmp_path / name
        stock.manifold_to_trimesh(d).export(str(p))
        return p
    # design pocket only 1.5 deep: the cut goes 0.5 mm too deep (a gouge)
    c = design.compare_design(r, design_with_pocket(1.5, "shallow.stl"), tol_mm=0.05)
    assert c["gouges"] == 1 and c["largest_gouge"]["depth_mm"] == pytest.approx(0.5, abs=0.02)
    assert [f.code for f in c["findings"]] == ["DESIGN_GOUGE"]
    # design pocket 3 deep: 1 mm of material left on the floor (excess), no gouge (the 256-gon
    # design walls and the circumscribed tool differ by less than the tolerance)
    c = design.compare_design(r, design_with_pocket(3.0, "deep.stl"), tol_mm=0.05)
    assert c["excesses"] == 1 and c["largest_excess"]["depth_mm"] == pytest.approx(1.0, abs=0.02)
    assert [f.code for f in c.findings] == ["DESIGN_EXCESS"] and c.gouges == 0
    assert c.to_dict()["largest_excess"]["depth_mm"] == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize("plane", [17, 18, 19])
def test_arcs_in_every_plane_split_on_the_circle(plane):
    # a half circle of radius 10 about the origin in each plane, counter-clockwise about its normal
    a, b, n = canon.PLANE_AXES[plane]
    m = canon.empty(1)
    start, end = np.zeros(3), np.zeros(3)
    start[a], end[a] = 10.0, -10.0
    end[n] = 4.0                               # a helix: the normal coordinate runs 0 -> 4
    m["kind"], m["plane"], m["turns"], m["start"], m["end"] = canon.ARC, plane, 1, start, end
    seg = segments.motion_segments(m, arc_tolerance_mm=0.01)
    pts = np.vstack([seg.start, seg.end[-1:]])
    assert np.hypot(pts[:, a], pts[:, b]) == pytest.approx(np.full(len(pts), 10.0))
    assert pts[0] == pytest.approx(start) and pts[-1] == pytest.approx(end)
    # counter-clockwise about +normal: the first step goes towards +second axis
    assert pts[1, b] > 0
    assert np.all(np.diff(pts[:, n]) > 0)
    # sagitta within the tolerance: chord angle <= 2 acos(1 - tol / r)
    assert len(seg) == math.ceil(math.pi / (2 * math.acos(1 - 0.01 / 10)))


def test_no_cutting_motion_leaves_the_stock_whole():
    r = sim(path_moves([[0, 0, 50], [10, 10, 50]], kind=canon.RAPID))
    assert r.removed_volume_mm3 == pytest.approx(0.0, abs=1e-9) and r.sweeps == 0


# ----------------------------------------------------------------- cutter radius compensation
def _comp_program(tmp_path, side, path):
    """A square boss [20, 40] x [10, 30] cut 2 mm deep around its programmed outline with cutter
    compensation (tool 1, 6 mm): entry square to the first side above the stock, plunge, the four
    sides and the first again (so the first corner gets its arc), retract, G40 above the stock."""
    lines = ["G21 G17 G90 G40", "T1 M6", "S10000 M3", "F600", "G0 X20 Y0 Z5", f"{side} D1"]
    lines += ["G1 Z-2" if xy is None else f"G1 X{xy[0]:g} Y{xy[1]:g}" for xy in path]
    lines += ["G1 Z5", "G40", "G0 X20 Y0", "M2"]
    p = tmp_path / "boss.ngc"
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize("side,path", [
    # G42 counter-clockwise and G41 clockwise both keep the tool outside the boss
    ("G42", [(20, 10), None, (40, 10), (40, 30), (20, 30), (20, 10), (40, 10)]),
    ("G41", [(20, 10), None, (20, 30), (40, 30), (40, 10), (20, 10), (20, 30)]),
])
def test_comp_boss_removes_the_ring_two_radii_wide(tmp_path, side, path):
    from orthoglide_cam import gcode
    from orthoglide_cam.sim.tooltable import TableTool
    program = gcode.interpret(_comp_program(tmp_path, side, path),
                              tool_table={1: TableTool(number=1, pocket=1, diameter_mm=6.0)})
    arcs_added = program.moves[program.moves["kind"] == canon.ARC]
    assert len(arcs_added) == 4                  # one about each outside corner
    assert np.allclose(np.hypot(*(arcs_added["end"] - arcs_added["center"])[:, :2].T), 3.0)
    r = sim(program.motions)
    # the tool centre runs one radius off the square, so the tool clears everything within two
    # radii of it: the square grown by d = 2R (rounded corners) minus the square
    d, w, h, depth = 6.0, 20.0, 20.0, 2.0
    exact = (2 * d * (w + h) + math.pi * d * d) * depth
    assert r.removed_volume_mm3 == pytest.approx(exact, rel=5e-3)
    assert r.removed_volume_mm3 >= exact * (1 - 1e-9)


@pytest.mark.parametrize("side,entry,path", [
    # G41 counter-clockwise and G42 clockwise both keep the tool inside the pocket
    ("G41", (14, 10), [(20, 10), None, (30, 10), (30, 30), (10, 30), (10, 10), (20, 10)]),
    ("G42", (26, 10), [(20, 10), None, (10, 10), (10, 30), (30, 30), (30, 10), (20, 10)]),
])
def test_comp_pocket_wall_removes_the_band_inside_it(tmp_path, side, entry, path):
    """The wall of a 20 mm square pocket [10, 30]^2 cut 2 mm deep around its programmed outline
    with compensation (6 mm tool): the entry runs along the first side above the stock, the
    contour ends mid-side (a move's end before a Z move is offset square to it, as LinuxCNC
    does), the inside corners are trimmed (no arcs), so the tool centre runs the square inset by R
    and clears the band between the pocket's outline, its corners rounded to R, and the square
    inset by 2R."""
    from orthoglide_cam import gcode
    from orthoglide_cam.sim.tooltable import TableTool
    lines = ["G21 G17 G90 G40", "T1 M6", "S10000 M3", "F600", f"G0 X{entry[0]} Y{entry[1]} Z5",
             f"{side} D1"]
    lines += ["G1 Z-2" if xy is None else f"G1 X{xy[0]:g} Y{xy[1]:g}" for xy in path]
    lines += ["G1 Z5", "G40", "G0 X20 Y20", "M2"]
    p = tmp_path / "pocket.ngc"
    p.write_text("\n".join(lines) + "\n")
    program = gcode.interpret(p, tool_table={1: TableTool(number=1, pocket=1, diameter_mm=6.0)})
    assert not (program.moves["kind"] == canon.ARC).any()        # inside corners: trimmed
    cut = program.moves[np.isclose(program.moves["end"][:, 2], -2.0)
                        & np.isclose(program.moves["start"][:, 2], -2.0)]
    assert np.allclose(cut["end"][:, :2].min(axis=0), [13, 13]) and \
        np.allclose(cut["end"][:, :2].max(axis=0), [27, 27])     # the square inset by R
    r = sim(program.motions)
    R, w, depth = 3.0, 20.0, 2.0
    exact = (w * w - (4 - math.pi) * R * R - (w - 4 * R) ** 2) * depth
    assert r.removed_volume_mm3 == pytest.approx(exact, rel=5e-3)


def test_comp_gouging_contour_is_refused_at_its_line(tmp_path):
    """A 4 mm wide slot programmed as a contour for a 6 mm tool: the inside corners cannot be
    reached without gouging; refused at the move that would cut into the wall."""
    from orthoglide_cam import gcode
    from orthoglide_cam.errors import GCodeError
    from orthoglide_cam.sim.tooltable import TableTool
    p = tmp_path / "gouge.ngc"
    p.write_text("G21 G17 G90\nT1 M6\nF600\nG0 X0 Y-10 Z-2\nG41 D1\nG1 X0 Y0\nG1 X20 Y0\n"
                 "G1 X20 Y4\nG1 X0 Y4\nG40\nM2\n")
    with pytest.raises(GCodeError) as ei:
        gcode.interpret(p, tool_table={1: TableTool(number=1, pocket=1, diameter_mm=6.0)})
    assert ei.value.line == 9 and "gouging" in ei.value.message
    assert str(ei.value).startswith(f"{p}:9: error: ")


# -- probing (G38.2-G38.5): the probe trips at first contact ------------------------------------
PROBE_PROGRAM = """G21 G90 G17
M6 T1
M3 S10000
G0 X20 Y20 Z5
G38.2 Z-5 F100
G38.4 Z5
G0 Z5
G38.3 X-10
G0 Z5
M5
M2
"""


def probe_sim(tmp_path, text, **kw):
    from orthoglide_cam.gcode import interpret
    p = tmp_path / "probe.ngc"
    p.write_text(text)
    return interpret(p).motions, sim(interpret(p).motions, tool_tolerance_mm=0.02, **kw)


def test_probe_ends_at_the_stock_top_and_cuts_nothing(tmp_path):
    """G38.2 stops where the tool meets the stated stock (top Z0, within the tool tolerance), is
    no cut, and the next move starts from there (not from rs274's rest point 4.746 mm inside the
    stock, which would sweep material); G38.4 trips as soon as it leaves the top; G38.3 above the
    stock meets nothing and runs to its target, without a finding (G38.3 allows that)."""
    motions, r = probe_sim(tmp_path, PROBE_PROGRAM)
    assert [f.code for f in r.findings] == []
    # the moves after the contact remove at most the skin of the last bisection step
    assert r.removed_volume_mm3 <= math.pi * 3.0 ** 2 * probes.PROBE_CONTACT_STEP_MM
    down, up, side = r.probes
    assert (down.variant, down.line, down.tripped, down.problem) == (2, 5, True, "")
    np.testing.assert_allclose(down.target_mm, [20, 20, -5])
    assert down.end_mm[2] == pytest.approx(0.0, abs=r.tool_tolerance_mm + probes.PROBE_CONTACT_STEP_MM)
    assert (up.variant, up.tripped, up.problem) == (4, True, "")
    assert up.end_mm[2] == pytest.approx(0.0, abs=r.tool_tolerance_mm + 2 * probes.PROBE_CONTACT_STEP_MM)
    assert (side.variant, side.tripped, side.problem) == (3, False, "")
    np.testing.assert_allclose(side.end_mm, [-10, 20, 5])
    # without the contact, rs274's rest point would leave the tool in the stock
    assert interpret_rest(motions)[2] == pytest.approx(-4.746)
    mv, _ = probes.probes_to_contact(motions, {1: solids.tool_solid(FLAT6, 0.02)}, stock.Stock.from_box(BOX))
    after = np.flatnonzero(mv["kind"] == canon.PROBE)[0] + 1
    assert mv["start"][after][2] == pytest.approx(down.end_mm[2])


def interpret_rest(motions):
    return motions["start"][np.flatnonzero(motions["kind"] == canon.PROBE)[0] + 1]


def test_probe_trips_on_material_left_by_earlier_cuts(tmp_path):
    """The material a probe meets is the stock minus what was cut before: into a 3 mm deep slot
    it goes down to the slot's floor."""
    _, r = probe_sim(tmp_path, "G21 G90\nM6 T1\nM3 S10000\nG0 X10 Y20 Z5\nG1 Z-3 F100\n"
                               "G1 X30\nG0 Z5\nG0 X20\nG38.2 Z-8 F100\nG0 Z5\nM2\n")
    probe, = r.probes
    assert probe.tripped and probe.end_mm[2] == pytest.approx(-3.0, abs=0.02 + probes.PROBE_CONTACT_STEP_MM)


@pytest.mark.parametrize("text,problem", [
    ("G0 X20 Y20 Z5\nG38.2 X-10 F100\n", "G38.2 move finished without making contact"),
    ("G0 X20 Y20 Z5\nG38.4 Z10 F100\n", "Probe is already clear when starting G38.4 or G38.5 move"),
    ("G0 X20 Y20 Z5\nG38.3 Z-5 F100\nG38.2 Z-6\n",
     "Probe is already tripped when starting G38.2 or G38.3 move"),
    ("G0 X20 Y20 Z5\nG38.3 Z-5 F100\nG38.4 Z-6\n", "G38.4 move finished without breaking contact"),
])
def test_probe_no_contact_is_linuxcncs_error_on_a_stated_stock(tmp_path, text, problem):
    _, r = probe_sim(tmp_path, "G21 G90\nM6 T1\nM3 S10000\n" + text + "G0 Z20\nM2\n")
    assert r.probes[-1].problem == problem
    f = [f for f in r.findings if f.code == "PROBE_NO_CONTACT"]
    assert len(f) == 1 and f[0].severity == "error" and f[0].line == r.probes[-1].line
    assert problem in f[0].message
    # on a guessed stock it is a warning that says so
    _, r = probe_sim(tmp_path, "G21 G90\nM6 T1\nM3 S10000\n" + text + "G0 Z20\nM2\n",
                     box=stock.Stock.from_box(BOX, source="auto", assumed="a guessed stock"))
    f = [f for f in r.findings if f.code == "PROBE_NO_CONTACT"]
    assert f[0].severity == "warning" and "a guessed stock" in f[0].message
