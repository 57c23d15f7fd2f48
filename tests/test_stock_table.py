"""Stock removal on a table machine, in the part frame (orthoglide_cam/sim/table.py, issue #16):
the tool axis carried back through the table's rotation, sweeps of moves that turn the table,
the rotary turning volume, the moment checks in the part frame, the fit at every visited table
orientation (stock and fixture), the cylinder stock and the 5-axis sample."""
import importlib.util
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import Machine, OrthoglideError, canon
from orthoglide_cam.sim import segments, simulation, solids, timeline
from orthoglide_cam.sim import stock as st
from orthoglide_cam.sim import table as T
from orthoglide_cam.machine import Tool
from orthoglide_cam.sim.tooling import tools_from_camotics

from table_moves import Moves, table_machine, turning

ROOT = Path(__file__).resolve().parent.parent
rng = np.random.default_rng(16)


# ----------------------------------------------------------------------------- the tool axis
@pytest.mark.parametrize("layout", ["A", "AC", "BC"])
def test_tool_axis_and_rotation_against_tool_point(layout):
    """M = (R_t R_c)^T maps machine vectors to part vectors, checked through the kinematics' own
    tool_point / part_point: the part point one mm up the machine Z is the tip plus the axis."""
    m = table_machine(layout, z_offset_mm=-25.0, part_offset_mm=[3.0, -4.0, 30.0],
                      **({"x_offset_mm": 7.0} if layout == "BC" else {"y_offset_mm": 5.0}))
    k = m.kinematics
    n = 200
    ang = np.column_stack([rng.uniform(-120, 120, n) for _ in k.axes])
    w = rng.uniform(-30, 30, (n, 3))
    Q = k.tool_point(np.column_stack([w, ang]))
    h = 7.5
    axis = (k.part_point(Q + [0.0, 0.0, h], ang) - w) / h
    np.testing.assert_allclose(T.tool_axis_in_part(k, ang), axis, atol=1e-12)
    M = k.part_rotation(ang)
    v = rng.normal(size=(n, 3))
    moved = k.tool_point(np.column_stack([w + np.einsum("nij,nj->ni", M, v), ang]))
    np.testing.assert_allclose(moved - Q, v, atol=1e-11)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", M, M), np.broadcast_to(np.eye(3), (n, 3, 3)), atol=1e-14)


def test_turning_moves_hold_the_machine_tool_point():
    """The turning job's arcs (A 360 deg per turn about the part's X) keep the machine-frame tool
    point still on top of the A axis while X feeds: the canon records are a real turning cut."""
    from orthoglide_cam.path import arcs
    m = table_machine("A")
    mv = turning()
    a = mv[mv["kind"] == canon.ARC]
    g = arcs.geometry(a)
    t = np.linspace(0, 1, 101)
    for i in range(len(a)):
        ang = a["start_abc"][i, 0] + t * (a["end_abc"][i, 0] - a["start_abc"][i, 0])
        Q = m.kinematics.tool_point(np.column_stack([g.points(t, np.full(len(t), i)), ang]))
        np.testing.assert_allclose(Q[:, 1:], np.tile(Q[0, 1:], (len(t), 1)), atol=1e-9)


# ---------------------------------------------------------------------------- the pose bound
@pytest.mark.parametrize("shape", ["flat", "ball", "vee"])
def test_pose_hulls_enclose_the_turning_tool(shape):
    """Between two poses one step apart (both angles of an AC table turning), every point of the
    polyhedral tool at 40 intermediate poses lies inside the hull of the grown tool at the two
    poses; and the step's error bound is what it promises."""
    tool = Tool(1, shape, 8.0, flute_length_mm=12.0)
    tol = 0.05
    P = solids.tool_solid(tool, tol / 2).cutter_points
    b = T.PoseBound(P)
    step = b.max_step_rad(tol / 2)
    assert b.rotation_error_mm(step) <= tol / 2 + 1e-12
    assert b.rotation_error_mm(1.01 * step) > tol / 2
    k = table_machine("AC").kinematics
    for _ in range(5):
        a0 = rng.uniform(-90, 90, 2)
        d = rng.normal(size=2)
        a1 = a0 + np.degrees(step) * d / np.abs(d).sum()
        tip0, tip1 = rng.uniform(-5, 5, 3), rng.uniform(-5, 5, 3)
        M = k.part_rotation(np.array([a0, a1]))
        G = b.grown(step)
        n, off = T.face_planes(np.vstack([tip0 + G @ M[0].T, tip1 + G @ M[1].T]))
        for s in np.linspace(0, 1, 40):
            Ms = k.part_rotation((a0 + s * (a1 - a0))[None])[0]
            pts = tip0 + s * (tip1 - tip0) + P @ Ms.T
            assert np.max(pts @ n.T - off) <= 1e-9


# ------------------------------------------------------------------------- fixed tilted tools
def slot_in_face(layout="A", abc=(90.0, 0.0, 0.0), rpm=10000.0, rapid_in=False):
    """At A90 the tool axis is the part's +Y: a through slot 6 x 2 mm along X in the +Y face of
    the block [-20, 20]^2 x [-30, 0], entered beside the block, retracted along the axis."""
    m = Moves(start=(-30.0, 35.0, -15.0), abc=abc, rpm=rpm)
    m.line(canon.RAPID, (-30.0, 35.0, -15.0))
    if rapid_in:
        m.line(canon.RAPID, (0.0, 35.0, -15.0))
        m.line(canon.RAPID, (0.0, 15.0, -15.0))     # straight down its axis into the face
        m.line(canon.RAPID, (0.0, 35.0, -15.0))
        m.line(canon.RAPID, (-30.0, 35.0, -15.0))
    m.line(canon.FEED, (-30.0, 18.0, -15.0))
    m.line(canon.FEED, (30.0, 18.0, -15.0))
    m.line(canon.RAPID, (30.0, 35.0, -15.0))
    return m.array()


BLOCK = (-20.0, -20.0, -30.0, 20.0, 20.0, 0.0)
TOOLS = {1: Tool(1, "flat", 6.0, flute_length_mm=20.0)}


def test_tilted_tool_along_a_line_cuts_a_face_slot():
    """A move at fixed angles with the tool axis along the part's +Y: one exact hull of the tilted
    tool, a 40 x 6 x 2 mm slot in the side face (480 mm^3); no findings."""
    m = table_machine("A")
    assert np.allclose(T.tool_axis_in_part(m.kinematics, [[90.0]]), [[0.0, 1.0, 0.0]], atol=1e-15)
    r = simulation.simulate(slot_in_face(), TOOLS, st.Stock.from_box(BLOCK), m, workers=1)
    assert r.findings == []
    assert r.removed_volume_mm3 == pytest.approx(480.0, rel=1e-4)
    bb = np.asarray((r.stock.solid - r.part).bounding_box())
    np.testing.assert_allclose(bb, [-20, 18, -18, 20, 20, -12], atol=0.03)


def test_zero_angles_match_the_three_axis_simulation():
    """At A = 0 the part frame is the program frame: the same removal as removal.simulate's."""
    mv = Moves(start=(-30.0, 0.0, 10.0))
    mv.line(canon.RAPID, (-30.0, 0.0, 10.0))
    mv.line(canon.FEED, (-30.0, 0.0, -2.0))
    mv.line(canon.FEED, (10.0, 5.0, -3.0))
    mv.line(canon.FEED, (10.0, 5.0, 10.0))
    a = mv.array()
    table = simulation.simulate(a, TOOLS, st.Stock.from_box(BLOCK), table_machine("A"), workers=1)
    plain = simulation.simulate(a, TOOLS, st.Stock.from_box(BLOCK), Machine.default(), workers=1)
    assert table.removed_volume_mm3 == pytest.approx(plain.removed_volume_mm3, rel=1e-9)
    assert [f.code for f in table.findings] == [f.code for f in plain.findings]


def test_part_frame_moment_checks():
    m = table_machine("A")
    stated = st.Stock.from_box(BLOCK)
    # a rapid down the tilted axis into the face: an error on a stated stock, a warning on a guess
    r = simulation.simulate(slot_in_face(rapid_in=True), TOOLS, stated, m, workers=1)
    rapid = [f for f in r.findings if f.code == "RAPID_INTO_STOCK"]
    assert len(rapid) == 1 and rapid[0].severity == "error" and rapid[0].line == 3
    assert "the cutter of T1" in rapid[0].message and "A90.000" in rapid[0].message
    guessed = st.Stock.from_box(BLOCK, assumed="a guessed stock")
    r = simulation.simulate(slot_in_face(rapid_in=True), TOOLS, guessed, m, workers=1)
    assert [f.severity for f in r.findings if f.code == "RAPID_INTO_STOCK"] == ["warning"]
    # the retract along the axis out of the slot just cut is no crash (checked above: none on line 7)
    assert all(f.line != 7 for f in r.findings)
    # the same slot with the spindle stopped
    r = simulation.simulate(slot_in_face(rpm=0.0), TOOLS, stated, m, workers=1)
    assert [(f.code, f.severity, f.line) for f in r.findings] == [("SPINDLE_OFF_CUT", "error", 3)]
    # flutes 1 mm long in a 2 mm deep slot: the shank meets the face
    short = {1: Tool(1, "flat", 6.0, flute_length_mm=1.0)}
    r = simulation.simulate(slot_in_face(), short, stated, m, workers=1)
    assert [(f.code, f.line) for f in r.findings] == [("HOLDER_COLLISION", 3)]
    # straight down the tilted axis into the face at a feed: a flat end mill plunging
    mv = Moves(start=(0.0, 35.0, -15.0), abc=(90.0, 0.0, 0.0))
    mv.line(canon.RAPID, (0.0, 35.0, -15.0))
    mv.line(canon.FEED, (0.0, 18.0, -15.0))
    mv.line(canon.RAPID, (0.0, 35.0, -15.0))
    r = simulation.simulate(mv.array(), TOOLS, stated, m, workers=1)
    assert [(f.code, f.line) for f in r.findings] == [("PLUNGE_FLAT", 2)]
    assert "90.0 deg" in r.findings[0].message


def test_rotary_rapid_swings_the_tool_into_the_part():
    """A rapid that only turns the table, with the tool point held 5 mm beside the block: the
    tool (20 mm flutes, standing along machine Z) swings through the part: RAPID_INTO_STOCK."""
    mv = Moves(start=(0.0, 25.0, -15.0), abc=(90.0, 0.0, 0.0))
    mv.line(canon.RAPID, (0.0, 25.0, -15.0))
    mv.line(canon.RAPID, abc=(-30.0, 0.0, 0.0))       # the axis swings from +Y over +Z
    r = simulation.simulate(mv.array(), TOOLS, st.Stock.from_box(BLOCK), table_machine("A"), workers=1)
    assert [(f.code, f.line) for f in r.findings] == [("RAPID_INTO_STOCK", 2)]


# ------------------------------------------------------------------------------ rotary turning
@pytest.mark.parametrize("tolerance_mm", [None, pytest.param(0.05, marks=pytest.mark.nightly)])  # 0.05: 30-44 s
def test_rotary_turning_volume(tolerance_mm):
    """A cylinder stock along X (radius 20) on a 4-axis machine, a 6 mm flat end mill at 14 mm
    from the axis, one full turn at X-2.75, a helical turn to X2.75 (5.5 mm per turn, under the
    6 mm width), one full turn there: every slice from X-5.75 to X5.75 is cut down to radius 14
    all round, nothing else is (the tool's flats face +-X, so its X extent is exact). Removed:
    pi (20^2 - 14^2) (5.5 + 6) mm^3, within 0.5 %, at the default tool tolerance (0.1 mm here) and
    at 0.05 mm."""
    m = table_machine("A")
    stock = st.parse_stock_option("cylinder:x:20:40:-20,0,0")
    tools = {1: Tool(1, "flat", 6.0, flute_length_mm=10.0)}
    t0 = time.perf_counter()
    r = simulation.simulate(turning(cut_radius=14.0, x_start=-2.75, x_end=2.75, feed_per_turn=5.5), tools,
                    stock, m, tool_tolerance_mm=tolerance_mm)
    elapsed = time.perf_counter() - t0
    expected = math.pi * (20.0 ** 2 - 14.0 ** 2) * (5.5 + 6.0)
    error = r.removed_volume_mm3 / expected - 1.0
    print(f"turning at {r.tool_tolerance_mm:g} mm: removed {r.removed_volume_mm3:.1f} mm^3, formula {expected:.1f}, error "
          f"{100 * error:+.3f} %, {r.sweeps} pose hulls, {elapsed:.1f} s")
    assert 0.0 <= error < 0.005            # the simulated tool encloses the real one: never less
    assert r.watertight
    bb = r.part_bbox_mm
    np.testing.assert_allclose(bb[[0, 3]], [-20.0, 20.0], atol=1e-9)
    # the plunge at from outside is straight down the tool's axis into the bar
    assert [f.code for f in r.findings] == ["PLUNGE_FLAT"]
    # inside the cut: radius 14 left (within the chord sagitta and the rotation bound)
    section = r.part.trim_by_plane((1.0, 0.0, 0.0), -0.5).trim_by_plane((-1.0, 0.0, 0.0), -0.5)
    v = np.asarray(section.to_mesh64().vert_properties)[:, :3]
    radius = np.hypot(v[:, 1], v[:, 2])
    assert 14.0 - r.tool_tolerance_mm <= radius.max() <= 14.0 + 1e-6


def identity_turning(cut_radius=14.0, x_start=-2.75, x_end=2.75, feed_per_turn=5.5, clear=25.0):
    """The turning job as a 4-axis post writes it for identity kinematics (M429, trivkins): the
    tool held at machine Z = cut_radius above the A axis, and straight lines whose A turns:
    ``G1 A-360`` at x_start, ``G1 X<x_end> A-720`` feeding (5.5 mm per turn), ``G1 A-1080`` there."""
    m = Moves(start=(x_start, 0.0, clear))
    m.line(canon.RAPID, (x_start, 0.0, clear))
    m.line(canon.FEED, (x_start, 0.0, cut_radius))
    turns = round((x_end - x_start) / feed_per_turn)
    m.line(canon.FEED, abc=(-360.0, 0.0, 0.0))
    m.line(canon.FEED, (x_end, 0.0, cut_radius), abc=(-360.0 * (1 + turns), 0.0, 0.0))
    m.line(canon.FEED, abc=(-360.0 * (2 + turns), 0.0, 0.0))
    m.line(canon.RAPID, (x_end, 0.0, clear))
    return m.array()


def test_identity_mode_rotary_turning_volume():
    """``test_rotary_turning_volume`` as an identity-mode program: x, y, z in the machine frame,
    the tool point fixed on top of the A axis at radius 14 while A turns, X feeding 5.5 mm per
    turn. In the part frame the tip is a helix of radius 14 about X (the kinematics' part_point):
    the same removal, pi (20^2 - 14^2) (5.5 + 6) mm^3 within 0.5 %."""
    m = table_machine("A", mode="identity")
    assert m.kinematics.mode == "identity"
    stock = st.parse_stock_option("cylinder:x:20:40:-20,0,0")
    tools = {1: Tool(1, "flat", 6.0, flute_length_mm=10.0)}
    t0 = time.perf_counter()
    r = simulation.simulate(identity_turning(), tools, stock, m, tool_tolerance_mm=0.1)
    elapsed = time.perf_counter() - t0
    expected = math.pi * (20.0 ** 2 - 14.0 ** 2) * (5.5 + 6.0)
    error = r.removed_volume_mm3 / expected - 1.0
    print(f"identity turning: removed {r.removed_volume_mm3:.1f} mm^3, formula {expected:.1f}, error "
          f"{100 * error:+.3f} %, {r.sweeps} pose hulls, {elapsed:.1f} s")
    assert 0.0 <= error < 0.005
    assert r.watertight
    assert [f.code for f in r.findings] == ["PLUNGE_FLAT"]
    section = r.part.trim_by_plane((1.0, 0.0, 0.0), -0.5).trim_by_plane((-1.0, 0.0, 0.0), -0.5)
    v = np.asarray(section.to_mesh64().vert_properties)[:, :3]
    radius = np.hypot(v[:, 1], v[:, 2])
    assert 14.0 - r.tool_tolerance_mm <= radius.max() <= 14.0 + 1e-6


def test_identity_pose_bound_covers_the_spiralling_tip():
    """The pose step with the tip's spiral term S: the hull error bound stays within the budget and
    the step shrinks as S grows (S = 0 is the TCP step exactly)."""
    b = T.PoseBound(solids.tool_solid(Tool(1, "flat", 6.0, flute_length_mm=10.0), 0.05).cutter_points)
    step0 = b.max_step_rad(0.05)
    assert b.max_step_rad(0.05, 0.0) == step0
    s14, S = b.spiral_step_rad(0.05, 13.2)
    assert S == 14.0 and s14 < step0 and b.rotation_error_mm(s14, S) <= 0.05 + 1e-12
    assert b.rotation_error_mm(s14, S) > 0.049


def test_turning_with_the_spindle_stopped():
    m = table_machine("A")
    stock = st.parse_stock_option("cylinder:x:20:40:-20,0,0")
    mv = turning(cut_radius=18.0, x_start=0.0, x_end=0.0, feed_per_turn=1.0, rpm=0.0)
    r = simulation.simulate(mv, {1: Tool(1, "flat", 6.0, flute_length_mm=10.0)}, stock, m, tool_tolerance_mm=0.1,
                    workers=1)
    assert [(f.code, f.severity, f.line) for f in r.findings] == [("SPINDLE_OFF_CUT", "error", 2),
                                                                  ("PLUNGE_FLAT", "warning", 2)]


# ------------------------------------------------------------------------------------ the fit
def turning_table(a1):
    mv = Moves(start=(0.0, 0.0, 150.0))
    mv.line(canon.RAPID, (0.0, 0.0, 150.0))
    mv.line(canon.RAPID, abc=(a1, 0.0, 0.0))
    return mv.array()


def test_fit_at_every_orientation_visited():
    """A 198 x 40 mm section on the A axis fits at A0 and at A90, but its corners (101 mm from the
    axis, the cube's half side 100 mm) leave the cube on the way, at A11.31 (past -Y and +Y) and
    A78.69 (-Z, +Z): found by the samples along the rotary move, by the 1 mm they overhang."""
    box = (-10.0, -99.0, -20.0, 10.0, 99.0, 20.0)
    m = table_machine("A")
    assert simulation.check_fit(st.Stock.from_box(box), m, turning_table(0.0)) == []
    f = simulation.check_fit(st.Stock.from_box(box, source="--stock"), m, turning_table(90.0))
    assert [(x.code, x.severity, x.line) for x in f] == [("STOCK_OUTSIDE_CUBE", "error", 2)]
    over = [float(v) for v in re.findall(r"[-+][XYZ] ([\d.]+) mm", f[0].message)]
    assert len(over) == 4 and all(1.0 - T.FIT_SAMPLE_MM <= v <= 1.0 + 1e-6 for v in over), f[0].message
    angle = float(re.search(r"at A([\d.]+)", f[0].message).group(1))
    corner = math.degrees(math.atan2(20.0, 99.0))
    assert min(abs(angle - corner), abs(angle - (90.0 - corner))) < 1.0
    guess = st.Stock.from_box(box, assumed="a guessed stock (--stock auto)")
    assert [x.severity for x in simulation.check_fit(guess, m, turning_table(90.0))] == ["warning"]
    # the table carries the part the same way whatever the program's mode: identity, same finding
    ident = simulation.check_fit(st.Stock.from_box(box, source="--stock"), table_machine("A", mode="identity"),
                         turning_table(90.0))
    assert [(x.code, x.severity, x.line, x.message) for x in ident] == [(x.code, x.severity, x.line, x.message)
                                                                        for x in f]


def test_fixture_box_from_the_machine_file():
    """stock.fixture_box_mm: a fixture under the part must stay inside the cube too; an error,
    named as the fixture, when it leaves (it is stated in the machine file)."""
    m = table_machine("A", fixture=(-30.0, -30.0, -99.0, 30.0, 30.0, -20.0))
    f = simulation.check_fit(st.Stock.from_box(BLOCK), m, turning_table(90.0))
    assert [(x.code, x.severity) for x in f] == [("STOCK_OUTSIDE_CUBE", "error")]
    assert "the fixture" in f[0].message
    assert simulation.check_fit(st.Stock.from_box(BLOCK), m, turning_table(0.0)) == []
    with pytest.raises(Exception, match="stock.fixture_box_mm"):
        table_machine("A", fixture=(0.0, 0.0, 0.0, -1.0, 1.0, 1.0))
    # on a 3-axis machine the fixture is checked at the program origin
    plain = Machine.from_dict({"stock": {"fixture_box_mm": [-10.0, -10.0, -150.0, 10.0, 10.0, -30.0]}})
    f = simulation.check_fit(st.Stock.from_box(BLOCK), plain)
    assert [x.code for x in f] == ["STOCK_OUTSIDE_CUBE"] and "the fixture" in f[0].message


def test_unplaced_part_is_a_warning():
    """No table.part_offset_mm: where the part sits on the table is assumed, so the overhang is
    a warning that says so."""
    m = table_machine("A")
    data = {"machine": {"kinematics": "orthoglide-table"},
            "table": {"layout": "A", "x_rot_point_mm": -26.795, "y_rot_point_mm": -26.795,
                      "z_rot_point_mm": -26.795, "a_range_deg": [-100.0, 100.0], "a_velocity_deg_s": 90.0,
                      "a_acceleration_deg_s2": 900.0}}
    loose = Machine.from_dict(data)
    box = (-10.0, -99.0, -20.0, 10.0, 99.0, 20.0)
    assert [x.severity for x in simulation.check_fit(st.Stock.from_box(box), m, turning_table(90.0))] == ["error"]
    f = simulation.check_fit(st.Stock.from_box(box), loose, turning_table(90.0))
    assert [x.severity for x in f] == ["warning"] and "table.part_offset_mm" in f[0].message


# ----------------------------------------------------------------------------- cylinder stock
def test_cylinder_stock():
    s = st.parse_stock_option("cylinder:x:20:40:-20,0,0")
    assert s.volume_mm3 == pytest.approx(math.pi * 400 * 40, rel=3e-4)
    assert s.volume_mm3 > math.pi * 400 * 40            # circumscribed: holds the bar
    np.testing.assert_allclose(s.box_mm[[0, 3]], [-20.0, 20.0])
    assert s.box_mm[4] == pytest.approx(20.0, abs=segments.ARC_TOLERANCE_MM)
    v = np.asarray(s.solid.to_mesh64().vert_properties)[:, :3]
    assert np.hypot(v[:, 1], v[:, 2]).max() <= 20.0 + segments.ARC_TOLERANCE_MM
    z = st.parse_stock_option("cylinder:Z:5:10")
    np.testing.assert_allclose(z.box_mm[[2, 5]], [0.0, 10.0])
    y = st.parse_stock_option("cylinder:y:5:10:1,2,3")
    np.testing.assert_allclose(y.box_mm[[1, 4]], [2.0, 12.0])
    for text, word in (("cylinder:q:20:40", "'q'"), ("cylinder:x:abc:40", "'abc'"),
                       ("cylinder:x:-1:40", "radius must be a positive number of mm, at most 1e+06, got -1.0"),
                       ("cylinder:x:20:0", "length must be a positive number of mm, at most 1e+06, got 0.0"),
                       ("cylinder:x:20:40:1,2", "'1,2'"), ("cylinder:x:20", "expected cylinder:AXIS")):
        with pytest.raises(OrthoglideError, match=re.escape(word)) as e:
            st.parse_stock_option(text)
        assert text in str(e.value)


# --------------------------------------------------------------------------- the 5-axis sample
def _samples():
    spec = importlib.util.spec_from_file_location("make_samples", ROOT / "samples" / "make_samples.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def sample_canon():
    """samples/5axis/indexed-ac.nc as canon records, from the move list the file is written from."""
    ms = _samples()
    lines, at = ms.indexed_ac_lines()
    assert (ROOT / "samples" / "5axis" / "indexed-ac.nc").read_text() == "\n".join(lines) + "\n"
    moves = ms.indexed_ac_moves()
    first = moves[0]
    mv = Moves(start=first[1:4], abc=(first[4], 0.0, first[5]), feed_mm_s=ms.INDEXED_FEED_MM_S)
    for (kind, x, y, z, a, c, _), line in zip(moves, at):
        r = mv.line(canon.RAPID if kind == "G0" else canon.FEED, (x, y, z), (a, 0.0, c))
        r["line"] = line
    mv.rows[-1]["line"] = at[-1]
    return ms, mv.array()


def test_five_axis_sample_simulation():
    """The sample's stated outcome on samples/machine-5axis.toml: the block stays in the cube at
    every orientation, every tool point is reachable, no stock finding, 2304 mm^3 removed."""
    ms, mv = sample_canon()
    m = Machine.from_toml(ROOT / "samples" / "machine-5axis.toml")
    sidecar = ROOT / "samples" / "5axis" / "indexed-ac.camotics.json"
    stock = st.parse_stock_option(str(sidecar), mv)
    tools = tools_from_camotics(sidecar)
    assert simulation.check_fit(stock, m, mv) == []
    # every tool point within reach (the cube, the strokes, psi), 50 points along every move
    mvs = mv[np.isin(mv["kind"], canon.MOTION_KINDS)]
    u = np.linspace(0.0, 1.0, 50)[None, :, None]
    xyz = mvs["start"][:, None] + u * (mvs["end"] - mvs["start"])[:, None]
    a0, a1 = T.table_angles(m.kinematics, mvs["start_abc"]), T.table_angles(m.kinematics, mvs["end_abc"])
    ang = a0[:, None] + u * (a1 - a0)[:, None]
    X = np.concatenate([xyz, ang], axis=2).reshape(-1, 5)
    assert np.all(m.kinematics.reachability(X) == 0)
    r = simulation.simulate(mv, tools, stock, m, files=["indexed-ac.nc"])
    assert r.findings == []
    assert r.removed_volume_mm3 == pytest.approx(2304.0, rel=2e-4)
    assert r.watertight


def test_five_axis_sample_end_to_end(tmp_path):
    """The whole command on the sample: interpreted with its A/C words, checked, retimed
    jerk-limited in five joints, simulated in the part frame (the same removal as above), exit 0,
    and its five-column stream within every joint's limits."""
    from orthoglide_cam.output import setpoints
    from orthoglide_cam.job import JobOptions, run_job
    m = Machine.from_toml(ROOT / "samples" / "machine-5axis.toml")
    res = run_job(ROOT / "samples" / "5axis" / "indexed-ac.nc", JobOptions(machine=m, out_dir=str(tmp_path)))
    assert res.ok, res.findings
    assert not [f for f in res.findings if f.severity != "info"], res.findings
    assert res.sim.removed_volume_mm3 == pytest.approx(2304.0, rel=2e-4)
    assert res.plan.jerk_limited
    t, rho, line = setpoints.read(res.outputs["setpoints"])
    assert rho.shape[1] == 5
    r = setpoints.finite_difference_ratios(rho, m.servo_rate_hz, res.machine)
    assert r["peak_joint_velocity_ratio"] <= 1.005 and r["peak_joint_acceleration_ratio"] <= 1.01
    assert r["peak_joint_jerk_ratio"] <= 1.01
    assert rho[:, 3].min() == pytest.approx(0.0, abs=1e-9) and rho[:, 3].max() == pytest.approx(90.0, abs=1e-6)


def test_cylinder_stock_on_the_command_line(tmp_path):
    """--stock cylinder:... through the command: a bad value is exit 2 in one line naming it; a
    good one simulates (a 3-axis pass along the top of a bar: removed > 0, the bar's box)."""
    import json
    from click.testing import CliRunner
    from orthoglide_cam.cli import main
    prog = tmp_path / "bar.nc"
    prog.write_text("G21 G90 G17\nT1 M6\nS10000 M3\nG0 X-30 Y0 Z15\nG0 Z9\nG1 X30 F600\nG0 Z15\nM30\n")
    r = CliRunner().invoke(main, [str(prog), "--stock", "cylinder:x:abc:40", "--check"])
    assert r.exit_code == 2 and "'abc'" in r.output and len(r.output.strip().splitlines()) == 1, r.output
    r = CliRunner().invoke(main, [str(prog), "--stock", "cylinder:x:10:40:-20,0,0", "--tool", "1:flat:6",
                                  "--check", "--json", str(tmp_path / "r.json")])
    assert r.exit_code == 0, r.output
    data = json.loads((tmp_path / "r.json").read_text())
    sim = data["stock"]
    assert sim["removed_volume_mm3"] > 0
    np.testing.assert_allclose(sim["box_mm"][:2], [-20.0, -10.0], atol=0.01)
    assert sim["source"].startswith("--stock cylinder") and sim["inside_cube"]


def test_c_turn_sweeps_the_solid_of_revolution():
    """AC table at A90 (the tool axis the part's +Y), C turning a full turn with the tool point
    held still: the cutter (radius R, flutes L) turns about the part's Z through its tip, and
    sweeps exactly |h| <= R, rho <= sqrt(L^2 + R^2 - h^2): volume 2 pi R (L^2 + 2 R^2 / 3). The
    simulated tool encloses the real one and exceeds it by at most the tolerance, so the removed
    volume lies between that formula and the formula for R + tol, L + tol."""
    m = table_machine("AC")
    tol = 0.05
    mv = Moves(start=(0.0, 0.0, -15.0), abc=(90.0, 0.0, 0.0))
    mv.line(canon.FEED, abc=(90.0, 0.0, 360.0))
    tools = {1: Tool(1, "flat", 6.0, flute_length_mm=10.0)}
    r = simulation.simulate(mv.array(), tools, st.Stock.from_box((-40, -40, -40, 40, 40, 10)), m,
                    tool_tolerance_mm=tol, workers=1)

    def swept(R, L):
        return 2 * math.pi * R * (L ** 2 + 2 * R ** 2 / 3)
    assert swept(3.0, 10.0) <= r.removed_volume_mm3 <= swept(3.0 + tol, 10.0 + tol)
    print(f"C turn: removed {r.removed_volume_mm3:.2f} mm^3, formula {swept(3.0, 10.0):.2f} "
          f"(+{100 * (r.removed_volume_mm3 / swept(3.0, 10.0) - 1):.3f} %), {r.sweeps} pose hulls")


def random_table_program(layout, seed):
    r = np.random.default_rng(seed)
    mv = Moves(start=(0.0, 0.0, 30.0))
    for _ in range(12):
        abc = np.zeros(3)
        abc[[{"a": 0, "b": 1, "c": 2}[n] for n in table_machine(layout).kinematics.angle_names]] = \
            r.uniform(-40, 40, 2 if len(layout) == 2 else 1)
        mv.line(r.choice([canon.RAPID, canon.FEED]), r.uniform(-25, 25, 3), abc)
        if r.random() < 0.2:
            mv.spindle(0.0)
    return mv.array()


@pytest.mark.parametrize("layout,seed", [("AC", 1), ("BC", 2)])
def test_moment_checks_match_the_exhaustive_reference(layout, seed, monkeypatch):
    """Random moves that turn the table and crash: the early clearing of the material still
    there gives the findings, text for text, of subtracting every earlier cut first."""
    tools = {1: Tool(1, "flat", 6.0, flute_length_mm=8.0, holder_diameter_mm=20.0, holder_length_mm=20.0)}
    args = (random_table_program(layout, seed), tools, st.Stock.from_box((-20, -20, -20, 20, 20, 0)),
            table_machine(layout))
    fast = simulation.simulate(*args, tool_tolerance_mm=0.1, workers=1)
    monkeypatch.setattr(timeline.Timeline, "exhaustive", True)
    ref = simulation.simulate(*args, tool_tolerance_mm=0.1, workers=1)
    assert {f.code for f in fast.findings} >= {"RAPID_INTO_STOCK", "HOLDER_COLLISION"}
    assert [f.to_dict() for f in fast.findings] == [f.to_dict() for f in ref.findings]
    assert fast.removed_volume_mm3 == ref.removed_volume_mm3


def test_material_left_above_an_assumed_flute_length():
    """The slot cut 2 mm deep with 1 mm flutes leaves material above the flutes in the
    simulation; a rapid back along the axis then meets it. With the flute length stated both are
    errors; with it assumed, HOLDER_COLLISION and the rapid rest on it: warnings that say so."""
    from orthoglide_cam.sim.tooling import ToolSource
    m = Moves(start=(-30.0, 35.0, -15.0), abc=(90.0, 0.0, 0.0))
    m.line(canon.RAPID, (-30.0, 35.0, -15.0))
    m.line(canon.FEED, (-30.0, 18.0, -15.0))
    m.line(canon.FEED, (30.0, 18.0, -15.0))        # the shank rubs the face: HOLDER_COLLISION
    m.line(canon.RAPID, (-30.0, 18.0, -15.0))      # back along the slot: the shank meets what is left
    mv = m.array()
    short = {1: Tool(1, "flat", 6.0, flute_length_mm=1.0)}
    machine = table_machine("A")
    stated = simulation.simulate(mv, short, st.Stock.from_box(BLOCK), machine, workers=1,
                         tool_sources={1: ToolSource("--tool")})
    assumed = simulation.simulate(mv, short, st.Stock.from_box(BLOCK), machine, workers=1,
                          tool_sources={1: ToolSource("--tool", assumed=("flute length",))})
    assert [(f.code, f.severity, f.line) for f in stated.findings] == [
        ("RAPID_INTO_STOCK", "error", 4), ("HOLDER_COLLISION", "error", 3)]
    assert "the shank of T1" in stated.findings[0].message
    assert [(f.code, f.severity, f.line) for f in assumed.findings] == [
        ("RAPID_INTO_STOCK", "warning", 4), ("HOLDER_COLLISION", "warning", 3)]
    assert "the material left above T1's assumed flute length from line 3" in assumed.findings[0].message


def test_spindle_side_sinks_into_the_part():
    """A cut 10 mm down the tilted axis, deeper than the whole tool (6 mm flutes held at 6 mm:
    no shank, no holder): what holds it goes into the material too."""
    m = Moves(start=(0.0, 35.0, -15.0), abc=(90.0, 0.0, 0.0))
    m.line(canon.RAPID, (-30.0, 35.0, -15.0))
    m.line(canon.FEED, (-30.0, 10.0, -15.0))
    m.line(canon.FEED, (30.0, 10.0, -15.0))
    tools = {1: Tool(1, "flat", 6.0, flute_length_mm=6.0, stick_out_mm=6.0)}
    r = simulation.simulate(m.array(), tools, st.Stock.from_box(BLOCK), table_machine("A"), workers=1)
    hits = [f for f in r.findings if f.code == "HOLDER_COLLISION"]
    assert [(f.line, f.severity) for f in hits] == [(3, "error")]
    assert "the spindle side (above the tool's modelled 6 mm)" in hits[0].message
