"""Tool path geometry: exact lines, arcs and helices, blends within tolerance, stops, G64 Q."""
import math

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.path import toolpath
from orthoglide_cam.errors import OrthoglideError
from orthoglide_cam.machine import Machine
from motions import arc, moves

M = Machine.default()


def prog(P):
    return M.to_program(P)


def numeric_derivatives(tp, s, seg, h=1e-5):
    Pp = tp.evaluate(s + h, seg)[0]
    Pm = tp.evaluate(s - h, seg)[0]
    P0 = tp.evaluate(s, seg)[0]
    return (Pp - Pm) / (2 * h), (Pp - 2 * P0 + Pm) / (h * h)


def test_line_is_exact_and_unit_speed():
    tp = toolpath.build(moves([[0, 0, 0], [30, 40, 0]]), M)
    assert tp.n_segments == 1 and math.isclose(tp.path_length_mm, 50.0)
    s = np.linspace(0, 50, 11)
    P, dP, ddP = tp.evaluate(s)
    assert np.allclose(M.to_program(P), np.outer(s / 50, [30, 40, 0]), atol=1e-12)
    assert np.allclose(np.linalg.norm(dP, axis=1), 1) and np.all(ddP == 0)


@pytest.mark.parametrize("plane", [17, 18, 19])
@pytest.mark.parametrize("turns", [1, -1, 2])
def test_arc_geometry_and_derivatives(plane, turns):
    first, second, axis = canon.PLANE_AXES[plane]
    r = 7.0
    c = np.zeros(3)
    start = np.zeros(3)
    start[first] = r
    end = np.zeros(3)
    end[second], end[axis] = r, 3.0                              # quarter turn plus a helix rise
    tp = toolpath.build(arc(start, end, c, plane, turns), M)
    quarter = 0.5 * math.pi if turns > 0 else 1.5 * math.pi      # CW goes the long way round
    sweep = quarter + 2 * math.pi * (abs(turns) - 1)
    assert math.isclose(tp.sweep[0], sweep, rel_tol=1e-12)
    assert math.isclose(tp.path_length_mm, math.hypot(r * sweep, 3.0), rel_tol=1e-12)
    s = np.linspace(0, tp.path_length_mm, 50)
    P, dP, ddP = tp.evaluate(s)
    p = M.to_program(P)
    # on the cylinder, rising linearly, ending at the programmed end
    assert np.allclose(np.hypot(p[:, first], p[:, second]), r, atol=1e-9)
    assert np.allclose(p[:, axis], 3.0 * s / tp.path_length_mm, atol=1e-9)
    assert np.allclose(p[-1], end, atol=1e-9) and np.allclose(p[0], start, atol=1e-9)
    # direction of travel: counter-clockwise about the plane normal for turns > 0
    t0 = dP[0]
    normal = canon.PLANE_NORMAL[plane]
    assert np.sign(np.dot(np.cross(start - c, t0), normal)) == np.sign(turns)
    # arc-length parametrisation and analytic derivatives match finite differences
    assert np.allclose(np.linalg.norm(dP, axis=1), 1, atol=1e-12)
    nd1, nd2 = numeric_derivatives(tp, s[1:-1], np.zeros(48, int))
    assert np.allclose(dP[1:-1], nd1, atol=1e-8) and np.allclose(ddP[1:-1], nd2, atol=2e-4)


def test_full_circle_and_radius_mismatch():
    tp = toolpath.build(arc([5, 0, 0], [5, 0, 0], [0, 0, 0]), M)
    assert math.isclose(tp.path_length_mm, 2 * math.pi * 5, rel_tol=1e-12)
    # rs274 tolerates a small radius difference: the path still ends on the programmed end
    tp = toolpath.build(arc([5, 0, 0], [0, 5.002, 0], [0, 0, 0]), M)
    P = M.to_program(tp.evaluate(np.array([tp.path_length_mm]), np.array([0]))[0])
    assert np.allclose(P[0], [0, 5.002, 0], atol=1e-9)
    s = np.linspace(0.1, tp.path_length_mm - 0.1, 20)
    nd1, nd2 = numeric_derivatives(tp, s, np.zeros(20, int))
    P, dP, ddP = tp.evaluate(s, np.zeros(20, int))
    assert np.allclose(dP, nd1, atol=1e-8) and np.allclose(ddP, nd2, atol=2e-4)


def test_zero_length_moves_are_dropped():
    m = moves([[0, 0, 0], [10, 0, 0], [10, 0, 0], [10, 0, 1e-8], [10, 10, 0]])
    tp = toolpath.build(m, M)
    assert not np.any(tp.length < toolpath.ZERO_LENGTH_MM)
    assert set(tp.line.tolist()) == {10, 40}


def test_blend_stays_within_tolerance_and_is_tangent():
    tol = 0.02
    pts = [[0, 0, 0], [20, 0, 0], [20, 15, 5], [0, 30, 0], [5, 30, 0]]
    tp = toolpath.build(moves(pts, blend_tol_mm=tol), M)
    assert tp.blend.sum() == 3 and not tp.stop_after[:-1].any()
    # tangent continuity at every join; positions continuous
    k = np.arange(tp.n_segments - 1)
    Pl, dl, _ = tp.evaluate(tp.s0[1:-1], k)
    Pr, dr, _ = tp.evaluate(tp.s0[1:-1], k + 1)
    assert np.allclose(Pl, Pr, atol=1e-9) and np.allclose(dl, dr, atol=1e-9)
    # every blend stays within tol of its corner, and the deviation is reached (not over-cautious)
    for j, corner in enumerate(np.asarray(pts)[1:-1]):
        b = np.flatnonzero(tp.blend)[j]
        s = np.linspace(tp.s0[b], tp.s0[b + 1], 201)
        p = prog(tp.evaluate(s, np.full(201, b))[0])
        dev = np.min(np.linalg.norm(p - corner, axis=1))
        assert dev <= tol + 1e-9 and dev > 0.5 * tol


@pytest.mark.parametrize("share", [0.3, 0.5])
def test_blends_keep_to_their_share_of_the_tolerance(share):
    """``blend_share``: line blends and an arc corner's biarc stay within that share of the
    tolerance, and reach most of it; the tolerance the stream may use stays the whole one."""
    tol = 0.02
    pts = [[0, 0, 0], [20, 0, 0], [20, 15, 5], [0, 30, 0], [5, 30, 0]]
    a = arc([5, 30, 0], [10, 25, 0], [10, 30, 0], line=99)         # arrives heading -y: a corner
    m = np.concatenate([moves(pts, blend_tol_mm=tol), a])
    m["blend_tol_mm"] = tol
    whole = toolpath.build(m, M)
    tp = toolpath.build(m, M, blend_share=share)
    assert tp.blend.sum() == whole.blend.sum() >= 4 and not tp.stop_after[:-1].any()
    np.testing.assert_array_equal(tp.blend_tolerance_mm, whole.blend_tolerance_mm)
    P = M.to_program(tp.sample_points(step_mm=0.001, arc_step_rad=0.001))
    for corner in np.asarray(pts)[1:]:
        dev = np.min(np.linalg.norm(P - corner, axis=1))
        assert 0.2 * share * tol < dev <= share * tol + 1e-6     # the samples 1 um apart


def test_machine_default_tolerance_and_short_segments():
    pts = [[0, 0, 0], [0.05, 0, 0], [0.05, 0.05, 0]]   # lines too short for the tolerance
    tp = toolpath.build(moves(pts), M)
    b = np.flatnonzero(tp.blend)[0]
    assert tp.blend_tolerance_mm[b] == M.blend_tolerance_mm
    # the blend uses at most half of either line
    assert tp.r0[b] * math.tan(math.pi / 4) <= 0.025 + 1e-12


def test_stops_under_exact_path_events_and_reversals():
    pts = [[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]]
    tp = toolpath.build(moves(pts, path_mode=canon.EXACT_PATH), M)
    assert not tp.blend.any() and tp.stop_after.all()
    tp = toolpath.build(moves(pts, path_mode=canon.EXACT_STOP), M)
    assert tp.stop_after.all()
    # a dwell between two moves: a stop there, the event recorded with its duration
    m = moves(pts[:3])
    d = canon.empty(1)
    d["kind"], d["line"], d["duration_s"] = canon.DWELL, 15, 0.5
    tp = toolpath.build(np.concatenate([m[:1], d, m[1:]]), M)
    assert not tp.blend.any() and tp.stop_after[0]
    assert tp.event_duration_s.tolist() == [0.5] and tp.event_stop.tolist() == [1]
    # straight back on itself: no blend can do that, the machine stops
    tp = toolpath.build(moves([[0, 0, 0], [10, 0, 0], [0, 0, 0]]), M)
    assert not tp.blend.any() and tp.stop_after[0]


def test_arc_joins_tangent_pass_sharp_stop():
    line_in = moves([[-10, 0, 0], [0, 0, 0]])
    # tangent: the arc starts heading +x at the origin (centre above it)
    a = arc([0, 0, 0], [5, 5, 0], [0, 5, 0], line=2)
    tp = toolpath.build(np.concatenate([line_in, a]), M)
    assert not tp.stop_after[0] and not np.isfinite(tp.cap_after_mm_s[0])
    # slightly kinked (5e-4 rad): passes with a speed cap
    a2 = arc([0, 0, 0], [5, 5, 0], [0.0025, 5, 0], line=2)
    tp = toolpath.build(np.concatenate([line_in, a2]), M)
    assert not tp.stop_after[0] and np.isfinite(tp.cap_after_mm_s[0])
    # sharp, under G61: stops
    a3 = arc([0, 0, 0], [5, -5, 0], [5, 0, 0], line=2)
    m3 = np.concatenate([line_in, a3])
    m3["path_mode"] = canon.EXACT_PATH
    assert toolpath.build(m3, M).stop_after[0]


@pytest.mark.parametrize("second", ["arc", "helix", "line_after_arc", "arc_to_arc"])
def test_arc_corners_get_biarc_blends_within_tolerance(second):
    tol = 0.01
    line_in = moves([[-10, 0, 0], [0, 0, 0]], blend_tol_mm=tol)
    a = arc([0, 0, 0], [5, -5, 0], [5, 0, 0], line=2)             # leaves the corner heading -y
    if second == "helix":
        a = arc([0, 0, 0], [5, -5, 2], [5, 0, 0], line=2)
    parts = [line_in, a]
    corners = [np.zeros(3)]
    if second == "line_after_arc":
        parts = [a, moves([[5, -5, 0], [5, -15, 0]], blend_tol_mm=tol)]  # arc ends heading +x
        corners = [np.array([5.0, -5, 0])]
    if second == "arc_to_arc":
        b = arc([5, -5, 0], [10, 0, 0], [10, -5, 0], turns=-1, line=3)  # reverse curvature, kinked
        parts = [line_in, a, b]
        corners = [np.zeros(3), np.array([5.0, -5, 0])]
    m = np.concatenate(parts)
    m["blend_tol_mm"] = tol
    tp = toolpath.build(m, M)
    assert not tp.stop_after[:-1].any() and tp.blend.sum() >= 2 * len(corners) - 1
    k = np.arange(tp.n_segments - 1)
    Pl, dl, _ = tp.evaluate(tp.s0[1:-1], k)
    Pr, dr, _ = tp.evaluate(tp.s0[1:-1], k + 1)
    assert np.allclose(Pl, Pr, atol=1e-9) and np.allclose(dl, dr, atol=1e-7)
    P = M.to_program(tp.sample_points(step_mm=0.001, arc_step_rad=0.001))
    for c in corners:
        dev = np.min(np.linalg.norm(P - c, axis=1))
        assert 0.2 * tol < dev <= tol + 1e-9
    # the path still ends where the program does
    assert np.allclose(P[-1], m["end"][-1], atol=1e-9)


def test_naive_cam_merging():
    x = np.linspace(0, 10, 41)
    y = 0.001 * np.sin(x * 3)              # within Q = 0.005 of the straight line
    pts = np.c_[x, y, np.zeros_like(x)]
    tp = toolpath.build(moves(pts, naive_tol_mm=0.005), M)
    assert tp.n_segments == 1
    # every absorbed line still has a start position along the path, in order
    assert len(tp.mark_line) == 40 and np.all(np.diff(tp.mark_s) >= 0)
    tp = toolpath.build(moves(pts, naive_tol_mm=0.0001), M)
    assert tp.n_segments > 20
    tp = toolpath.build(moves(pts), M)     # no Q: nothing merged
    assert len(set(tp.line.tolist())) == 40


@pytest.mark.parametrize("compiled", [False, True])
def test_a_point_at_the_chord_end_merges_however_the_sums_round(compiled):
    """G64 Q: a point at the end of the chord (t = 1 but for rounding: here 1 + 1e-13) is on
    it; one 1 um past the end is not (a reversal)."""
    for past, merged in ((1e-12, True), (1e-3, False)):
        m = moves(np.array([[0.0, 0, 0], [10.0 + past, 0, 0], [10.0, 0, 0]]), naive_tol_mm=0.01)
        keep, _, _ = toolpath._merge_collinear(m, np.arange(len(m)), compiled=compiled)
        assert len(keep) == (1 if merged else 2), past


def _merge_inputs(m):
    """_merge_collinear's rows for motions m: every row a move."""
    return m, np.arange(len(m))


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_merge_gives_the_reference_runs(seed):
    """G64 Q's compiled merge against its numpy form on wavy rasters (points on both sides of Q,
    reversals, zero-length moves, runs longer than Q_MERGE_MAX_POINTS): the same runs and ends."""
    rng = np.random.default_rng(seed)
    n = 3000
    x = np.cumsum(rng.choice([0.0, 0.05, 0.2, 1.0], n, p=[0.02, 0.5, 0.4, 0.08]) * rng.choice([1, 1, 1, -1], n))
    pts = np.c_[x, 1e-3 * rng.normal(size=n) + 0.004 * np.sin(x), 1e-3 * rng.normal(size=n)]
    m = moves(pts, naive_tol_mm=float(rng.choice([0.001, 0.003, 0.01])))
    ref = toolpath._merge_collinear(*_merge_inputs(m), compiled=False)
    got = toolpath._merge_collinear(*_merge_inputs(m), compiled=True)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    for a, b in zip(got[2], ref[2]):
        np.testing.assert_array_equal(a, b)
    assert 10 < len(ref[0]) < n - 10          # some merged, some not


def test_the_compiled_merge_gives_the_reference_runs_on_corpus_programs():
    """The same on corpus programs with G64 P (Q = P): a V-carving, a PCB isolation job."""
    from pathlib import Path
    from orthoglide_cam import gcode
    corpus = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus"
    names = ["programs/vcarve.ngc", "programs-more/pcb2gcode__example_board__front.ngc"]
    if not all((corpus / n).exists() for n in names):
        pytest.skip("shared corpus absent")
    merged = 0
    for n in names:
        mo = gcode.interpret(corpus / n).motions
        rows = np.flatnonzero(np.isin(mo["kind"], [canon.FEED, canon.RAPID, canon.ARC]))
        ref = toolpath._merge_collinear(mo, rows, compiled=False)
        got = toolpath._merge_collinear(mo, rows, compiled=True)
        for a, b in zip((got[0], got[1], *got[2]), (ref[0], ref[1], *ref[2])):
            np.testing.assert_array_equal(a, b)
        merged += len(rows) - len(ref[0])
    assert merged > 100


def test_feed_required_and_inverse_time():
    m = moves([[0, 0, 0], [10, 0, 0]])
    m["feed_mm_s"] = np.nan
    with pytest.raises(OrthoglideError) as e:
        toolpath.build(m, M)
    assert e.value.line == 10
    m["duration_s"] = 2.0
    tp = toolpath.build(m, M)
    assert math.isclose(tp.feed_mm_s[0], 5.0)


def test_gauge_length_change_inserts_connecting_rapid():
    from dataclasses import replace
    from orthoglide_cam.machine import Tool
    m2 = replace(M, tools={1: Tool(1, gauge_length_mm=0.0), 2: Tool(2, gauge_length_mm=30.0)})
    a = moves([[0, 0, 0], [10, 0, 0]], tool=1)
    tc = canon.empty(1)
    tc["kind"], tc["line"], tc["tool"] = canon.TOOL_CHANGE, 12, 2
    b = moves([[10, 0, 0], [10, 10, 0]], tool=2)
    tp = toolpath.build(np.concatenate([a, tc, b]), m2)
    assert tp.n_segments == 3 and tp.rapid[1] and math.isclose(tp.length[1], 30.0)
    assert tp.stop_after[:2].all()


def test_no_sliver_segments_between_blends_of_short_moves():
    """Blends on 0.04 mm moves whose lengths differ by ~1e-4 mm (rs274's 4 decimals): every move
    is either used up by its two blends or leaves at least REMAINDER_MIN_MM; no zero-length
    segment; the path stays continuous and within the tolerance of the corners."""
    x = np.arange(400) * 0.04
    x = np.round(x + 1e-4 * (np.arange(400) % 3 == 0), 4)
    z = np.round(0.3 * np.sin(x / 0.7), 4)
    pts = np.column_stack([x - 8, np.zeros_like(x), z])
    m = moves(pts, feed=40.0, path_mode=canon.BLEND, blend_tol_mm=0.01)
    tp = toolpath.build(m, M)
    L = tp.length
    assert L.min() >= toolpath.REMAINDER_MIN_MM * (1 - 1e-9)
    # continuity at every join
    k = np.arange(1, tp.n_segments)
    left = tp.evaluate(tp.s0[k], k - 1)[0]
    right = tp.evaluate(tp.s0[k], k)[0]
    assert np.max(np.linalg.norm(left - right, axis=1)) < 1e-9
    # within tolerance of the programmed polyline
    P = M.to_program(tp.sample_points(0.002))
    a, b = pts[:-1], pts[1:]
    ab = b - a
    t = np.clip(((P[:, None, :] - a) * ab).sum(2) / (ab * ab).sum(1), 0, 1)
    dist = np.linalg.norm(P[:, None, :] - (a + t[..., None] * ab), axis=2).min(1)
    assert dist.max() <= 0.01 + 1e-9


def test_tool_length_offset_is_taken_off_the_canonical_positions():
    """G43: the canonical positions include the tool length offset; the controlled point is the
    tip (position - tool_offset) plus the gauge length along the tool axis, as in
    reach.check."""
    from dataclasses import replace
    from orthoglide_cam.machine import Tool
    m2 = replace(M, tools={2: Tool(2, gauge_length_mm=30.0)})
    offset = np.array([0.0, 0.0, 12.5])
    tips = np.array([[0, 0, 0], [10, 0, 0], [10, 10, -3]], float)
    a = moves(tips + offset, tool=2, tool_offset=offset)
    c = arc(tips[-1] + offset, [0, 10, -3] + offset, [5, 10, -3] + offset, turns=1)
    c["tool"], c["tool_offset"], c["line"] = 2, offset, 99
    m = np.concatenate([a, c])
    tp = toolpath.build(m, m2)
    plain = m.copy()
    for f in ("start", "end", "center"):
        plain[f] -= offset
    plain["tool_offset"] = 0.0
    ref = toolpath.build(plain, m2)
    s = np.linspace(0, tp.path_length_mm, 200)
    assert math.isclose(tp.path_length_mm, ref.path_length_mm, rel_tol=1e-12)
    assert np.allclose(tp.position(s), ref.position(s), atol=1e-9)
    # the programmed end points, as tips, plus the gauge length
    P = tp.position(np.array([0.0, tp.path_length_mm]))
    want = m2.to_machine(np.array([tips[0], [0, 10, -3]]), 30.0)
    assert np.allclose(P, want, atol=1e-9)
    # and not the offset position itself (the old rule was 12.5 mm off along the tool axis)
    assert np.linalg.norm(P[0] - m2.to_machine(tips[0] + offset, 30.0)) > 12.0


def test_sample_points_in_chunks_are_the_same_points():
    m = moves([[0, 0, 0], [3, 0, 0], [3, 2, 1], [0, 2, 1]], feed=40.0, path_mode=canon.BLEND, blend_tol_mm=0.05)
    tp = toolpath.build(m, M)
    P = tp.sample_points(0.01)
    parts = list(tp.iter_sample_points(0.01, chunk=97))
    assert max(len(p) for p in parts) <= 97
    assert np.array_equal(np.concatenate(parts), P)
    # at most a step apart, from the path's start to its end
    assert np.max(np.linalg.norm(np.diff(P, axis=0), axis=1)) <= 0.01 + 1e-12
    assert np.allclose(P[0], tp.position(np.array([0.0]))[0]) and np.allclose(P[-1], tp.position(np.array([tp.path_length_mm]))[0])


@pytest.mark.parametrize("radius", [0.025, 0.5, 20.0])
def test_sample_points_keep_arc_chords_within_the_sag(radius):
    """With ``arc_sag_mm`` every chord of an arc stays within it of the arc, and no finer than it
    needs (a 0.025 mm corner arc gets tens of points, not thousands at a fixed 0.002 rad)."""
    sag = 1e-5
    c = np.array([10.0, 10.0, 0.0])
    p = c - [radius, 0.0, 0.0]
    tp = toolpath.build(arc(p, p, c, feed=20.0), M)
    P = tp.sample_points(step_mm=0.05, arc_sag_mm=sag)
    centre = M.to_machine(c)[0]
    mids = 0.5 * (P[1:] + P[:-1])
    chord_sag = radius - np.linalg.norm(mids - centre, axis=1)
    assert chord_sag.max() <= sag * (1 + 1e-6)
    angle = 2 * math.pi / (len(P) - 1)
    by_sag = 2 * math.acos(1 - sag / radius)
    by_step = 0.05 / radius
    assert angle == pytest.approx(min(by_sag, by_step), rel=0.05)


def test_sharp_corners_between_long_moves_stop_where_the_jerk_limited_stream_asks():
    """``stop_above_rad``: a 90 degree corner between 10 mm moves stops (its blend within 0.01 mm
    trims 0.024 mm of them); the same corner between 0.02 mm moves, where stopping at every
    vertex of a dense polyline would be slower, still blends, and so do gentle corners; the
    default build blends all three."""
    long_pts = [[0, 0, 0], [10, 0, 0], [10, 10, 0], [20, 12, 0]]           # 90 deg, then 78.7 deg
    gentle = [[0, 20, 0], [10, 20, 0], [20, 22, 0]]                         # 11.3 deg
    tiny = [[0, 40, 0], [0.02, 40, 0], [0.02, 40.02, 0], [0.04, 40.02, 0]]  # 90 deg, 0.02 mm moves
    for pts, stops_at in ((long_pts, 2), (gentle, 0), (tiny, 0)):
        m = moves(pts, feed=100.0, blend_tol_mm=0.01)
        default = toolpath.build(m, M)
        sharp = toolpath.build(m, M, stop_above_rad=math.radians(60.0))
        assert default.stop_after[:-1].sum() == 0 and default.blend.sum() == len(pts) - 2
        assert sharp.stop_after[:-1].sum() == stops_at, pts
        assert sharp.blend.sum() == len(pts) - 2 - stops_at
        assert sharp.path_length_mm > default.path_length_mm - 1e-9 or stops_at == 0


@pytest.mark.parametrize("name", ["pocket-helical.nc", "arcs-3planes.nc", "engrave.nc"])
def test_the_compiled_evaluation_is_the_numpy_one_bit_for_bit(name):
    """``ToolPath.evaluate(compiled=True)`` (``evaluate_kernel``, numba: TOPP-RA's windows read
    every gridpoint) against its numpy form on lines, arcs in three planes and helices: the same
    P, P', P'' bits at 100,000 random arc lengths, the segments' starts and ends, on the segment
    found and on a forced one (the left side of a join)."""
    from pathlib import Path
    from orthoglide_cam import gcode
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / name)
    tp = toolpath.build(prog.motions, Machine.default(), program=prog)
    assert np.any(tp.kind != toolpath.LINE)
    rng = np.random.default_rng(9)
    s = np.concatenate([rng.uniform(0, tp.s0[-1], 100_000), tp.s0])
    seg = tp.segment_at(s)
    for forced in (None, np.maximum(seg - (s == tp.s0[seg]), 0)):
        for a, b in zip(tp.evaluate(s, forced, compiled=True), tp.evaluate(s, forced)):
            np.testing.assert_array_equal(a, b)
