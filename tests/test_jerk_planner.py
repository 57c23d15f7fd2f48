"""The jerk-limited planner against the optimum: rest-to-rest moves on the Cartesian machine
against the closed-form 7-phase S-curve, straight stretches shaped for a window A / j, blended
stretches at the corner share that is fastest for them, and every stream within its limits as
the written file gives them."""
import math

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.machine import Machine
from orthoglide_cam.output import setpoints
from orthoglide_cam.path import toolpath
from orthoglide_cam.timing import jerk, plan
from motions import moves

C = Machine.cartesian()
M = Machine.default()
RATE = 1000.0


def s_curve_time(D, V, A, J):
    """Least time (s) of a rest-to-rest move over D at speed, acceleration and jerk limits V, A,
    J: the textbook 7-phase S-curve (Biagiotti & Melchiorri, Trajectory Planning for Automatic
    Machines, sec. 3.4), written here apart from the planner's own closed form: first the
    phases' durations assuming both V and A are reached, then each case that is not."""
    # jerk phase Tj, acceleration phase Ta (incl. both jerk phases), cruise Tv
    if V * J >= A * A:
        Tj, Ta = A / J, A / J + V / A
    else:
        Tj = math.sqrt(V / J)
        Ta = 2.0 * Tj
    Tv = D / V - Ta
    if Tv >= 0:
        return 2.0 * Ta + Tv
    # V not reached: the largest peak speed v with Tv = 0
    if D >= 2.0 * A ** 3 / J ** 2:          # A still reached
        Tj = A / J
        Ta = 0.5 * (Tj + math.sqrt(Tj * Tj + 4.0 * D / A))
        return 2.0 * Ta
    Tj = (D / (2.0 * J)) ** (1.0 / 3.0)     # neither: jerk alone, 4 phases of Tj
    return 4.0 * Tj


def line_limits(m, d):
    """A Cartesian machine's speed, acceleration and jerk limits along the unit direction d."""
    g = np.abs(d)
    g = g[g > 0]
    pick = lambda lim: float(np.min(np.asarray(lim, float)[np.abs(d) > 0] / g))  # noqa: E731
    return pick(m.joint_velocity_limits), pick(m.joint_acceleration_limits), pick(m.joint_jerk_limits)


def test_the_reference_s_curve_formula_against_its_cases():
    """The oracle's own figures: the three cases meet where they should and give the known
    durations (D / V + V / A + A / J with both limits reached)."""
    V, A, J = 1000.0, 10000.0, 5e5
    assert s_curve_time(1000.0, V, A, J) == pytest.approx(1.0 + 0.1 + 0.02)
    # the boundaries between the cases are continuous
    D1 = V * (V / A + A / J)
    assert s_curve_time(D1 * (1 - 1e-9), V, A, J) == pytest.approx(s_curve_time(D1 * (1 + 1e-9), V, A, J), rel=1e-6)
    D2 = 2.0 * A ** 3 / J ** 2
    assert s_curve_time(D2 * (1 - 1e-9), V, A, J) == pytest.approx(s_curve_time(D2 * (1 + 1e-9), V, A, J), rel=1e-6)
    assert s_curve_time(7.0, V, A, J) == pytest.approx(4.0 * (3.5 / J) ** (1 / 3))


CARTESIAN_MOVES = [  # start, direction, length (mm), feed (mm/s; None: a rapid)
    ([-3.5, 0.0, 0.0], [1.0, 0.3, -0.2], 7.0, None),       # jerk alone
    ([-7.5, 0.0, 0.0], [1.0, 0.3, -0.2], 15.0, None),      # acceleration reached, not the speed
    ([-60.0, -40.0, -30.0], [120.0, 90.0, 70.0], 165.5, None),   # at the edge: both reached
    ([-80.0, 0.0, 0.0], [1.0, 0.0, 0.0], 160.0, None),     # along an axis
    ([-40.0, -40.0, 10.0], [1.0, 1.0, 0.0], 100.0, 250.0),  # a feed, reached with a long cruise
    ([0.0, 0.0, 0.0], [0.0, 0.0, -1.0], 2.0, 50.0),        # a short plunge at a slow feed
]


@pytest.mark.parametrize("start, direction, length, feed", CARTESIAN_MOVES)
def test_rest_to_rest_moves_on_the_cartesian_machine_within_2_percent_of_the_s_curve(start, direction, length, feed):
    """The shipped stream (sampled at 1 kHz, counted as the drive sees it: the samples from the
    start to the first at rest) within 1.02 x the closed-form optimum, and within every limit as
    its third differences give them."""
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    a = np.asarray(start, float)
    m = moves([a, a + length * d], kind=canon.RAPID if feed is None else canon.FEED,
              feed=feed if feed is not None else 50.0)
    p = jerk.plan(m, C, rate_hz=RATE)
    assert p.ok
    V, A, J = line_limits(C, d)
    if feed is not None:
        V = min(V, feed)
    ref = s_curve_time(length, V, A, J)
    ours = (setpoints.sample_count(p.cycle_time_s, RATE) - 1) / RATE
    old = jerk.plan(m, C, rate_hz=RATE, shaped=False)
    print(f"{length} mm: ours {ours:.4f} s, S-curve {ref:.4f} s ({ours / ref:.3f} x), "
          f"the filter as first shipped {old.cycle_time_s:.4f} s, TOPP-RA {p.cycle_time_s_without_jerk_limit:.4f} s")
    assert ref * (1 - 1e-6) <= ours <= 1.02 * ref
    t = np.arange(setpoints.sample_count(p.cycle_time_s, RATE)) / RATE
    rho, _ = p.joint_positions(t)
    r = setpoints.finite_difference_ratios(rho, RATE, C)
    assert r["peak_joint_velocity_ratio"] <= 1.0 + 1e-6
    assert r["peak_joint_acceleration_ratio"] <= 1.0 + 1e-6
    assert r["peak_joint_jerk_ratio"] <= 1.0 + 1e-6


def test_a_straight_stretch_is_shaped_for_a_window_of_a_over_j():
    """The 7 mm rapid: TOPP-RA alone runs it as a triangle (its acceleration swings from +A to
    -A at once: the window must be 2 A / j); shaped, it cruises at least A' / j between its
    ramps, its window is A' / j, and its knees are gridpoints."""
    d = np.array([1.0, 0.3, -0.2]) / np.linalg.norm([1.0, 0.3, -0.2])
    m = moves([[-3.5, 0, 0], np.array([-3.5, 0, 0]) + 7.0 * d], kind=canon.RAPID)
    tp = toolpath.build(m, C)
    caps, shares, knees = jerk._straight_run_limits(tp, C)
    assert len(caps[0]) == 1 and len(shares[0]) == 1 and len(knees) == 2
    raw = plan.plan(m, C, toolpath=tp, speed_caps=caps, acceleration_shares=shares, extra_gridpoints=knees)
    assert np.all(np.isin(knees, raw.knot_s))
    T = jerk._initial_widths(raw, C, RATE, jerk.run_times(raw))
    peak = np.abs(raw.state(np.linspace(0, raw.cycle_time_s, 2001)).rho_ddot).max(axis=0)
    a_over_j = float(np.max(peak / C.joint_jerk_limits)) / jerk.JERK_TARGET
    assert T[0] == pytest.approx(a_over_j, rel=0.01)
    old = jerk._initial_widths(raw, C, RATE, jerk.run_times(raw), swing=False)
    assert old[0] == pytest.approx(2.0 * a_over_j, rel=1e-6)


@pytest.mark.parametrize("name", ["engrave.nc", "pocket-helical.nc", "arcs-3planes.nc",
                                  "../../shared/corpus/programs/engrave.ngc"])
def test_the_compiled_width_search_gives_the_numpy_reference_widths(name):
    """The width search compiled (``filter_kernels.acceleration_change``, the raw joint
    acceleration from ``filter_kernels.path_state``, ``path.evaluate_kernel`` and the Orthoglide's
    ``joint_acceleration`` kernel) against its numpy form: the same widths, bit for bit, for
    every run of a program (blended, helical, arcs in three planes, a corpus engraving of 13
    runs), at two jerk scales."""
    from pathlib import Path
    from orthoglide_cam import gcode
    path = Path(__file__).resolve().parents[1] / "samples" / name
    if not path.exists():
        pytest.skip("shared corpus absent")
    prog = gcode.interpret(path)
    raw = plan.plan(prog.motions, M, program=prog)
    runs = jerk.run_times(raw)
    for scale in (1.0, 0.8):
        ref = jerk._initial_widths(raw, M, RATE, runs, jerk_scale=scale, compiled=False)
        got = jerk._initial_widths(raw, M, RATE, runs, jerk_scale=scale, compiled=True)
        np.testing.assert_array_equal(got, ref)
        assert len(ref) >= 1 and np.all(ref > 0)


@pytest.mark.parametrize("name", ["pocket-helical.nc", "arcs-3planes.nc", "engrave.nc"])
def test_the_compiled_path_state_is_the_numpy_one_bit_for_bit(name):
    """``filter_kernels.path_state`` (the width search's s, its segment, sdot and sddot) against
    ``ToppraPlan._locate``: the same bits at 100,000 random times, the knots themselves and
    times before the start and after the end; and so, with the compiled evaluations of the tool
    path (lines, arcs in three planes, helices) and the joints, the same joint accelerations."""
    from pathlib import Path
    from orthoglide_cam import gcode
    from orthoglide_cam.timing import filter_kernels
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / name)
    raw = plan.plan(prog.motions, M, program=prog)
    assert np.any(raw.toolpath.kind[raw.interval_segment] != toolpath.LINE)
    rng = np.random.default_rng(5)
    t = np.concatenate([rng.uniform(-0.1, raw.cycle_time_s + 0.1, 100_000), raw.knot_t, [-1.0, 1e9]])
    n = len(t)
    got = [np.empty(n), np.empty(n, np.int64), np.empty(n), np.empty(n)]
    filter_kernels.path_state(t, raw.knot_t, raw.knot_s, raw.knot_sd, raw.interval_sdd, raw.interval_segment, *got)
    _, i, s, sd, u = raw._locate(t)
    for a, b in zip(got, (s, raw.interval_segment[i], sd, u)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(jerk._raw_joint_acceleration(raw, t, True), raw.joint_acceleration(t))


@pytest.mark.parametrize("name", ["drill-canned.nc", "surface-finish.nc", "engrave.nc",
                                  "../../shared/corpus/programs/bear.nc", "random rapids"])
def test_the_compiled_straight_stretch_search_gives_the_numpy_reference(name, monkeypatch):
    """``filter_kernels.straight_search`` against its numpy form: the same speed caps, shares
    and knees, bit for bit, for every straight stop-to-stop stretch of a program (and of 300
    random rapids across the Orthoglide's cube, from 0.01 mm to 150 mm), on both machines and
    at two jerk scales."""
    from pathlib import Path
    from orthoglide_cam import gcode
    if name == "random rapids":
        rng = np.random.default_rng(7)
        ends = rng.uniform(-90.0, 90.0, (301, 3))
        ends[1:] = ends[:-1] + (ends[1:] - ends[:-1]) * np.logspace(-4, 0, 300)[rng.permutation(300), None]
        mo, prog = moves(ends, kind=canon.RAPID), None
    else:
        path = Path(__file__).resolve().parents[1] / "samples" / name
        if not path.exists():
            pytest.skip("shared corpus absent")
        prog = gcode.interpret(path)
        mo = prog.motions
    for machine in (M, C):
        tp = toolpath.build(mo, machine, program=prog, stop_above_rad=jerk.STOP_ABOVE_RAD)
        for scale in (1.0, 0.8):
            ref = jerk._straight_run_limits(tp, machine, scale, compiled=False)
            got = jerk._straight_run_limits(tp, machine, scale, compiled=True)
            for a, b in zip(ref[0] + ref[1] + [ref[2]], got[0] + got[1] + [got[2]]):
                np.testing.assert_array_equal(b, a)
            assert len(ref[2]) >= 2
    # and a block of stretches per thread (a long program's): the same bits
    monkeypatch.setattr(jerk, "PARALLEL_STRAIGHT_STRETCHES", 2)
    monkeypatch.setattr(jerk, "cores", lambda: 2)
    blocks = jerk._straight_run_limits(tp, machine, 0.8, compiled=True)
    for a, b in zip(got[0] + got[1] + [got[2]], blocks[0] + blocks[1] + [blocks[2]]):
        np.testing.assert_array_equal(b, a)


def test_the_closed_form_on_lines_is_the_two_point_rule_it_replaced():
    """The stream's integral over a line's interval in closed form (``_partial_numpy``, and its
    kernel bit for bit: below) against the 2-point Gauss-Legendre rule, exact on lines, that it
    replaced, on 200,000 partial intervals of samples/engrave.nc's lines: the same to the rule's
    rounding (its points add p0 before taking ref off again), and on 300 of them as close to the
    exact (rational) integral as the rule or closer."""
    from fractions import Fraction
    from pathlib import Path
    from orthoglide_cam import gcode
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / "engrave.nc")
    p = jerk.plan(prog.motions, M, program=prog, rate_hz=RATE)
    r, tp = p.raw, p.toolpath
    rng = np.random.default_rng(5)
    lines = np.flatnonzero(tp.kind[r.interval_segment] == toolpath.LINE)
    i = rng.choice(lines, 200_000)
    t_end = r.knot_t[i] + rng.random(len(i)) * (r.knot_t[i + 1] - r.knot_t[i])
    h = t_end - r.knot_t[i]          # as _partial_numpy has it
    x, w = jerk.GL2
    tau = 0.5 * h[:, None] * (x + 1.0)
    s = r.knot_s[i][:, None] + r.knot_sd[i][:, None] * tau + 0.5 * r.interval_sdd[i][:, None] * tau * tau
    P = tp.position(s.ravel(), np.repeat(r.interval_segment[i], 2)).reshape(len(i), 2, 3)
    rule = 0.5 * h[:, None] * np.einsum("g,ngk->nk", w, P - p.ref)
    closed = p._partial_numpy(i, t_end)
    size = (h * (np.abs(P).max(axis=(1, 2)) + np.abs(p.ref).max()))[:, None]   # what the rule rounds at
    assert np.all(np.abs(closed - rule) <= 1e-14 * size)
    F = lambda v: Fraction(float(v))  # noqa: E731
    for k in rng.choice(len(i), 300, replace=False):
        ii, seg, hh = i[k], r.interval_segment[i[k]], F(h[k])
        si = (hh * (F(r.knot_s[ii]) - F(tp.s0[seg])) + hh * hh * F(r.knot_sd[ii]) / 2
              + F(r.interval_sdd[ii]) * hh ** 3 / 6)
        for c in range(3):
            exact = hh * (F(tp.p0[seg][c]) - F(p.ref[c])) + F(tp.e1[seg][c]) * si
            assert abs(F(closed[k, c]) - exact) <= abs(F(rule[k, c]) - exact) + F(1e-16) * F(size[k, 0])


@pytest.mark.parametrize("name", ["pocket-helical.nc", "arcs-3planes.nc", "engrave.nc"])
def test_the_compiled_stream_integrals_give_the_numpy_reference(name):
    """``filter_kernels.partial_integrals`` (the stream's evaluation: each sample integrates the
    raw position over TOPP-RA's intervals) against its numpy form ``_partial_numpy``: bit for bit
    on 200,000 random partial intervals of lines, arcs in three planes and helices, on both
    machines, and the written stream the same in both. And the stream's sample kernels
    (``timing.stream_kernels``: TOPP-RA's positions and lines, the filtered positions, each run
    and window centre; the kinematics' ``compiled_ik``) against the numpy forms, bit for bit: at
    the servo samples in order (each search stepping on from the last), at random times out of
    order, at the runs' and intervals' ends, before the start and after the end; the stream's
    check the same in both."""
    from pathlib import Path
    from orthoglide_cam import gcode
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / name)
    rng = np.random.default_rng(3)
    for machine in (M, C):
        raw = plan.plan(prog.motions, machine, program=prog)
        p = jerk.plan(prog.motions, machine, program=prog, rate_hz=RATE, unlimited=raw)
        r = p.raw
        assert np.any(p.toolpath.kind[r.interval_segment] != toolpath.LINE)     # arcs are met
        i = rng.integers(0, len(r.interval_sdd), 200_000)
        t_end = r.knot_t[i] + rng.random(len(i)) * (r.knot_t[i + 1] - r.knot_t[i])
        np.testing.assert_array_equal(p._partial(i, t_end, compiled=True), p._partial_numpy(i, t_end))
        t = np.arange(0.0, p.cycle_time_s, 1.0 / RATE)
        compiled = p.tip_position(t)
        with pytest.MonkeyPatch.context() as mp:        # every kernel choice in jerk.py: numpy
            mp.setattr(jerk, "use_compiled", lambda *a: False)
            reference = p.tip_position(t)
            check_numpy = jerk.check_stream(p, RATE, jerk.ProgrammedPath(prog.motions, machine, prog), workers=1)
        np.testing.assert_array_equal(compiled, reference)
        times = np.concatenate([t, rng.uniform(-0.5, p.cycle_time_s + 0.5, 20_000), r.knot_t, p.out_t0,
                                p.out_t1, p.out_t0 + p.T, [-1.0, 1e9, p.cycle_time_s]])
        for tt in (t, times):
            for a, b in zip(r.joint_positions(tt, compiled=True), r.joint_positions(tt)):
                np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(r.line_of(tt, compiled=True), r.line_of(tt))
            got, want = p.tip_state(tt, derivatives=False, compiled=True), p.tip_state(tt, derivatives=False)
            for k in (0, 3, 4):             # P, the run, the window's centre
                np.testing.assert_array_equal(got[k], want[k])
            for a, b in zip(p.joint_positions(tt, compiled=True), p.joint_positions(tt)):
                np.testing.assert_array_equal(a, b)
        assert np.any(got[3] < 0) and np.any(got[3] >= 0)          # samples at rest and moving
        with pytest.MonkeyPatch.context() as mp:        # the check's positions through the kernels
            mp.setattr(jerk, "use_compiled", lambda c, n, m, module: module.endswith("stream_kernels"))
            check = jerk.check_stream(p, RATE, jerk.ProgrammedPath(prog.motions, machine, prog), workers=1)
        for k, v in check_numpy.items():
            np.testing.assert_array_equal(check[k], v)


def test_a_feed_changed_at_every_join_keeps_its_speed():
    """wave.gcode's kind of path: 4 mm moves up and down a relief, each with its own feed (4.5-8.3
    mm/s). The speed caps at the feed joins hold over their ranges only, so the jerk-limited
    stream takes 1.016 x TOPP-RA's time (1.13 x when a cap's bracketing gridpoints, the whole
    line, were capped), within every limit."""
    rng = np.random.default_rng(5)
    x = np.arange(31) * 4.0
    pts = np.column_stack([x - 60, np.zeros(31), -rng.uniform(0.3, 2.3, 31)])
    mo = moves(pts, feed=5.0, blend_tol_mm=0.01)
    mo["feed_mm_s"] = rng.uniform(4.5, 8.3, len(mo))
    raw = plan.plan(mo, M)
    p = jerk.plan(mo, M, rate_hz=RATE, unlimited=raw)
    assert p.ok and p.cycle_time_s <= 1.03 * raw.cycle_time_s
    rho, _ = p.joint_positions(np.arange(setpoints.sample_count(p.cycle_time_s, RATE)) / RATE)
    r = setpoints.finite_difference_ratios(rho, RATE, M)
    assert r["peak_joint_jerk_ratio"] <= 1.01 and r["peak_joint_acceleration_ratio"] <= 1.01


def test_the_widths_searched_in_worker_processes_are_the_same(monkeypatch):
    """The width search's batches of runs (and a long run's blocks) in two forked processes:
    the same widths as in this process (engrave.ngc's 13 runs in batches of one or two)."""
    from pathlib import Path
    from orthoglide_cam import gcode
    path = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus" / "programs" / "engrave.ngc"
    if not path.exists():
        pytest.skip("shared corpus absent")
    prog = gcode.interpret(path)
    raw = plan.plan(prog.motions, M, program=prog)
    runs = jerk.run_times(raw)
    monkeypatch.setattr(jerk, "SWING_BATCH_ROWS", 1 << 12)
    monkeypatch.setattr(jerk, "SWING_KEEP_ROWS", 1 << 15)     # the longest runs by blocks
    monkeypatch.setattr(jerk, "SWING_BLOCK", 1 << 12)
    here = jerk._initial_widths(raw, M, RATE, runs, workers=1)
    pool = jerk._initial_widths(raw, M, RATE, runs, workers=2)
    np.testing.assert_array_equal(pool, here)
    assert len(here) == 13


def test_the_stream_checked_in_worker_processes_gives_the_same_result():
    """check_stream's chunks in two forked processes: the same peaks, ratios and limit passes,
    in the same order, as in this process (here 22 chunks of 512 samples; a round of the
    planner with its caps, so that the passes are many)."""
    from pathlib import Path
    from orthoglide_cam import gcode
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / "engrave.nc")
    raw = plan.plan(prog.motions, M, program=prog)
    T = jerk._initial_widths(raw, M, RATE, jerk.run_times(raw)) * 0.6     # too narrow: passes
    p = jerk.JerkLimitedPlan(raw, M, T, RATE)
    programmed = jerk.ProgrammedPath(prog.motions, M, prog)
    here = jerk.check_stream(p, RATE, programmed, chunk=1 << 9, workers=1)
    pool = jerk.check_stream(p, RATE, programmed, chunk=1 << 9, workers=2)
    assert len(here["over"]) > 100
    assert set(here) == set(pool)
    for key in here:
        np.testing.assert_array_equal(np.asarray(pool[key]), np.asarray(here[key]), err_msg=key)


@pytest.mark.parametrize("name", ["engrave.nc", "pocket-helical.nc"])
def test_blended_samples_are_faster_than_the_filter_as_first_shipped_and_hold(name):
    """Blended stretches get the corner share that is fastest for them among the candidates
    (the filter as first shipped ran them all at the lowest), and the stream still holds every
    limit and the tolerance."""
    from pathlib import Path
    from orthoglide_cam import gcode
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / name)
    new = jerk.plan(prog.motions, M, program=prog, rate_hz=RATE)
    old = jerk.plan(prog.motions, M, program=prog, rate_hz=RATE, shaped=False)
    print(f"{name}: {new.cycle_time_s:.2f} s against {old.cycle_time_s:.2f} s "
          f"(TOPP-RA {new.cycle_time_s_without_jerk_limit:.2f} s)")
    assert new.ok and old.ok
    assert new.cycle_time_s < 0.97 * old.cycle_time_s
    assert new.peak_joint_jerk_ratio <= 1.0 and new.peak_joint_acceleration_ratio <= 1.0 + 1e-6
    assert new.deviation_ratio <= 1.0 and new.peak_feed_ratio <= 1.0 + 1e-6


def test_the_corner_share_is_the_fastest_candidate_whose_stream_holds():
    """engrave.nc's blended stretch: each candidate share planned and checked on its own; the
    one chosen is the fastest whose stream passes no joint limit or feed and stays within
    1.5 x the tolerance (what the final rounds' caps mend), not simply the highest."""
    from pathlib import Path
    from orthoglide_cam import gcode
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / "engrave.nc")
    m = prog.motions
    tp = toolpath.build(m, M, program=prog)
    first, last = jerk._stretches(tp)
    curvy = np.array([np.any(tp.kind[a:b + 1] != toolpath.LINE) for a, b in zip(first, last)])
    base = min(1.0, jerk.corner_acceleration_mm_s2(M) / float(np.min(M.joint_acceleration_mm_s2)))
    lo, hi = tp.s0[first][curvy], tp.s0[last + 1][curvy]
    programmed = jerk.ProgrammedPath(m, M, prog)
    chosen, _, _, _, _ = jerk._corner_shares(m, M, prog, tp, programmed, RATE, [lo, hi, np.full(len(lo), base)], None, {})
    held = {}
    for k in jerk.CORNER_CANDIDATES:
        p, _, _, _ = jerk._rounds(m, M, prog, tp, programmed, RATE, [lo, hi, np.full(len(lo), min(1.0, k * base))],
                               None, jerk.CANDIDATE_ROUNDS, {}, attempt="t")
        o = p.check["over"]
        if not np.any((o[:, 4] < 5) | (o[:, 3] > jerk.CANDIDATE_DEVIATION)):
            held[k] = p.cycle_time_s
    print("held candidates:", held, "chosen:", chosen / base)
    assert len(held) >= 1 and len(held) < len(jerk.CORNER_CANDIDATES)      # one is ruled out
    assert chosen / base == pytest.approx([min(held, key=held.get)] * len(lo))
    assert max(held) < max(jerk.CORNER_CANDIDATES)                  # not simply the highest


def test_a_program_of_two_stretches_is_faster_than_at_the_lowest_share():
    """Two stop-to-stop stretches (a reversal between them is an exact stop): tiny blended
    zigzags at a slow feed, then long lines with gentle corners at a fast one; the plan shipped
    holds and is faster than the filter at the lowest share alone."""
    zig = [[0.3 * k, 0.25 * (k % 2), 0.0] for k in range(31)]
    back = [zig[-2]]                                                    # straight back: a stop
    long = [[-60.0, 20.0, 0.0], [60.0, 22.0, 0.0], [-60.0, 24.0, 0.0], [60.0, 26.0, 0.0]]
    m = moves(zig + back + long, feed=100.0, blend_tol_mm=0.01)
    m["feed_mm_s"][len(zig):] = 800.0
    m["line"] = np.arange(1, len(m) + 1)
    tp = toolpath.build(m, M)
    assert tp.stop_after[:-1].sum() >= 1
    p = jerk.plan(m, M, rate_hz=RATE)
    lowest = jerk.plan(m, M, rate_hz=RATE, shaped=False)
    print(f"{p.cycle_time_s:.3f} s against {lowest.cycle_time_s:.3f} s at the lowest share")
    assert p.ok and p.cycle_time_s < 0.9 * lowest.cycle_time_s
    assert p.deviation_ratio <= 1.0 and p.peak_joint_jerk_ratio <= 1.0


# a 90 degree corner, then a 20 degree one, between 20 mm moves
CORNERS = [[0.0, 0.0, 0.0], [20.0, 0.0, 0.0], [20.0, 20.0, 0.0], [26.84, 38.79, 0.0]]


def test_a_sharp_corner_between_long_moves_is_an_exact_stop_in_the_stream(monkeypatch):
    """The jerk-limited stream stops at a 90 degree corner between 20 mm moves (its blend within
    0.01 mm would be passed at about 10 mm/s): the corner's exact point is in the stream, held
    for two samples. A 20 degree corner between them is passed at speed by the first route,
    within the tolerance of the programmed path; at F 200 stopping there too is faster (0.423
    s against 0.480 s: the route that stops at every corner, ``STOPS_ROUTE_RAD``), and ships."""
    pts = CORNERS
    m = moves(pts, feed=200.0, blend_tol_mm=0.01)
    t_of = lambda p: np.arange(setpoints.sample_count(p.cycle_time_s, RATE)) / RATE  # noqa: E731

    def held_at(P, q):
        at = np.flatnonzero(np.linalg.norm(P - q, axis=1) < 1e-9)
        return len(at) >= 2 and bool(np.all(np.diff(at) == 1))
    stops = jerk.plan(m, M, rate_hz=RATE)
    monkeypatch.setattr(jerk, "STOPS_ROUTE_RAD", math.pi)      # no corner more: the route is not planned
    passes = jerk.plan(m, M, rate_hz=RATE)
    assert stops.ok and passes.ok
    assert stops.cycle_time_s < 0.95 * passes.cycle_time_s
    for p, stopped in ((stops, True), (passes, False)):
        rho, _ = p.joint_positions(t_of(p))
        P = M.fk(rho) - M.program_origin
        assert held_at(P, pts[1])
        near = int(np.argmin(np.linalg.norm(P - pts[2], axis=1)))
        assert held_at(P, pts[2]) == stopped
        if not stopped:
            assert np.linalg.norm(P[near + 1] - P[near - 1]) > 0.02         # passed at over 10 mm/s
        assert jerk.ProgrammedPath(m, M).distance(M.fk(rho)).max() <= 0.01 + 1e-3
    # the corners stopped at that the programmed path blends, which the stream's finding names
    assert (stops.corner_stops, passes.corner_stops) == (2, 1)
    # --no-corner-stops: both corners passed, within the tolerance, in more time
    monkeypatch.undo()
    blended = jerk.plan(m, M, rate_hz=RATE, corner_stops=False)
    assert blended.ok and blended.corner_stops == 0 and blended.cycle_time_s > passes.cycle_time_s
    rho, _ = blended.joint_positions(t_of(blended))
    P = M.fk(rho) - M.program_origin
    assert not held_at(P, pts[1]) and not held_at(P, pts[2])
    assert jerk.ProgrammedPath(m, M).distance(M.fk(rho)).max() <= 0.01 + 1e-3
    assert blended.peak_joint_jerk_ratio <= 1.0 and blended.peak_feed_ratio <= 1.0 + 1e-6


def test_the_stream_finding_names_the_corners_it_stops_at(tmp_path):
    """STREAM_WITHIN_LIMITS says how many corners the stream stops at where the program blends
    them (G64): the rectangle's three 90 degree corners between 20 and 40 mm moves; none said
    where the program stops there itself (G61). The JSON's ``motion.corner_stops`` the same; and
    with ``--no-corner-stops`` none."""
    from orthoglide_cam.job import JobOptions, run_job
    for mode, said in (("G64 P0.01", "stops at 3 corners the program blends"), ("G61", None)):
        prog = tmp_path / f"{mode.split()[0]}.nc"
        prog.write_text(f"G21 G90 {mode}\nG0 X0 Y0 Z0\nG1 X40 F3000\nY20\nX0\nY0\nM2\n")
        res = run_job(prog, JobOptions(machine=M, simulate=False, out_dir=tmp_path / mode.split()[0]))
        [f] = [f for f in res.findings if f.code == "STREAM_WITHIN_LIMITS"]
        assert (said in f.message) if said else ("corner" not in f.message), f.message
        # the JSON's figure is the finding's
        from orthoglide_cam.report.job_report import build_json
        assert build_json(res, accounting=False)["motion"]["corner_stops"] == (3 if said else 0)
    # --no-corner-stops: the stream passes the three corners the program blends
    from click.testing import CliRunner
    from orthoglide_cam.cli import main
    r = CliRunner().invoke(main, [str(tmp_path / "G64.nc"), "--no-corner-stops", "--check", "--no-sim",
                                  "--json", str(tmp_path / "passed.json")], catch_exceptions=False)
    import json
    rep = json.loads((tmp_path / "passed.json").read_text())
    assert r.exit_code == 0 and rep["motion"]["corner_stops"] == 0
    [f] = [f for f in rep["findings"] if f["code"] == "STREAM_WITHIN_LIMITS"]
    assert "corner" not in f["message"]


@pytest.mark.parametrize("follows", [None, "stream", "gaps"])
@pytest.mark.parametrize("watch", [0.3, 0.8, 5.0])
def test_the_deviation_ratios_are_exact_where_they_matter(watch, follows):
    """ProgrammedPath.deviation_ratios against every distance computed exactly, on engrave.nc's
    stream: the largest ratio and every one above ``watch`` are the exact ones, bit for bit; the
    others are bounds from above that pass neither, found without the ball query. ``follows``:
    the samples bounded by the compiled search along the chords from the sample before
    (``filter_kernels.followed_chord_bound``), every one or all but one in twenty (restarts
    from the nearest-point query)."""
    from pathlib import Path
    from orthoglide_cam import gcode
    from orthoglide_cam.timing import filter_kernels  # noqa: F401 (loaded: the compiled search runs)
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / "engrave.nc")
    p = jerk.plan(prog.motions, M, program=prog, rate_hz=RATE)
    P = p.tip_state(np.arange(0.0, p.cycle_time_s, 1.0 / RATE), derivatives=False)[0]
    pp = jerk.ProgrammedPath(prog.motions, M, prog)
    allowed = np.full(len(P), 0.011)
    d = pp.distance(P)
    exact = d / allowed
    if follows is not None:
        follows = np.ones(len(P), bool) if follows == "stream" else np.arange(len(P)) % 20 != 0
        bound = pp.upper_bound(P, follows)
        assert np.all(bound >= d)
        assert np.mean(bound <= pp.upper_bound(P)) > 0.99       # as near as the query's: the search follows
    queried = []
    distance = pp.distance
    pp.distance = lambda pts: queried.append(len(pts)) or distance(pts)
    got = pp.deviation_ratios(P, allowed.copy(), watch, follows=follows)
    assert got.max() == exact.max()
    assert np.array_equal(got > watch, exact > watch)
    np.testing.assert_array_equal(got[exact > watch], exact[exact > watch])
    assert np.all(got >= exact)
    # the ball queries were for the samples above watch and a few near the largest only (and,
    # followed, a few whose search along the chords stopped short: a retract up its own plunge)
    assert sum(queried) <= (exact > watch).sum() + 4096 + 0.001 * len(P) and sum(queried) < 0.5 * len(P)


@pytest.mark.parametrize("bound", ["CANDIDATE_MAX_SAMPLES", "CANDIDATE_MAX_SEGMENTS"])
def test_a_long_stream_plans_at_one_candidate_without_the_search(monkeypatch, bound):
    """Past ``CANDIDATE_MAX_SAMPLES`` moving samples or ``CANDIDATE_MAX_SEGMENTS`` segments the
    candidate shares are not searched and the second route is not planned (their passes would
    multiply a long job's planning): one plan at ``LONG_STREAM_CANDIDATE``, which holds and beats
    the lowest candidate (the one taken before session 16: engrave.nc 12.06 s against 11.85 s)."""
    from pathlib import Path
    from orthoglide_cam import gcode
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / "engrave.nc")
    monkeypatch.setattr(jerk, bound, 0)
    seen = set()
    p = jerk.plan(prog.motions, M, program=prog, rate_hz=RATE, progress=lambda stage, d, t: seen.add(stage))
    assert p.ok and not any(s.startswith(("jerk share", "jerk first filter")) for s in seen)
    monkeypatch.setattr(jerk, "LONG_STREAM_CANDIDATE", jerk.CORNER_CANDIDATES[0])
    lowest = jerk.plan(prog.motions, M, program=prog, rate_hz=RATE)
    assert lowest.ok and p.cycle_time_s < lowest.cycle_time_s
    monkeypatch.undo()
    searched = jerk.plan(prog.motions, M, program=prog, rate_hz=RATE)
    # the search and the second route are never slower (engrave.nc: 11.66 s against 12.06 s)
    assert searched.cycle_time_s <= p.cycle_time_s * (1 + 1e-12)


def test_the_stream_shipped_is_never_slower_than_the_first_filter():
    """The two routes are both planned and checked; the faster that holds ships. A path whose
    feed changes at every join (wave.gcode's pattern: 4 mm moves up and down, each its own F)
    ran slower shaped than under the first filter: the first filter's stream ships there."""
    rng = np.random.default_rng(7)
    x = np.arange(0, 41, 4.0)
    pts = np.column_stack([x - 20.0, np.zeros_like(x), -rng.uniform(0.5, 2.5, len(x))])
    m = moves(pts, feed=5.0, blend_tol_mm=0.01)
    m["feed_mm_s"] = rng.uniform(4.0, 7.5, len(m))
    p = jerk.plan(m, M, rate_hz=RATE)
    first = jerk.plan(m, M, rate_hz=RATE, shaped=False)
    assert p.ok and first.ok
    assert p.cycle_time_s <= first.cycle_time_s * (1 + 1e-12)
    assert p.peak_feed_ratio <= 1.0 + 1e-6 and p.deviation_ratio <= 1.0


def test_candidates_and_routes_planned_on_every_core_give_the_serial_stream(monkeypatch):
    """A short stream's rounds run in one process, so its candidate shares and its other routes
    are planned in forked processes instead: the same stream, bit for bit, as planned one after
    another (tight blends near Q2: its first route is slow, so all four other routes are
    planned, and each its candidates)."""
    from test_plan import q2_tight_blends
    m = q2_tight_blends()
    pools = []
    real_map = jerk._ordered_map

    def ordered_map(fn, ctx, items, workers, here_first=False):
        pools.append((fn.__name__, workers, len(items), here_first))
        return real_map(fn, ctx, items, workers, here_first)
    monkeypatch.setattr(jerk, "_ordered_map", ordered_map)
    monkeypatch.setattr(jerk, "cores", lambda: 2)
    seen = {}
    pool = jerk.plan(m, M, rate_hz=RATE,
                     progress=lambda stage, done, total: seen.setdefault(stage, []).append((done, total)))
    # the first candidate here while two workers plan the other two; the four routes in two
    assert ("_candidate_rounds", 2, 3, True) in pools and ("_route_task", 2, 4, False) in pools
    # a bar for each batch, from 0 to its end as the candidates and routes come back; the first
    # route's final rounds (here) a bar each
    assert seen["jerk shares"] == [(0, 3), (1, 3), (2, 3), (3, 3)]
    assert seen["jerk routes"] == [(0, 4), (1, 4), (2, 4), (3, 4), (4, 4)]
    assert not any(s.startswith(("jerk share ", "jerk whole blends", "jerk blended", "jerk first filter",
                                 "jerk stops"))
                   for s in seen)
    pools.clear()
    monkeypatch.setattr(jerk, "cores", lambda: 1)
    here = jerk.plan(m, M, rate_hz=RATE)
    assert all(w == 1 for _, w, _, _ in pools)
    assert pool.ok and here.ok and pool.rounds == here.rounds and pool.attempts == here.attempts
    assert pool.cycle_time_s == here.cycle_time_s
    np.testing.assert_array_equal(pool.T, here.T)
    for key in ("knot_t", "knot_s", "knot_sd", "interval_sdd"):
        np.testing.assert_array_equal(getattr(pool.raw, key), getattr(here.raw, key), err_msg=key)
    np.testing.assert_array_equal(pool.check["over"], here.check["over"])
    t = np.linspace(0.0, here.cycle_time_s, 4001)
    for a, b in zip(pool.joint_positions(t), here.joint_positions(t)):
        np.testing.assert_array_equal(a, b)


def _pocket_sample():
    from pathlib import Path
    from orthoglide_cam import gcode
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / "pocket-helical.nc")
    tp = toolpath.build(prog.motions, M, program=prog, stop_above_rad=jerk.STOP_ABOVE_RAD)
    return prog, tp, jerk.ProgrammedPath(prog.motions, M, prog)


def test_rounds_started_from_what_they_learned_give_the_same_stream_at_once():
    """The caps and derates a route's rounds learned, handed to new rounds, reproduce the stream
    they ended with in one round: what the final rounds inherit from the corner-share search,
    and an attempt from the one before it, is what those rounds would have found again
    (bear.nc: 31 -> 18 rounds, its stream 239.41 -> 239.52 s)."""
    prog, tp, programmed = _pocket_sample()
    first, last = jerk._stretches(tp)
    shares = [tp.s0[first], tp.s0[last + 1], np.full(len(first), 0.5)]
    p, ok, _, learned = jerk._rounds(prog.motions, M, prog, tp, programmed, RATE, shares, None,
                                     jerk.MAX_ROUNDS, {}, attempt="t")
    assert ok and p.rounds >= 2 and len(learned.caps[0])        # it took caps to hold
    again, ok2, _, learned2 = jerk._rounds(prog.motions, M, prog, tp, programmed, RATE, shares, None,
                                           jerk.MAX_ROUNDS, {}, attempt="t", learned=learned)
    assert ok2 and again.rounds == 1
    assert again.cycle_time_s == p.cycle_time_s
    assert all(np.array_equal(a, b) for a, b in zip(learned.caps, learned2.caps))
    # a run whose share changes starts afresh: its caps are left behind, the others kept
    mid = 0.5 * (learned.caps[0] + learned.caps[1])
    lo, hi = [float(mid[0]) - 1e-6], [float(mid[0]) + 1e-6]
    kept = learned.outside(lo, hi)
    assert len(kept.caps[0]) == len(mid) - int(np.sum(np.abs(mid - mid[0]) <= 1e-6))
    assert kept.t_scale == learned.t_scale


def test_a_route_that_cannot_beat_the_stream_in_hand_is_left_early():
    """A second route stops as soon as its candidates' bound or a round's stream is no faster
    than the stream that already holds (its rounds only add caps); given room, it plans what it
    plans without the bound."""
    prog, tp, programmed = _pocket_sample()
    args = (prog.motions, M, prog, tp, programmed, RATE, None, jerk.MAX_ROUNDS, {})
    p, ok, _ = jerk._route(*args, shaped=True)
    assert ok
    assert jerk._route(*args, shaped=True, beat=0.9 * p.cycle_time_s) is None
    assert jerk._route(*args, shaped=False, beat=0.9 * p.cycle_time_s) is None
    q, q_ok, _ = jerk._route(*args, shaped=True, beat=2.0 * p.cycle_time_s)
    assert q_ok and q.cycle_time_s == p.cycle_time_s


def test_the_vectorised_s_curve_times_are_the_reference_formula():
    """``jerk.s_curve_times`` (the stops route's estimate) against the textbook formula above, on
    moves from 1 um to 1 m at speeds from 1 to 2000 mm/s, in all three cases; no move, no time."""
    rng = np.random.default_rng(3)
    D, V = 10 ** rng.uniform(-3, 3, 3000), 10 ** rng.uniform(0, 3.3, 3000)
    for A, J in ((10000.0, 5e5), (1000.0, 1e6), (5e4, 1e5)):
        ref = np.array([s_curve_time(d, v, A, J) for d, v in zip(D, V)])
        np.testing.assert_allclose(jerk.s_curve_times(D, V, A, J), ref, rtol=1e-12)
    assert list(jerk.s_curve_times(np.array([0.0, 2.0]), np.array([100.0, 0.0]), 1e4, 5e5)) == [0.0, 0.0]


def test_the_stops_route_is_left_unplanned_where_its_estimate_cannot_win(monkeypatch):
    """The route that stops at every corner over ``STOPS_ROUTE_RAD`` is estimated from below first
    (TOPP-RA per run, or the S-curve over it at the loosest limits): on the corner path at F 200
    the estimate is under the route's planned time and over TOPP-RA's; against a stream in hand
    faster than the estimate the route returns at once, without a round."""
    pts = CORNERS
    m = moves(pts, feed=200.0, blend_tol_mm=0.01)
    tp = toolpath.build(m, M, stop_above_rad=jerk.STOPS_ROUTE_RAD, blend_share=jerk.STREAM_BLEND_SHARE)
    assert tp.stop_after[:-1].sum() == 2
    args = (m, M, None, tp, jerk.ProgrammedPath(m, M), RATE, None, jerk.MAX_ROUNDS, {})
    planned, ok, _ = jerk._route(*args, shaped=True)
    estimate = jerk._estimate_from_below(m, M, None, tp, {})
    topp = plan.plan(m, M, toolpath=tp).cycle_time_s
    assert ok and topp < estimate < planned.cycle_time_s
    rounds = []
    monkeypatch.setattr(jerk, "_rounds", lambda *a, **k: rounds.append(1))
    assert jerk._route(*args, shaped=True, beat=0.99 * estimate, estimated=True) is None and not rounds


def test_blends_within_a_share_of_the_tolerance_leave_the_filter_room_on_a_relief_row():
    """One row of bear.nc's relief (89 moves of 0.16-1.5 mm turning by 2-36 degrees, F100): the
    window pulls each kink inward on top of its blend, so blends within ``STREAM_BLEND_SHARE``
    of the tolerance let the stream run faster than blends at the whole of it (1.047 s against
    1.200 s), both within the tolerance of the programmed path; the route shipped is the
    faster."""
    from pathlib import Path
    from orthoglide_cam import gcode
    path = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus" / "programs" / "bear.nc"
    if not path.exists():
        pytest.skip("shared corpus absent")
    mo = gcode.interpret(path).motions[8263:8352]
    programmed = jerk.ProgrammedPath(mo, M)
    got = {}
    for share in (1.0, jerk.STREAM_BLEND_SHARE):
        tp = toolpath.build(mo, M, stop_above_rad=jerk.STOP_ABOVE_RAD, blend_share=share)
        p, ok, _ = jerk._route(mo, M, None, tp, programmed, RATE, None, jerk.MAX_ROUNDS, {}, shaped=True)
        assert ok and p.check["deviation_ratio"] <= 1.0 and p.check["jerk"].max() <= 1.0
        got[share] = p.cycle_time_s
    assert got[jerk.STREAM_BLEND_SHARE] < 0.92 * got[1.0]
    shipped = jerk.plan(mo, M, rate_hz=RATE)
    assert shipped.ok and shipped.cycle_time_s <= min(got.values()) * (1 + 1e-9)


def test_a_short_stream_gets_the_whole_blend_route_only_where_it_can_differ_and_is_slow():
    """samples/engrave.nc at 0.3 of its blends takes 1.036 x TOPP-RA (more than
    ``WHOLE_BLENDS_ABOVE``, a short stream): the route with whole blends is planned too and its
    faster stream ships (11.465 s against 11.561 s). arcs-3planes.nc has no blend to tighten:
    its tool path with whole blends is the same path, not planned again."""
    from pathlib import Path
    from orthoglide_cam import gcode
    root = Path(__file__).resolve().parents[1] / "samples"
    for name, whole in (("engrave.nc", True), ("arcs-3planes.nc", False)):
        prog = gcode.interpret(root / name)
        seen = set()
        p = jerk.plan(prog.motions, M, program=prog, rate_hz=RATE,
                      progress=lambda stage, done, total: seen.add(stage))
        assert p.ok
        assert any(s.startswith("jerk whole blends ") for s in seen) == whole, (name, sorted(seen))
        assert not any(s.startswith(("jerk blended ", "jerk first filter ")) for s in seen)
        if whole:
            tight = toolpath.build(prog.motions, M, program=prog, stop_above_rad=jerk.STOP_ABOVE_RAD,
                                   blend_share=jerk.STREAM_BLEND_SHARE)
            q, ok, _ = jerk._route(prog.motions, M, prog, tight, jerk.ProgrammedPath(prog.motions, M, prog),
                                   RATE, None, jerk.MAX_ROUNDS, {}, shaped=True)
            assert ok and p.cycle_time_s < q.cycle_time_s


@pytest.mark.parametrize("name", ["drill-canned.nc", "engrave.nc", "pocket-helical.nc"])
def test_the_exact_deviation_is_the_least_over_every_chord(name):
    """``ProgrammedPath.distance`` (the nearest dense point, then a ball query per chord group:
    a drilling cycle's retracts pass the same points again and again) against the minimum over
    every chord of the programmed path, the same formula: bit for bit, on points along the path,
    beside it and far from it."""
    from pathlib import Path
    from orthoglide_cam import gcode
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / name)
    pp = jerk.ProgrammedPath(prog.motions, M, prog)
    rng = np.random.default_rng(4)
    base = pp.dense[rng.integers(0, len(pp.dense), 600)]
    pts = base + rng.normal(size=base.shape) * rng.choice([0.0, 0.003, 0.02, 2.0], (len(base), 1))
    got = pp.distance(pts)
    every = np.arange(len(pp.a))
    brute = np.array([pp.chord_distances(q[None, :], every).min() for q in pts])
    np.testing.assert_array_equal(got, brute)


def test_the_compiled_difference_ratios_are_the_numpy_ones():
    """``stream_kernels.difference_ratios`` (the stream check's first to third differences over
    the limits, each joint's peak and each row's worst) against the numpy expression the check
    keeps: the same bits at every order and starting row, with rests left out of the samples
    (a gap in k) and a NaN, which propagates as numpy's maximum does."""
    from orthoglide_cam.timing import stream_kernels
    rng = np.random.default_rng(9)
    rho = np.cumsum(rng.normal(0, 1e-3, (3000, 3)), axis=0) + 200.0
    k = np.cumsum(rng.choice([1, 1, 1, 1, 1, 1, 1, 1, 1, 5], len(rho)))
    lims = np.array([900.0, 1000.0, 1100.0])
    for nan in (False, True):
        if nan:
            rho[1700, 1] = np.nan
        for order in (1, 2, 3):
            for first in (0, 1, 2):
                d = np.abs(np.diff(rho, order, axis=0)) * 1000.0 ** order / lims
                d[k[order:] - k[:-order] != order] = 0.0
                d = d[first:]
                peak = np.full(3, 0.5)
                worst = np.empty(len(rho) - order - first)
                stream_kernels.difference_ratios(rho, k, order, 1000.0 ** order, lims, first, peak, worst)
                np.testing.assert_array_equal(worst, d.max(axis=1))
                np.testing.assert_array_equal(peak, np.maximum(np.full(3, 0.5), d.max(axis=0)))
    assert np.isnan(peak[1]) and not np.isnan(peak[0])
