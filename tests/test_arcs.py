"""One arc geometry (``arcs.geometry``): its full-turn rule, points and true extent, and every
consumer (tool path, stock segments, canonical text lengths, the program extent of ``--origin
auto``) agreeing with it on random arcs."""
import math

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orthoglide_cam.path import arcs, toolpath
from orthoglide_cam import canon, job
from orthoglide_cam.gcode import canon_text
from orthoglide_cam.sim import segments
from orthoglide_cam.cli import main
from orthoglide_cam.errors import OrthoglideError
from orthoglide_cam.machine import Machine
from motions import arc

M = Machine.default()
TWO_PI = 2 * math.pi


def make_arc(plane, ccw, radius, start_angle, sweep, axial, turns=1, full=False, centre=(0, 0, 0)):
    """An arc record whose end lies ``sweep`` rad from its start (|sweep| < 2 pi) in the motion's
    direction, or on the start (``full``)."""
    a, b, n = canon.PLANE_AXES[plane]
    c = np.asarray(centre, float)
    start, end = c.copy(), c.copy()
    start[a] += radius * math.cos(start_angle)
    start[b] += radius * math.sin(start_angle)
    if full:
        end[a], end[b] = start[a], start[b]
    else:
        th = start_angle + (sweep if ccw else -sweep)
        end[a] += radius * math.cos(th)
        end[b] += radius * math.sin(th)
    end[n] += axial
    return arc(start, end, c, plane, turns if ccw else -turns)


# ------------------------------------------------------------------ the geometry itself
def test_full_turn_rule_is_a_distance_in_the_plane():
    # end 0.5e-8 mm from the start: a full turn; 2e-8 mm: the small arc, in either direction
    for ccw in (True, False):
        for r in (0.5, 10.0, 1e4):
            near = arcs.geometry(make_arc(17, ccw, r, 0.3, 0.5e-8 / r, 0.0))
            far = arcs.geometry(make_arc(17, ccw, r, 0.3, 2e-8 / r, 0.0))
            assert near.turn_angle[0] == TWO_PI
            assert far.turn_angle[0] == pytest.approx(2e-8 / r, rel=1e-6)
            assert np.sign(near.sweep[0]) == np.sign(far.sweep[0]) == (1 if ccw else -1)
    # P turns add whole turns to either
    g = arcs.geometry(make_arc(18, False, 5.0, 1.0, 0.5 * math.pi, 2.0, turns=3))
    assert g.sweep[0] == pytest.approx(-(0.5 * math.pi + 2 * TWO_PI))
    g = arcs.geometry(make_arc(19, True, 5.0, 1.0, 0.0, 2.0, turns=2, full=True))
    assert g.sweep[0] == pytest.approx(2 * TWO_PI) and g.axial[0] == pytest.approx(2.0)
    # a zero-angle move with a radius change rs274 accepted: a full turn (as LinuxCNC runs it)
    m = arc([5, 0, 0], [5.01, 0, 0], [0, 0, 0])
    assert arcs.geometry(m).turn_angle[0] == TWO_PI


@pytest.mark.parametrize("plane", [17, 18, 19])
@pytest.mark.parametrize("ccw", [True, False])
def test_half_circle_extent_is_its_own_half(plane, ccw):
    a, b, n = canon.PLANE_AXES[plane]
    m = make_arc(plane, ccw, 10.0, 0.0, math.pi, 3.0, centre=(1, 2, 3))
    lo, hi = job.program_extent(m)
    c = np.array([1.0, 2, 3])
    want_lo, want_hi = c.copy(), c.copy()
    want_lo[a], want_hi[a] = c[a] - 10.0, c[a] + 10.0
    # counter-clockwise from the +first axis goes through +second, clockwise through -second
    if ccw:
        want_hi[b] = c[b] + 10.0
    else:
        want_lo[b] = c[b] - 10.0
    want_hi[n] += 3.0
    assert lo == pytest.approx(want_lo, abs=1e-12) and hi == pytest.approx(want_hi, abs=1e-12)


def test_nearly_straight_large_radius_arc_extent_is_its_chord_and_bulge():
    # a 100 mm chord of a 68 m radius (the real program of issue #12): the extent is the chord
    # and its 18 um bulge, not the 136 m circle
    r, half = 68000.0, 50.0
    bulge = r - math.sqrt(r * r - half * half)
    m = arc([-half, 0, -1], [half, 0, -1], [0, -(r - bulge), -1], turns=-1)
    lo, hi = job.program_extent(m)
    assert lo == pytest.approx([-half, 0, -1], abs=1e-9)
    assert hi == pytest.approx([half, bulge, -1], abs=1e-9)


def test_points_follow_the_record():
    m = make_arc(18, False, 7.0, 0.4, 2.0, -3.0, turns=2)
    g = arcs.geometry(m)
    ends = g.points(np.array([[0.0, 1.0]]))[0]
    assert ends[0] == pytest.approx(m["start"][0], abs=1e-12)
    assert ends[1] == pytest.approx(m["end"][0], abs=1e-12)
    pts = g.points(np.linspace(0, 1, 101)[None, :])[0]
    a, b, n = canon.PLANE_AXES[18]
    assert np.hypot(pts[:, a], pts[:, b]) == pytest.approx(np.full(101, 7.0))
    assert np.diff(pts[:, n]) == pytest.approx(np.full(100, -0.03))


# ------------------------------------------------------------------ every consumer agrees
_sweeps = st.one_of(
    st.floats(0.01, TWO_PI - 0.01),
    st.floats(-12, -6).map(lambda e: 10.0 ** e),                 # near zero
    st.floats(-12, -6).map(lambda e: TWO_PI - 10.0 ** e),        # near a full turn
    st.just(0.0),                                                # end on the start
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plane=st.sampled_from([17, 18, 19]), ccw=st.booleans(),
       radius=st.floats(-1, 4).map(lambda e: 10.0 ** e), start_angle=st.floats(-math.pi, math.pi),
       sweep=_sweeps, axial=st.one_of(st.just(0.0), st.floats(-20, 20)),
       turns=st.sampled_from([1, 1, 1, 2, 3]),
       centre=st.tuples(*[st.floats(-50, 50)] * 3))
def test_every_consumer_agrees_on_random_arcs(plane, ccw, radius, start_angle, sweep, axial, turns,
                                              centre):
    m = make_arc(plane, ccw, radius, start_angle, sweep, axial, turns, full=sweep == 0.0,
                 centre=centre)
    g = arcs.geometry(m)
    tol = 1e-9 * max(1.0, radius, abs(axial))
    # a full turn by the rule ends on its start, up to FULL_TURN_MM from the record's end
    tol_end = tol + arcs.FULL_TURN_MM
    turned = g.turn_angle[0]
    assert 0 < turned <= TWO_PI * turns + 1e-12
    assert np.sign(g.sweep[0]) == (1 if ccw else -1)
    # the canonical text's length is the geometry's (a true circle: rs274's length is the path's)
    assert canon_text.path_length_mm(m)[0] == pytest.approx(g.length_mm[0], rel=1e-9, abs=tol)

    # the stock's chords: vertices on the geometry's points, ending on the record's end
    seg = segments.motion_segments(m, arc_tolerance_mm=0.01)
    verts = np.vstack([seg.start, seg.end[-1:]])
    t = np.arange(len(verts)) / len(seg)
    assert verts == pytest.approx(g.points(t[None, :])[0], abs=tol_end)
    assert verts[-1] == pytest.approx(m["end"][0], abs=tol)
    assert len(seg) == arcs.arc_chord_counts(g, 0.01)[0]

    # the program extent: contains every point of the path and is reached by it
    lo, hi = job.program_extent(m)
    dense = g.points(np.linspace(0, 1, 4001)[None, :])[0]
    assert np.all(dense >= lo - tol) and np.all(dense <= hi + tol)
    step = turned / 4000                     # sampling misses an extreme by at most r (1 - cos step)
    slack = radius * (1 - math.cos(step)) + tol
    assert dense.min(0) == pytest.approx(lo, abs=slack) and dense.max(0) == pytest.approx(hi, abs=slack)

    # the tool path: the same sweep and length, and the same points along it (machine frame)
    if g.length_mm[0] < toolpath.ZERO_LENGTH_MM:
        with pytest.raises(OrthoglideError):
            toolpath.build(m, M)
        return
    tp = toolpath.build(m, M)
    assert tp.n_segments == 1 and tp.kind[0] == toolpath.ARC
    assert tp.sweep[0] == turned
    assert tp.path_length_mm == pytest.approx(g.length_mm[0], rel=1e-12)
    s = t * tp.path_length_mm
    P = M.to_program(tp.evaluate(s, np.zeros(len(s), int))[0])
    assert P == pytest.approx(verts, abs=tol_end)


# ------------------------------------------------------------------ --origin auto on arcs
def _run(*args):
    r = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    return r.exit_code, r.output


def _placed_origin(out: str) -> np.ndarray:
    text = out.split("program zero placed at machine (")[1].split(")")[0]
    return np.array([float(v) for v in text.split(",")])


def test_origin_auto_centres_a_nearly_straight_large_radius_arc(tmp_path):
    # a 100 mm, 68 m radius arc: the full circle's extent put program zero 68 m away from the cube
    p = tmp_path / "flat-arc.nc"
    p.write_text("G21 G90 G17\nG0 X-50 Y0 Z5\nG1 Z-1 F300\nG2 X50 Y0 R68000 F600\nG0 Z5\nM2\n")
    code, out = _run(p, "--no-sim", "--check", "--origin", "auto")
    assert code == 0, out
    # centred: the path's box is x -50..50, y 0..0.018, z -1..5
    bulge = 68000 - math.sqrt(68000 ** 2 - 50 ** 2)
    want = M.cube_centre - np.array([0.0, 0.5 * bulge, 2.0])
    assert _placed_origin(out) == pytest.approx(want, abs=1e-3)


def test_origin_auto_centres_a_half_circle(tmp_path):
    p = tmp_path / "half.nc"
    p.write_text("G21 G90 G17\nG0 X30 Y0 Z0\nG1 Z-1 F300\nG3 X-30 Y0 I-30 J0 F600\nG0 Z0\nM2\n")
    code, out = _run(p, "--no-sim", "--check", "--origin", "auto")
    assert code == 0, out
    # the half above y = 0: x -30..30, y 0..30, z -1..0 (the full circle's y -30..30 would centre y 0)
    assert _placed_origin(out) == pytest.approx(M.cube_centre - np.array([0.0, 15.0, -0.5]), abs=1e-3)
