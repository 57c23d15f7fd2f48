"""TOPP-RA retiming: limits hold on the exported stream, optimality, windows, timing of lines."""
import math
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.timing import jerk, plan
from orthoglide_cam.output import setpoints
from orthoglide_cam.path import toolpath
from orthoglide_cam.errors import OrthoglideError, UnreachableError
from orthoglide_cam.machine import Machine
from conftest import arc_corners
from motions import arc, moves as _moves

moves = partial(_moves, line_step=1)

M = Machine.default()
ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT.parent / "shared" / "corpus" / "programs"
RATE = 1000.0
Q2 = M.to_program(M.cube_min)[0]          # the cube's worst corner, program frame
Q1 = M.to_program(M.cube_max)[0]


def renumber(m):
    m = np.concatenate(m) if isinstance(m, (list, tuple)) else m
    m["line"] = np.arange(1, len(m) + 1)
    return m


# ------------------------------------------------------------------ adversarial programs
def q2_tight_blends():
    """Sharp zigzag corners (up to 170 deg turns) a few mm from Q2, feeds and rapids mixed."""
    rng = np.random.default_rng(4)
    pts = Q2 + 2.0 + rng.uniform(0, 6, (40, 3))
    a = moves(pts, feed=150.0, blend_tol_mm=0.005)
    a["kind"][::3] = canon.RAPID
    a["feed_mm_s"][::3] = np.nan
    return renumber(a)


def tiny_arcs():
    """Circles and part-arcs of radius 0.03-0.09 mm joined tangentially, at a high feed."""
    parts = []
    p = np.array([-20.0, -20.0, -20.0])
    for k, r in enumerate([0.03, 0.05, 0.07, 0.09]):
        c = p + [0, r, 0]
        parts.append(arc(p, p, c, feed=80.0))                           # full circle
        q = c + [r, 0, 0]
        parts.append(arc(p, q, c, feed=80.0))                           # quarter, tangent exit +y
        parts.append(moves([q, q + [0, 0.2, 0]], feed=80.0))
        p = q + [0, 0.2, 0]
        parts.append(moves([p, p + [0.3, 0, 0]], feed=80.0))           # a corner, then on
        p = p + [0.3, 0, 0]
    return renumber(parts)


def zigzag():
    """Back-and-forth raster with 0.1 mm steps and full reversals, near the cube's far side."""
    pts = []
    for i in range(12):
        y = 60 + 0.1 * i
        pts += [[-60, y, 60], [60, y, 60]] if i % 2 == 0 else [[60, y, 60], [-60, y, 60]]
    a = moves(pts, feed=400.0)
    # reversals in place too: out and straight back
    b = moves([[60, 61.1, 60], [40, 61.1, 60], [60, 61.1, 60], [40, 61.1, 60]], feed=400.0)
    return renumber([a, b])


def micro_zigzag():
    """A zigzag of 0.01 mm moves (alternating 90 degree turns, a staircase at 45 degrees) near the
    cube's corner Q1, at a feed its blends cannot reach, then back by a rapid."""
    n = 600
    steps = np.where(np.arange(n) % 2 == 0, 0, 1)
    d = np.zeros((n, 3))
    d[steps == 0, 0] = 0.01
    d[steps == 1, 1] = 0.01
    start = Q1 - 8.0
    pts = start + np.vstack([np.zeros(3), np.cumsum(d, axis=0)])
    a = moves(pts, feed=200.0)
    b = moves([pts[-1], start], kind=canon.RAPID)
    return renumber([a, b])


def psi_skim():
    """Fast feeds skimming the cube's corner Q2, where psi reaches its lower bound: down an edge
    0.5 mm inside the cube, round the corner, out along the next edge, and back diagonally."""
    a = Q2 + np.array([[0.5, 0.5, 30.0], [0.5, 0.5, 0.5], [30.0, 0.5, 0.5], [15.0, 15.0, 0.5]])
    return renumber(moves(a, feed=300.0))


def retract_star():
    """A CAM habit: every pass starts at one clearance point, rapid in and feed out, 24 times from
    as many directions: blended corners at a point the path passes 24 times (tort.ngc's
    X0 Y0 Z20, where a nearest-neighbour distance found only the other passes' chords)."""
    rng = np.random.default_rng(7)
    c = Q2 + 40.0
    d = rng.normal(size=(24, 2, 3))
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    parts = []
    for k in range(24):
        far, cut = c + 12.0 * d[k, 0], c + 6.0 * d[k, 1]
        parts.append(moves([far, c], kind=canon.RAPID))
        parts.append(moves([c, cut], feed=120.0))
    return renumber(parts)


def diagonal_rapid():
    return moves([Q2 + 1.0, Q1 - 1.0], kind=canon.RAPID)


ADVERSARIAL = {"q2_tight_blends": q2_tight_blends, "tiny_arcs": tiny_arcs, "zigzag": zigzag,
               "micro_zigzag": micro_zigzag,
               "arc_corners": arc_corners, "psi_skim": psi_skim, "retract_star": retract_star}


# ------------------------------------------------------------------ helpers
def export(p, tmp_path, name="sp.npz"):
    path = tmp_path / name
    setpoints.write(p, path, fmt="npz", rate_hz=RATE)
    return setpoints.read(path)


def distance_to_programmed(points, motions, machine):
    """Distance (mm) from machine-frame points to the programmed (unblended) path: lines exactly,
    arcs by dense sampling of the exact tool path (0.2 um chords)."""
    from scipy.spatial import cKDTree
    tp0 = toolpath.build(motions, replace(machine, blend_tolerance_mm=1e-300))  # corners kept sharp
    dense = tp0.sample_points(step_mm=0.01, arc_step_rad=0.002)
    tree = cKDTree(dense)
    best = tree.query(points)[0]
    # every chord closer than the nearest sample has an end within that distance plus half the
    # longest chord: refine against the chords either side of each such sample (exact for lines)
    half = 0.5 * np.sqrt((np.diff(dense, axis=0) ** 2).sum(1).max())
    near = tree.query_ball_point(points, best + half + 1e-12)
    row = np.repeat(np.arange(len(points)), [len(c) for c in near])
    hit = np.concatenate([np.asarray(c, np.int64) for c in near]) if len(near) else np.zeros(0, np.int64)
    for o in (-1, 0):
        i0 = np.clip(hit + o, 0, len(dense) - 2)
        a, ab = dense[i0], dense[i0 + 1] - dense[i0]
        L2 = np.maximum((ab * ab).sum(1), 1e-300)
        t = np.clip(((points[row] - a) * ab).sum(1) / L2, 0, 1)
        np.minimum.at(best, row, np.linalg.norm(points[row] - (a + t[:, None] * ab), axis=1))
    return best


def check_stream(p, motions, tmp_path, tol_mm, fmt="npz", jerk_limited=True):
    """The exported stream (re-read from the file) as a drive sees it: first, second and third
    differences at the servo rate within 1.005 v, 1.01 a and 1.01 jerk limit per joint, FK within
    the tolerance + 1 um of the programmed path, tool speed within 1.005 F."""
    path = tmp_path / f"sp.{fmt}"
    setpoints.write(p, path, fmt=fmt, rate_hz=RATE)
    t, rho, line = setpoints.read(path)
    if t is None:
        t = np.arange(len(rho)) / RATE
    r = setpoints.finite_difference_ratios(rho, RATE, M)
    assert r["peak_joint_velocity_ratio"] <= 1.005, r
    assert r["peak_joint_acceleration_ratio"] <= 1.01, r
    if jerk_limited:
        assert r["peak_joint_jerk_ratio"] <= 1.01, r
    P = M.fk(rho)
    dev = distance_to_programmed(P, motions, M)
    assert dev.max() <= tol_mm + 1e-3, dev.max()
    # tip speed from the positions, against the programmed feed of what is executed: the segment
    # at the centre of the filter's window, at either end of each sample interval
    speed = np.linalg.norm(np.diff(P, axis=0), axis=1) * RATE
    tp = p.toolpath
    if jerk_limited:
        feed = np.maximum(tp.feed_mm_s[p.segment_at(t[:-1])], tp.feed_mm_s[p.segment_at(t[1:])])
    else:
        def feed_at(tt):
            i = np.clip(np.searchsorted(p.knot_t, tt, "right") - 1, 0, len(p.interval_segment) - 1)
            return tp.feed_mm_s[p.interval_segment[i]]
        # the programmed feed of everything executed between two samples (the highest of them)
        feed = np.maximum.reduce([feed_at(t[:-1]), feed_at(t[1:]), feed_at(0.5 * (t[1:] + t[:-1]))])
    fm = np.isfinite(feed)
    if fm.any():
        assert np.max(speed[fm] / feed[fm]) <= 1.005
    return r


# ------------------------------------------------------------------ limits on the exported stream
@pytest.mark.parametrize("name", sorted(ADVERSARIAL))
def test_adversarial_paths_respect_limits(name, tmp_path):
    m = ADVERSARIAL[name]()
    raw = plan.plan(m, M)
    assert raw.peak_joint_velocity_ratio <= 1 + 1e-6 and raw.peak_joint_acceleration_ratio <= 1 + 1e-6
    assert raw.peak_feed_ratio <= 1 + 1e-6
    p = jerk.plan(m, M, rate_hz=RATE)
    assert p.ok, (p.rounds, p.attempts, p.deviation_ratio)
    tol = np.nanmax(np.where(np.isfinite(m["blend_tol_mm"]), m["blend_tol_mm"], M.blend_tolerance_mm))
    for fmt in setpoints.FORMATS:
        check_stream(p, m, tmp_path, tol, fmt)


def test_programmed_path_distance_is_exact_where_the_path_returns_to_a_point():
    """Points on the programmed lines next to a point the path passes 24 times measure no distance,
    and points off them their distance to the nearest line (the product's measure of the stream)."""
    m = retract_star()
    pp = jerk.ProgrammedPath(m, M)
    P0, P1 = M.to_machine(m["start"]), M.to_machine(m["end"])
    u = np.linspace(0.0, 0.01, 7)[:, None, None] / np.linalg.norm(P1 - P0, axis=1)[None, :, None]
    on = (P1 + u * (P0 - P1)).reshape(-1, 3)[:len(m) * 7]             # the last 0.01 mm of each move
    assert pp.distance(on).max() < 1e-9
    off = P1[::2] + np.array([0.0, 0.0, 0.004])                      # 4 um above the clearance point
    assert np.allclose(pp.distance(off), distance_to_programmed(off, m, M), atol=1e-9)
    assert pp.distance(off).max() <= 0.004 + 1e-12


def test_limits_bind_somewhere():
    """The planner is time-optimal, so the limits must be reached, not only respected."""
    p = plan.plan(q2_tight_blends(), M)
    assert p.peak_joint_acceleration_ratio > 0.999
    p = plan.plan(diagonal_rapid(), M)
    assert p.peak_joint_velocity_ratio > 0.999


def _corpus_subset(name, n):
    from canon_reader import read_canon
    f = CORPUS / f"{name}.canon"
    if not f.exists():
        pytest.skip(f"corpus program {f} not available")
    prog = read_canon(f)
    return prog, prog.motions[:n]


@pytest.mark.parametrize("name", ["bear.nc", "flower_mold.nc"])
def test_corpus_program_subset_respects_limits(name, tmp_path):
    prog, mot = _corpus_subset(name, 1500)
    p = plan.plan(mot, M, program=prog)
    check_stream(p, mot, tmp_path, M.blend_tolerance_mm, jerk_limited=False)


@pytest.mark.parametrize("name, n", [("bear.nc", 300), ("flower_mold.nc", 60)])
def test_corpus_program_subset_jerk_limited(name, n, tmp_path):
    prog, mot = _corpus_subset(name, n)
    p = jerk.plan(mot, M, program=prog, rate_hz=RATE)
    assert p.ok
    for fmt in setpoints.FORMATS:
        check_stream(p, mot, tmp_path, M.blend_tolerance_mm, fmt)


@pytest.mark.nightly
@pytest.mark.parametrize("name", ["bear.nc", "3dtest.ngc", "tort.ngc"])
def test_corpus_program_full_jerk_limited(name, tmp_path):
    prog, mot = _corpus_subset(name, None)
    try:
        p = jerk.plan(mot, M, program=prog, rate_hz=RATE)
    except UnreachableError:
        pytest.skip(f"{name} does not fit the prototype's cube")
    assert p.ok
    check_stream(p, mot, tmp_path, M.blend_tolerance_mm)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bear.nc", "flower_mold.nc", "3dtest.ngc", "cds.ngc"])
def test_corpus_program_full_respects_limits(name, tmp_path):
    prog, mot = _corpus_subset(name, None)
    try:
        p = plan.plan(mot, M, program=prog)
    except UnreachableError:
        pytest.skip(f"{name} does not fit the prototype's cube")
    if name == "bear.nc":        # 155k samples: the full check, FK deviation and feed included
        check_stream(p, mot, tmp_path, M.blend_tolerance_mm, jerk_limited=False)
        return
    r = setpoints.finite_difference_ratios(export(p, tmp_path)[1], RATE, M)
    assert r["peak_joint_velocity_ratio"] <= 1.005 and r["peak_joint_acceleration_ratio"] <= 1.01


# ------------------------------------------------------------------ optimality
def forward_backward_reference(a_prog, b_prog, machine, n=40001):
    """Time-optimal straight move by explicit forward/backward integration of the phase plane on
    a fine grid (independent of toppra): x = sdot^2, x' = 2 u, u bounded by the joint limits."""
    A, B = machine.to_machine(np.array([a_prog, b_prog]))
    L = np.linalg.norm(B - A)
    s = np.linspace(0, L, n)
    d = (B - A) / L
    _, r1, r2 = machine.joint_path(A + s[:, None] * d, np.tile(d, (n, 1)), np.zeros((n, 3)))
    v, acc = machine.joint_velocity_mm_s, machine.joint_acceleration_mm_s2
    xmax = np.min((v / np.abs(r1)) ** 2, axis=1)

    def u_bounds(i, x):
        lo = (-acc - r2[i] * x) / r1[i]
        hi = (acc - r2[i] * x) / r1[i]
        return np.max(np.minimum(lo, hi)), np.min(np.maximum(lo, hi))

    h = s[1] - s[0]
    x = np.empty(n)
    x[0] = 0.0
    for i in range(n - 1):                     # forward: accelerate as hard as allowed
        x[i + 1] = min(xmax[i + 1], x[i] + 2 * h * u_bounds(i, x[i])[1])
    x[-1] = 0.0
    for i in range(n - 1, 0, -1):              # backward: brake as hard as allowed
        x[i - 1] = min(x[i - 1], x[i] - 2 * h * u_bounds(i, x[i])[0])
    sd = np.sqrt(np.maximum(x, 0))
    return float(np.sum(2 * h / (sd[1:] + sd[:-1])))


def test_straight_rapid_matches_forward_backward_reference():
    m = diagonal_rapid()
    p = plan.plan(m, M)
    ref = forward_backward_reference(m["start"][0], m["end"][0], M)
    assert abs(p.cycle_time_s / ref - 1) < 0.01, (p.cycle_time_s, ref)
    # a short rapid in the corner (acceleration-limited throughout)
    m2 = moves([Q2 + 2, Q2 + [12, 2, 5]], kind=canon.RAPID)
    p2 = plan.plan(m2, M)
    ref2 = forward_backward_reference(m2["start"][0], m2["end"][0], M)
    assert abs(p2.cycle_time_s / ref2 - 1) < 0.01, (p2.cycle_time_s, ref2)


@pytest.mark.parametrize("name", sorted(ADVERSARIAL))
def test_cycle_time_within_one_percent_of_4x_denser_grid(name):
    m = ADVERSARIAL[name]()
    t1 = plan.plan(m, M).cycle_time_s
    t4 = plan.plan(m, M, density=4).cycle_time_s
    assert abs(t1 / t4 - 1) < 0.01, (t1, t4)


def test_windows_match_one_solve_and_carry_speed():
    m = zigzag()
    whole = plan.plan(m, M, window_points=10 ** 9)
    split = plan.plan(m, M, window_points=60)
    assert len(whole.windows) < len(split.windows)
    inner = [w for w in split.windows if not w.ends_in_stop]
    assert inner and all(w.speed_end_mm_s > 0 for w in inner)
    assert all(w.overlap_gridpoints > 0 for w in inner)
    assert abs(split.cycle_time_s / whole.cycle_time_s - 1) < 1e-3
    t = np.linspace(0, whole.cycle_time_s, 2000)
    assert np.allclose(split.state(t).rho, whole.state(t).rho, atol=0.05)


def test_the_peaks_folded_from_the_windows_data_are_the_ones_evaluated_again(monkeypatch):
    """The peak ratios folded in window by window from the solves' own data (``_PeakFold``:
    chained windows, one-window stretches batched, a stretch of the batch solved again the
    robust way, a Cartesian acceleration limit) equal to the bit those of the path evaluated
    again over the final speeds (``_peaks``, as before the fold), and so do the profiles."""
    c = M.to_program(M.cube_centre)[0]
    long_run = [c + [(-30.0 if i % 2 else 30.0), 0.3 * i - 30.0, 0.0] for i in range(40)]
    squares = [c + [5.0 * ((k + 1) // 2) - 40.0, 5.0 * (k // 2) - 40.0, -0.1 * k] for k in range(30)]
    m = np.concatenate([moves(long_run, kind=canon.RAPID, blend_tol_mm=0.05), moves(squares, feed=40.0, path_mode=canon.EXACT_STOP)])
    fails = {"n": 0}
    batch = plan._solve_stretches

    def one_fails(ctx, firsts, lasts):
        sd, ok, d = batch(ctx, firsts, lasts)
        if len(ok) > 2 and not fails["n"]:
            fails["n"] = 1
            ok = ok.copy()
            ok[1] = False                  # solved again window by window
        return sd, ok, d
    for machine in (M, replace(M, cartesian_acceleration_mm_s2=3000.0)):
        for kw in ({}, {"window_points": 40}):
            fails["n"] = 0
            monkeypatch.setattr(plan, "_solve_stretches", one_fails)
            folded = plan.plan(m, machine, solver="compiled", **kw)
            assert fails["n"] == 1 and len(folded.windows) > 8
            monkeypatch.setattr(plan, "_PeakFold", lambda ctx, sd: None)
            again = plan.plan(m, machine, solver="compiled", **kw)
            monkeypatch.undo()
            for k in ("peak_joint_velocity_ratio", "peak_joint_acceleration_ratio", "peak_feed_ratio",
                      "peak_tip_acceleration_ratio"):
                assert getattr(folded, k) == getattr(again, k), k
            binding = max(folded.peak_joint_acceleration_ratio, folded.peak_tip_acceleration_ratio or 0.0)
            assert 0.9 < binding < 1.01
            assert np.array_equal(folded.knot_sd, again.knot_sd)


def test_an_overlap_longer_than_the_window_widens_what_the_window_keeps(monkeypatch):
    """Blended rapids (fast: a braking distance of hundreds of gridpoints) planned in windows of
    40: a window keeps as much as it overlaps, so each gridpoint is solved about twice, not over
    ten times; the profile is the one-solve profile."""
    c = M.to_program(M.cube_centre)[0]
    pts = [c + [(-30.0 if i % 2 else 30.0), 0.3 * i - 30.0, 0.0] for i in range(200)]
    m = moves(pts, kind=canon.RAPID, blend_tol_mm=0.05)
    solved = {"points": 0}
    solve = plan._solve_range

    def counting(ctx, lo, hi, sd_start, scale=1.0, d=None):
        solved["points"] += hi - lo + 1
        return solve(ctx, lo, hi, sd_start, scale, d)
    whole = plan.plan(m, M, window_points=10 ** 9)
    monkeypatch.setattr(plan, "_solve_range", counting)
    split = plan.plan(m, M, window_points=40)
    inner = [w for w in split.windows if not w.ends_in_stop]
    assert len(inner) >= 3 and all(w.overlap_gridpoints > 40 for w in inner)
    assert any(w.gridpoints - w.overlap_gridpoints > 80 for w in inner)    # kept: more than 40
    assert solved["points"] <= 3 * split.gridpoints, (solved, split.gridpoints)
    assert abs(split.cycle_time_s / whole.cycle_time_s - 1) < 1e-6
    t = np.linspace(0, whole.cycle_time_s, 2000)
    assert np.allclose(split.state(t).rho, whole.state(t).rho, atol=1e-3)


# ------------------------------------------------------------------ feeds, dwells, line times
def test_feed_cruise_and_accel_overhead():
    F = 40.0
    p = plan.plan(moves([[0, 0, 0], [100, 0, 0]], feed=F), M)
    assert abs(p.peak_feed_ratio - 1) < 1e-6
    st = p.state(np.array([p.cycle_time_s / 2]))
    assert abs(st.speed_mm_s[0] - F) < 1e-6
    # 100 mm at 40 mm/s plus a little for speeding up and slowing down (joint accel ~ 1e4)
    assert 2.5 < p.cycle_time_s < 2.5 + 2 * F / 2500


def test_inverse_time_move_takes_its_duration():
    m = moves([[0, 0, 0], [30, 0, 0]])
    m["feed_mm_s"], m["duration_s"] = np.nan, 1.5
    p = plan.plan(m, M)
    assert 1.5 <= p.cycle_time_s < 1.5 + 0.05


def test_dwell_time_and_line_start_times(tmp_path):
    a = moves([[0, 0, 0], [20, 0, 0], [20, 20, 0]])
    d = canon.empty(1)
    d["kind"], d["line"], d["duration_s"] = canon.DWELL, 99, 0.75
    m = np.concatenate([a[:1], d, a[1:]])
    m["line"] = [10, 20, 30]
    p = plan.plan(m, M)
    no_dwell = plan.plan(np.concatenate([a[:1], a[1:]]), M, window_points=10 ** 9)
    assert abs(p.cycle_time_s - no_dwell.cycle_time_s - 0.75) < 0.05   # plus a stop at the corner
    ts = p.line_start_times_s
    assert ts[10] == 0.0 and ts[10] < ts[20] < ts[30]
    assert abs(ts[30] - ts[20] - 0.75) < 1e-9
    # samples during the dwell say the dwell's line, and the machine does not move
    t = np.linspace(ts[20] + 0.01, ts[30] - 0.01, 50)
    st = p.state(t)
    assert np.all(st.line == 20) and np.ptp(st.rho, axis=0).max() < 1e-12


def test_stop_at_exact_path_corner():
    m = moves([[0, 0, 0], [20, 0, 0], [20, 20, 0]], feed=100.0, path_mode=canon.EXACT_PATH)
    p = plan.plan(m, M)
    t_corner = p.line_start_times_s[2]
    st = p.state(np.array([t_corner]))
    assert st.speed_mm_s[0] < 1e-9


def test_cartesian_acceleration_limit():
    m2 = replace(M, cartesian_acceleration_mm_s2=1000.0)
    m = moves([[0, 0, 0], [50, 0, 0], [50, 30, 10]], kind=canon.RAPID)
    p = plan.plan(m, m2)
    assert p.peak_tip_acceleration_ratio <= 1 + 1e-6
    slow = p.cycle_time_s
    assert slow > plan.plan(m, M).cycle_time_s * 1.5
    t = np.arange(0, p.cycle_time_s, 1e-3)
    P = p.state(t).position
    a = np.diff(P, 2, axis=0) * 1e6
    assert np.abs(a).max() <= 1000.0 * 1.01


def test_state_derivatives_match_positions():
    p = plan.plan(tiny_arcs(), M)
    t = np.linspace(0.01, p.cycle_time_s - 0.01, 500)
    h = 1e-6
    st, sp, sm = p.state(t), p.state(t + h), p.state(t - h)
    assert np.allclose(st.rho_dot, (sp.rho - sm.rho) / (2 * h), atol=1e-3 * M.joint_velocity_mm_s[0])
    assert np.allclose(M.fk(st.rho), st.position, atol=1e-9)


def test_unreachable_path_names_its_line():
    m = moves([[0, 0, 0], [0, 0, 0], [400, 0, 0]])
    m["line"] = [5, 7]
    with pytest.raises(UnreachableError) as e:
        plan.plan(m, M)
    assert e.value.line == 7


def test_progress_is_reported():
    seen = []
    plan.plan(zigzag(), M, progress=lambda done, total: seen.append((done, total)),
              window_points=100)
    assert len(seen) > 2 and seen[-1][0] == seen[-1][1]


def test_jerk_limited_planning_reports_a_bar_per_round(monkeypatch):
    """Each round (TOPP-RA, then the stream check) fills its own bar to the end, in order, so a
    long jerk stage never sits on a finished bar while later rounds run. (On one core: on more,
    a short stream's candidates and routes are planned in worker processes, a bar for each
    batch: ``test_jerk_planner``.)"""
    monkeypatch.setattr(jerk, "cores", lambda: 1)
    seen = {}
    p = jerk.plan(q2_tight_blends(), M, rate_hz=RATE,
                  progress=lambda stage, done, total: seen.setdefault(stage, []).append((done, total)))
    assert p.attempts == 1
    # the candidate corner shares first, then the final rounds (none when the chosen candidate's
    # own plan held), then the second route's (the filter as first shipped): in that order
    shares = [s for s in seen if s.startswith("jerk share ")]
    assert shares and all(s.split()[2].split(".")[0] in {str(k + 1) for k in range(len(jerk.CORNER_CANDIDATES))}
                          for s in shares)
    assert any(s.startswith("jerk first filter ") for s in seen)
    # the other routes after the planner's own (each its candidate shares first): blends at the
    # whole tolerance, the blended path, the filter as first shipped, stops at every corner
    i_whole = min(i for i, s in enumerate(seen) if s.startswith("jerk whole blends "))
    i_blended = min(i for i, s in enumerate(seen) if s.startswith("jerk blended "))
    i_first = min(i for i, s in enumerate(seen) if s.startswith("jerk first filter "))
    i_stops = min(i for i, s in enumerate(seen) if s.startswith("jerk stops "))
    assert 0 < i_whole < i_blended < i_first < i_stops
    stages = list(seen)
    assert all(s.startswith(("jerk share ", "jerk whole blends ", "jerk blended ", "jerk first filter ",
                             "jerk stops ")) or s.split()[1].isdigit() for s in stages)
    for stage, calls in seen.items():
        done = [d for d, _ in calls]
        # every bar fills to its end, a round left before its check too (it cannot beat the
        # stream in hand)
        assert done == sorted(done) and calls[-1] == (100, 100), (stage, calls)
    # the first route's rounds are all checked: the check fills the second half
    assert all(any(50 <= d < 100 for d, _ in seen[s]) for s in shares)
    # TOPP-RA's solve reports its windows in the first half (the second route's path is one)
    assert all(any(0 < d < 50 for d, _ in seen[s]) for s in shares)


def test_feed_limited_moves_run_at_the_feed_from_a_stop():
    """Slow feeds (where acceleration hardly matters) must take length / F, arcs included, also
    when every move starts and ends in a stop (G61) -- no coarse-grid crawl after a stop."""
    F = 6.77
    a = arc([0, 0, 0], [10, 10, 0], [0, 10, 0], feed=F)          # quarter circle r = 10
    b = moves([[10, 10, 0], [10, 40, 0]], feed=F)
    c = arc([10, 40, 0], [-30, 40, 0], [-10, 40, 0], feed=F)      # half circle r = 20
    m = renumber([a, b, c])
    m["path_mode"] = canon.EXACT_PATH
    p = plan.plan(m, M)
    ideal = (0.5 * math.pi * 10 + 30 + math.pi * 20) / F
    assert ideal <= p.cycle_time_s < ideal * 1.002, (p.cycle_time_s, ideal)


def test_parallel_windows_give_the_same_plan():
    m = zigzag()
    one = plan.plan(m, M, window_points=80, workers=1)
    two = plan.plan(m, M, window_points=80, workers=2)
    assert len(two.windows) > 5
    assert abs(two.cycle_time_s / one.cycle_time_s - 1) < 1e-6
    assert two.peak_joint_acceleration_ratio <= 1 + 1e-6


def test_tip_position_in_the_program_frame():
    from orthoglide_cam.machine import Tool
    m2 = replace(M, tools={3: Tool(3, gauge_length_mm=25.0)})
    a = moves([[0, 0, 0], [10, 0, 0], [10, 10, 5]], tool=3)
    p = plan.plan(a, m2)
    tip = p.tip_position(np.array([0.0, p.cycle_time_s]))
    assert np.allclose(tip, [[0, 0, 0], [10, 10, 5]], atol=1e-9)
    # the controlled point sits a gauge length up the tool axis
    assert np.allclose(p.state(np.array([0.0])).position, m2.to_machine(np.zeros((1, 3)), 25.0), atol=1e-9)


def test_very_slow_feed_from_a_stop():
    """F5 mm/min (rs274's slant_test): the speed-up takes far under a micrometre; no stall."""
    F = 5.0 / 60.0
    m = moves([[0, 0, 0], [5, 5, -5], [10, 10, 0]], feed=F)
    p = plan.plan(m, M)
    ideal = p.path_length_mm / F                  # the corner blend shortens the path a little
    assert ideal <= p.cycle_time_s < ideal * 1.001


@pytest.mark.parametrize("name", sorted(ADVERSARIAL))
def test_limits_hold_between_gridpoints(name):
    """The analytic plan sampled at 50 kHz (many samples in every grid interval) stays within
    the joint limits: the arc margins and the graded grid leave nothing between gridpoints."""
    p = plan.plan(ADVERSARIAL[name](), M)
    t = np.arange(0.0, p.cycle_time_s, 2e-5)
    st = p.state(t)
    assert np.max(np.abs(st.rho_dot) / M.joint_velocity_mm_s) <= 1 + 1e-6
    assert np.max(np.abs(st.rho_ddot) / M.joint_acceleration_mm_s2) <= 1 + 1e-6


def cam_raster(path, rows=1, first_row=0, n_rows=None, points=2000):
    """Rows of bench_large's CAM raster (``write_program``): G1 moves 0.04 mm apart over a wavy
    surface under G64 P0.01, printed to 4 decimals (so neighbouring moves differ in length by
    ~1e-4 mm), rows ``first_row``.. of an ``n_rows`` raster, ``points`` per row."""
    n_rows = rows if n_rows is None else n_rows
    with open(path, "w") as f:
        f.write("G21 G90 G17 G64 P0.01\nT1 M6\nS12000 M3\nG0 Z10\n")
        for j in range(first_row, first_row + rows):
            y = -40.0 + 80.0 * j / max(n_rows - 1, 1)
            for i in range(points):
                k = i if j % 2 == 0 else 1999 - i
                x = -40.0 + 80.0 * k / 1999
                z = -1.0 - 0.5 * math.sin(x / 7.0) * math.cos(y / 9.0)
                if j == first_row and i == 0:
                    f.write(f"G0 X{x:.4f} Y{y:.4f}\nG1 Z-1 F300\nF2400\n")
                f.write(f"X{x:.4f} Y{y:.4f} Z{z:.4f}\n")
        f.write("M2\n")


def cam_raster_row(path, points=1993):
    cam_raster(path, points=points)


def test_cam_raster_of_short_blended_moves_plans(tmp_path):
    """Regression: blends taking half of each 0.04 mm move left slivers of 1e-7..1e-4 mm between
    them, and toppra failed on them ("no feasible timing") wherever the windows fell."""
    from orthoglide_cam import gcode
    nc = tmp_path / "raster.nc"
    cam_raster_row(nc)
    prog = gcode.interpret(nc)
    tp = toolpath.build(prog.motions, M, program=prog)
    assert tp.length.min() >= toolpath.REMAINDER_MIN_MM * (1 - 1e-9)
    times = []
    for wp in (200, 1000, plan.WINDOW_POINTS):
        p = plan.plan(prog.motions, M, program=prog, toolpath=tp, window_points=wp)
        assert p.peak_joint_velocity_ratio <= 1 + 1e-6 and p.peak_joint_acceleration_ratio <= 1 + 1e-6
        assert p.peak_feed_ratio <= 1 + 1e-6
        times.append(p.cycle_time_s)
    assert max(times) - min(times) <= 1e-3 * min(times)
    assert p.line_start_times_s[8] < p.line_start_times_s[2000] <= p.cycle_time_s


def test_cam_raster_where_seidel_fails_numerically_plans(tmp_path, monkeypatch):
    """Rows 122-124 of the 300,000-line raster: toppra's seidel LP returns no solution for a
    feasible stage there (whatever the window length); the rescaled instance solves it."""
    from orthoglide_cam import gcode
    nc = tmp_path / "rows.nc"
    cam_raster(nc, rows=3, first_row=122, n_rows=149)
    prog = gcode.interpret(nc)
    tp = toolpath.build(prog.motions, M, program=prog)
    p = plan.plan(prog.motions, M, program=prog, toolpath=tp)
    assert p.peak_joint_velocity_ratio <= 1 + 1e-6 and p.peak_joint_acceleration_ratio <= 1 + 1e-6
    assert p.peak_feed_ratio <= 1 + 1e-6
    # the same instances unscaled fail: the fallback is what plans this program
    monkeypatch.setattr(plan, "SOLVE_SCALES", (1.0,))
    with pytest.raises(OrthoglideError):
        plan.plan(prog.motions, M, program=prog, toolpath=tp)


def test_the_grid_refined_through_the_kernels_is_the_numpy_grid():
    """``gridpoints(compiled=True)``: the joints' derivatives at the joins (the refinement near
    slow joins) by the path's and the joints' kernels, the same gridpoints to the bit on a
    sample with arcs, helices and blends and on the zigzag's slow joins."""
    from orthoglide_cam import gcode
    prog = gcode.interpret(SAMPLES / "pocket-helical.nc")
    for tp in (toolpath.build(prog.motions, M, program=prog), toolpath.build(zigzag(), M)):
        a = plan.gridpoints(tp, machine=M, compiled=True)
        b = plan.gridpoints(tp, machine=M)
        assert len(a[0]) > tp.n_segments and all(np.array_equal(x, y) for x, y in zip(a, b))


def test_rescaled_solve_is_the_same_profile():
    tp = toolpath.build(zigzag(), M)
    p = plan.plan(zigzag(), M, toolpath=tp)
    assert p.cycle_time_s > 0
    s, seg_l, seg_r, stop_pt = plan.gridpoints(tp, machine=M)
    ctx = dict(tp=tp, machine=M, s=s, seg_l=seg_l, seg_r=seg_r, stop_pt=stop_pt,
               acc=np.asarray(M.joint_acceleration_mm_s2, float), tip_acc=None,
               cap_at=np.zeros(0, np.intp), cap_x=np.zeros(0), where=None)
    hi = int(np.flatnonzero(stop_pt)[0])
    ref = plan._solve_range(ctx, 0, hi, 0.0)
    for k in (10.0, 0.1):
        assert np.allclose(plan._solve_range(ctx, 0, hi, 0.0, k), ref, rtol=1e-6, atol=1e-9)


def test_a_speed_cap_holds_over_its_range_and_only_there():
    """A cap's range ends are gridpoints: the raw speed is at the cap from one end to the other and
    back at F 2 mm beyond them, on a line whose grid (5 mm) would otherwise cap it from 15 to 25
    mm (the bracketing gridpoints): wave.gcode's feed joins cost 13 % of its time so."""
    line = _moves([[-20, 0, 0], [20, 0, 0]], feed=50.0)
    p = plan.plan(line, M, speed_caps=(np.array([18.0]), np.array([22.0]), np.array([20.0])))
    s = np.array([10.0, 15.9, 18.0, 20.0, 22.0, 24.1, 30.0])
    v = p.state(plan.time_at_s(p, s)).speed_mm_s
    np.testing.assert_allclose(v, [50, 50, 20, 20, 20, 50, 50], rtol=1e-9)
    inside = np.linspace(18.0, 22.0, 41)
    assert np.all(p.state(plan.time_at_s(p, inside)).speed_mm_s <= 20.0 * (1 + 1e-9))


# ------------------------------------------------------------------ jerk-limited optimality
def discrete_time_optimum(a_prog, b_prog, machine, rate, iterations=4):
    """Fewest servo periods for a rest-to-rest straight move whose joint positions (held before
    and after) keep first, second and third differences within v, a and the jerk limit: an LP in
    the arc length of each sample (the joints linearised about the previous solution, scipy's
    HiGHS), bisected on the number of samples. Slow, independent of our planner."""
    from scipy.optimize import linprog
    A, B = machine.to_machine(np.array([a_prog, b_prog]))
    L = float(np.linalg.norm(B - A))
    d = (B - A) / L
    h = 1.0 / rate
    lims = [np.asarray(x, float) * h ** n for n, x in enumerate(
        (machine.joint_velocity_mm_s, machine.joint_acceleration_mm_s2, machine.jerk_limit_mm_s3), 1)]

    def feasible(N):
        sbar = np.linspace(0, L, N)
        for _ in range(iterations):
            rho, r1, _ = machine.joint_path(A + sbar[:, None] * d, np.tile(d, (N, 1)), np.zeros((N, 3)))
            rows, ub = [], []
            # rho_k = c_k + g_k x_k on the N free samples; 3 held samples at each end
            c = rho - r1 * sbar[:, None]
            for i in range(3):
                ext_c = np.concatenate([np.full(3, rho[0, i]), c[:, i], np.full(3, rho[-1, i])])
                ext_g = np.concatenate([np.zeros(3), r1[:, i], np.zeros(3)])
                M_ = len(ext_c)
                for n in (1, 2, 3):
                    D = np.diff(np.eye(M_), n, axis=0)             # n-th difference operator
                    G = D * ext_g[None, :]
                    G = G[:, 3:3 + N]
                    off = D @ ext_c
                    # x_0 = 0 and x_{N-1} = L are bounds below; |G x + off| <= lim
                    rows += [G, -G]
                    ub += [lims[n - 1][i] - off, lims[n - 1][i] + off]
            bounds = [(0.0, 0.0)] + [(0.0, L)] * (N - 2) + [(L, L)]
            res = linprog(np.zeros(N), A_ub=np.vstack(rows), b_ub=np.concatenate(ub), bounds=bounds,
                          method="highs")
            if res.status != 0:
                return False
            sbar = res.x
        rho = machine.ik(A + sbar[:, None] * d)
        ext = np.concatenate([np.repeat(rho[:1], 3, 0), rho, np.repeat(rho[-1:], 3, 0)])
        return all(np.max(np.abs(np.diff(ext, n, axis=0)) / lims[n - 1]) <= 1.002 for n in (1, 2, 3))

    lo, hi = 2, 8
    while not feasible(hi):
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    return (hi - 1) * h


@pytest.mark.parametrize("a, b", [([0.0, 0.0, 0.0], [6.0, 2.0, -3.0]), (Q2 + 2.0, Q2 + [14.0, 4.0, 6.0])])
def test_jerk_limited_rapid_against_the_discrete_time_optimum(a, b):
    """A rest-to-rest rapid on the Orthoglide against the discrete-time LP optimum: 1.028 x at
    the centre and 1.031 x near Q2 (#25's goal is 1.02: the straight stretch is shaped with one
    acceleration share and one cruise speed for the whole line, where the LP follows the
    limits along it sample by sample; the filter first shipped took 1.25 x and 1.20 x)."""
    m = moves([a, b], kind=canon.RAPID)
    p = jerk.plan(m, M, rate_hz=RATE)
    ours = (setpoints.sample_count(p.cycle_time_s, RATE) - 1) / RATE
    ref = discrete_time_optimum(a, b, M, RATE)
    print(f"jerk-limited rapid: ours {ours:.4f} s, discrete-time optimum {ref:.4f} s, "
          f"TOPP-RA without jerk {p.cycle_time_s_without_jerk_limit:.4f} s")
    assert ref <= ours + 1e-9
    assert ours <= 1.04 * ref


def test_jerk_limited_stream_keeps_exact_stops_and_every_segment(tmp_path):
    """The default (jerk-limited) stream at a dwell, M0, M1, a tool change and the program end:
    the stream holds the stop's exact point for at least two samples (zero first and second
    differences, the dwell its whole time), and every programmed line is executed (its number
    in the stream, its end within the tolerance)."""
    from orthoglide_cam.job import JobOptions, run_job
    prog = tmp_path / "stops.nc"
    prog.write_text("G21 G90 G64 P0.01\nT1 M6\nG0 X0 Y0 Z0\nG1 X20 F3000\nG4 P0.5\nG1 Y20\nM0\n"
                    "G1 X0\nM1\nG1 X-10 Y-5\nT2 M6\nG1 Y0\nG1 X5 Y5\nM2\n")
    res = run_job(prog, JobOptions(machine=M, simulate=False, fmt="npz", out_dir=tmp_path))
    assert res.ok and isinstance(res.plan, jerk.JerkLimitedPlan)
    t, rho, line = setpoints.read(res.outputs["setpoints"])
    P = M.fk(rho) - M.program_origin
    stops = {5: [20, 0, 0], 7: [20, 20, 0], 9: [0, 20, 0], 11: [-10, -5, 0]}   # line of the stop
    for ln, q in stops.items():
        at = np.flatnonzero(np.linalg.norm(P - q, axis=1) < 1e-9)
        assert len(at) >= 2 and np.all(np.diff(at) == 1), (ln, at)
        assert np.all(rho[at] == rho[at[0]])                     # held: zero differences
    dwell = np.flatnonzero(np.linalg.norm(P - stops[5], axis=1) < 1e-9)
    assert (len(dwell) - 1) / RATE >= 0.5
    assert np.linalg.norm(P[-1] - [5, 5, 0]) < 1e-9                # the program's end
    for ln in (4, 6, 8, 10, 12, 13):
        assert ln in set(line.tolist()), ln
    r = setpoints.finite_difference_ratios(rho, RATE, M)
    assert r["peak_joint_jerk_ratio"] <= 1.01 and r["peak_joint_acceleration_ratio"] <= 1.01


SAMPLES = ROOT / "samples"


@pytest.mark.parametrize("name", ["pocket-helical.nc", "drill-canned.nc", "engrave.nc", "arcs-3planes.nc",
                                  pytest.param("surface-finish.nc", marks=pytest.mark.slow)])
def test_samples_default_streams_respect_every_limit(name, tmp_path):
    """The command's default run of each shipped sample: its jerk-limited stream, written and
    read back as CSV, HAL and NPZ, within 1.005 v, 1.01 a and 1.01 of the (assumed) jerk limit
    per joint, FK within the tolerance + 1 um of the programmed path, tool speed within 1.005 F."""
    from orthoglide_cam.job import JobOptions, run_job
    res = run_job(SAMPLES / name, JobOptions(machine=M, simulate=False, write_setpoints=False))
    assert isinstance(res.plan, jerk.JerkLimitedPlan) and res.plan.ok
    mot = res.program.motions
    tol = np.nanmax(np.where(np.isfinite(mot["blend_tol_mm"]) & (mot["blend_tol_mm"] > 0),
                             mot["blend_tol_mm"], M.blend_tolerance_mm))
    for fmt in setpoints.FORMATS:
        check_stream(res.plan, mot, tmp_path, tol, fmt)


BATCH_POINTS = plan.BATCH_POINTS


def _plans_batched_and_not(monkeypatch, motions, machine, program, tp, points=(0, BATCH_POINTS, 40), **kw):
    out = []
    for n in points:
        monkeypatch.setattr(plan, "BATCH_POINTS", n)
        out.append(plan.plan(motions, machine, program=program, toolpath=tp, solver="compiled", **kw))
    return out


def _same_plan(a, b):
    for k in ("knot_t", "knot_s", "knot_sd", "interval_sdd", "interval_segment", "interval_line"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert [(w.first_segment, w.last_segment, w.gridpoints, w.ends_in_stop) for w in a.windows] == \
        [(w.first_segment, w.last_segment, w.gridpoints, w.ends_in_stop) for w in b.windows]


@pytest.mark.parametrize("sample,machine", [
    ("drill-canned.nc", lambda: M), ("pocket-helical.nc", lambda: M),
    ("engrave.nc", lambda: replace(M, cartesian_acceleration_mm_s2=3000.0)),
    ("5axis/indexed-ac.nc", lambda: Machine.from_toml(ROOT / "samples" / "machine-5axis.toml"))])
def test_one_window_stretches_solved_together_are_the_same_profile(monkeypatch, sample, machine):
    """The one-window stretches between stops solved in one pass (``plan._solve_stretches``) give
    the profile window-by-window solving gives, to the bit: on the stop-rich tool paths the
    jerk-limited planner plans (a stop at every sharp corner), with the Cartesian acceleration
    limit's rows and on the table machine; in batches of every size down to 40 gridpoints."""
    from orthoglide_cam.job import JobOptions, run_job
    res = run_job(ROOT / "samples" / sample, JobOptions(machine=machine(), simulate=False,
                                                      write_setpoints=False, jerk_limit=False))
    motions, m = res.plan.toolpath.motions, res.machine
    tp = toolpath.build(motions, m, program=res.program, stop_above_rad=jerk.STOP_ABOVE_RAD)
    assert int(tp.stop_after.sum()) >= 5
    plain, *batched = _plans_batched_and_not(monkeypatch, motions, m, res.program, tp)
    for b in batched:
        _same_plan(plain, b)
    # and with what the jerk planner's rounds add: speed caps over ranges, acceleration shares
    L = float(tp.s0[-1])
    caps = (np.array([0.1, 0.5]) * L, np.array([0.2, 0.6]) * L, np.array([5.0, 2.0]))
    shares = (np.array([0.0, 0.7]) * L, np.array([0.4, 1.0]) * L, np.array([0.5, 0.25]))
    one, *batched = _plans_batched_and_not(monkeypatch, motions, m, res.program, tp, speed_caps=caps,
                                           acceleration_shares=shares)
    assert one.cycle_time_s > plain.cycle_time_s
    for b in batched:
        _same_plan(one, b)


def test_a_stretch_that_fails_in_a_batch_is_solved_again_the_robust_way(monkeypatch):
    """A stretch the one-pass solve reports failed is solved window by window, rescaled as
    ``_solve_range_robust`` does: the plan is the one window-by-window solving gives."""
    from orthoglide_cam.timing import topp_kernel
    m = zigzag()
    tp = toolpath.build(m, M, stop_above_rad=jerk.STOP_ABOVE_RAD)
    assert int(tp.stop_after.sum()) >= 3
    one, = _plans_batched_and_not(monkeypatch, m, M, None, tp, points=(0,))
    solve = topp_kernel.solve_stretches
    failed = []

    def every_other_fails(*args):
        sd, ok = solve(*args)
        ok[::2] = False
        failed.append(int((~ok).sum()))
        return sd, ok
    monkeypatch.setattr(topp_kernel, "solve_stretches", every_other_fails)
    two, = _plans_batched_and_not(monkeypatch, m, M, None, tp, points=(BATCH_POINTS,))
    assert sum(failed) >= 2
    _same_plan(one, two)
