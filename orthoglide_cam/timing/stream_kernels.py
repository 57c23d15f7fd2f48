"""The stream's samples, compiled (numba): the tool positions and source lines the setpoint
writers and the jerk-limited stream's check read, sample by sample without the numpy forms'
temporaries. The numpy forms are the reference (the same operations in the same order, the same
bits; tests/test_setpoints.py): ``ToppraPlan.joint_positions`` (TOPP-RA's stream) and
``JerkLimitedPlan.tip_state`` without derivatives (the filtered one: each moving sample the
difference of two prefix integrals of the raw position over its window)."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..compiled import loop_kernel
from ..path.evaluate_kernel import point
from .filter_kernels import interval_from, partial_row, s_in, search_right_from, tau_in


@njit(cache=True, inline="always")
def _s_at(i, x, knot_t, knot_s, knot_sd, interval_sdd):
    """TOPP-RA's s at time x in interval i (``ToppraPlan._locate``)."""
    return s_in(i, tau_in(i, x, knot_t), knot_s, knot_sd, interval_sdd)


@njit(cache=True, inline="always")
def _line(i, s, interval_line, mark_s, mark_line, hint):
    """The source line at s in interval i (a dwell's own, else where the tool path is) and the
    mark it was found at (``hint``, where the next search starts: the samples come in order)."""
    if interval_line[i] >= 0:
        return interval_line[i], hint
    m = interval_from(s, mark_s, len(mark_s), hint)
    return mark_line[m], m


@loop_kernel
def raw_positions(t, knot_t, knot_s, knot_sd, interval_sdd, interval_segment, interval_line, mark_s, mark_line,
                  geometry, P, line):
    """TOPP-RA's tool positions P (N, 3) and source lines at times t."""
    n = len(interval_sdd)
    i = m = 0
    for r in range(len(t)):
        i = interval_from(t[r], knot_t, n, i)
        s = _s_at(i, t[r], knot_t, knot_s, knot_sd, interval_sdd)
        P[r, 0], P[r, 1], P[r, 2] = point(s, interval_segment[i], geometry)
        line[r], m = _line(i, s, interval_line, mark_s, mark_line, m)


@loop_kernel
def raw_lines(t, knot_t, knot_s, knot_sd, interval_sdd, interval_line, mark_s, mark_line, line):
    """TOPP-RA's source lines at times t (``ToppraPlan.line_of``)."""
    n = len(interval_sdd)
    i = m = 0
    for r in range(len(t)):
        i = interval_from(t[r], knot_t, n, i)
        line[r], m = _line(i, _s_at(i, t[r], knot_t, knot_s, knot_sd, interval_sdd), interval_line, mark_s,
                           mark_line, m)


@njit(cache=True, inline="always")
def _run_integral(r, u, hint, raw_t0, raw_t1, P0, P1, C0, C1, Ck, ref, knot_t, knot_s, knot_sd, interval_sdd,
                  interval_segment, geometry, gl):
    """``JerkLimitedPlan._C_ext``: the integral of run r's position (held before and after the
    run) from its start to run-local time u, less ref; and the interval it ended in (``hint``
    where it needed none: the next search starts there)."""
    D = raw_t1[r] - raw_t0[r]
    if u >= D:
        return ((C1[r, 0] - C0[r, 0]) + (u - D) * (P1[r, 0] - ref[0]),
                (C1[r, 1] - C0[r, 1]) + (u - D) * (P1[r, 1] - ref[1]),
                (C1[r, 2] - C0[r, 2]) + (u - D) * (P1[r, 2] - ref[2])), hint
    if u <= 0:
        return (u * (P0[r, 0] - ref[0]), u * (P0[r, 1] - ref[1]), u * (P0[r, 2] - ref[2])), hint
    x = raw_t0[r] + u
    i = interval_from(x, knot_t, len(interval_sdd), hint)
    h = min(max(x, knot_t[i]), knot_t[i + 1]) - knot_t[i]
    p0, p1, p2 = partial_row(i, h, knot_s, knot_sd, interval_sdd, interval_segment, geometry, ref, gl[0], gl[1])
    return ((Ck[i, 0] + p0) - C0[r, 0], (Ck[i, 1] + p1) - C0[r, 1], (Ck[i, 2] + p2) - C0[r, 2]), i


@loop_kernel
def filtered_positions(t, out_t0, out_t1, raw_t0, raw_t1, T, shift_after, P0, P1, C0, C1, Ck, ref, knot_t, knot_s,
                       knot_sd, interval_sdd, interval_segment, geometry, gl, P, run, centre):
    """The jerk-limited stream's tool positions P (N, 3) at times t, each sample's run (-1 at
    rest) and the raw time of its window's centre (``JerkLimitedPlan._where``): a moving sample is
    the mean of the run's raw position over the window, (C(tau) - C(tau - T)) / T + ref; at rest
    the raw position where the stream holds."""
    R = len(T)
    n = len(interval_sdd)
    cycle = knot_t[-1]
    i_hi = i_lo = i_rest = after = 0   # where the last sample's searches ended
    for q in range(len(t)):
        x = t[q]
        after = search_right_from(x, out_t0, after)
        r = after - 1                      # -1 before the first run
        rc = min(max(r, 0), R - 1)
        moving = r >= 0 and x < out_t1[rc]
        tau = x - out_t0[rc]
        if moving:
            run[q] = rc
            centre[q] = raw_t0[rc] + min(max(tau - 0.5 * T[rc], 0.0), raw_t1[rc] - raw_t0[rc])
            hi, i_hi = _run_integral(rc, tau, i_hi, raw_t0, raw_t1, P0, P1, C0, C1, Ck, ref, knot_t, knot_s,
                                     knot_sd, interval_sdd, interval_segment, geometry, gl)
            lo, i_lo = _run_integral(rc, tau - T[rc], i_lo, raw_t0, raw_t1, P0, P1, C0, C1, Ck, ref, knot_t, knot_s,
                                     knot_sd, interval_sdd, interval_segment, geometry, gl)
            for c in range(3):
                P[q, c] = (hi[c] - lo[c]) / T[rc] + ref[c]
        else:
            run[q] = -1
            rest_end = raw_t0[r + 1] if r + 1 < R else np.inf
            c0 = min(x - (shift_after[rc] if r >= 0 else 0.0), rest_end)
            centre[q] = c0
            xc = min(max(c0, 0.0), cycle)
            i_rest = interval_from(xc, knot_t, n, i_rest)
            s = _s_at(i_rest, xc, knot_t, knot_s, knot_sd, interval_sdd)
            P[q, 0], P[q, 1], P[q, 2] = point(s, interval_segment[i_rest], geometry)


@loop_kernel
def window_arc_lengths(t, run, centre, out_t0, raw_t0, raw_t1, T, knot_t, knot_s, knot_sd, interval_sdd,
                       interval_segment, s_lo, s_hi, segment):
    """What the stream's check reads of each sample's window, from ``filtered_positions``' run
    and centre: the raw arc lengths at the window's ends (``JerkLimitedPlan._raw_s`` at tau - T
    and tau; at rest both the arc length where the stream holds) and the segment at its centre
    (``JerkLimitedPlan.segment_at``)."""
    n = len(interval_sdd)
    cycle = knot_t[-1]
    i_lo = i_hi = i_c = 0
    for q in range(len(t)):
        c = centre[q]
        i_c = interval_from(c, knot_t, n, i_c)
        segment[q] = interval_segment[i_c]
        r = run[q]
        if r >= 0:
            tau = t[q] - out_t0[r]
            D = raw_t1[r] - raw_t0[r]
            x = raw_t0[r] + min(max(tau, 0.0), D)
            i_hi = interval_from(x, knot_t, n, i_hi)
            s_hi[q] = _s_at(i_hi, x, knot_t, knot_s, knot_sd, interval_sdd)
            x = raw_t0[r] + min(max(tau - T[r], 0.0), D)
            i_lo = interval_from(x, knot_t, n, i_lo)
            s_lo[q] = _s_at(i_lo, x, knot_t, knot_s, knot_sd, interval_sdd)
        else:
            x = min(max(c, 0.0), cycle)
            i = interval_from(x, knot_t, n, i_c)
            s_lo[q] = s_hi[q] = _s_at(i, x, knot_t, knot_s, knot_sd, interval_sdd)


@loop_kernel
def difference_ratios(rho, k, order, scale, limits, first, peak, worst):
    """The stream check's ``order``-th differences of the joint positions rho (rows in sample
    order, k their sample indices) as a drive sees them: |diff| x scale / limit per joint (scale
    = rate^order), 0 across a rest left out of k; from row ``first`` of the differences on, each
    joint's peak into ``peak`` (the larger of it and what it holds) and each row's largest into
    ``worst``. ``np.diff`` applied ``order`` times, in its operations' order; NaN propagates as
    numpy's maximum does."""
    nj = rho.shape[1]
    for j in range(first, rho.shape[0] - order):
        gap = k[j + order] - k[j] != order
        w = 0.0
        for c in range(nj):
            if gap:
                v = 0.0
            else:
                a0 = rho[j, c]
                a1 = rho[j + 1, c]
                if order == 1:
                    d = a1 - a0
                else:
                    a2 = rho[j + 2, c]
                    if order == 2:
                        d = (a2 - a1) - (a1 - a0)
                    else:
                        a3 = rho[j + 3, c]
                        d = ((a3 - a2) - (a2 - a1)) - ((a2 - a1) - (a1 - a0))
                v = abs(d) * scale / limits[c]
            if v > w or v != v:
                w = v
            if v > peak[c] or v != v:
                peak[c] = v
        worst[j - first] = w
