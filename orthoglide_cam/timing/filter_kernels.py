"""The jerk filter's hot loops, compiled (numba); ``jerk.py`` keeps each one's numpy form as the
reference the tests compare them with (tests/test_jerk_planner.py)."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..compiled import loop_kernel
from ..path.evaluate_kernel import point


@njit(cache=True)
def acceleration_change(ext, first, count, back, sel, out):
    """out[r] = the largest |ext[p, j] - ext[p - b, j]| over the positions p = first[r] ..
    first[r] + count[r] - 1, the joints j and b in (back[r] - 1, back[r]), for the runs r where
    sel[r]; 0 elsewhere. ``jerk._initial_widths``' change of the acceleration across a window."""
    nj = ext.shape[1]
    for r in range(len(first)):
        w = 0.0
        if sel[r]:
            for b in (back[r] - 1, back[r]):
                for p in range(first[r], first[r] + count[r]):
                    for j in range(nj):
                        d = abs(ext[p, j] - ext[p - b, j])
                        if d > w:
                            w = d
        out[r] = w
    return out


@njit(cache=True, nogil=True)
def straight_search(D, A_s, V, g2, aj, jj, ks, bisections, jerk_target, margin, margin_s,
                    out_v, out_total, out_s1, out_s2):
    """``jerk._straight_search_numpy`` per stretch r and share ks[r, c], in the same operations
    in the same order (so the same bits): the fastest cruise speed whose cruise lasts its window
    (bisected), and the time, s1, s2 of that profile (``jerk._straight_run_limits``). Releases the
    GIL: the stretches are independent, and a long program's are searched a block per thread."""
    R, n = A_s.shape
    K = ks.shape[1]
    xf = np.empty(n)
    xb = np.empty(n)
    vf = np.empty(n)
    vb = np.empty(n)
    tf = np.empty(n)
    tb = np.empty(n)
    prof = np.empty(5)
    for r in range(R):
        ds = D[r] / (n - 1)
        h = ds
        for c in range(K):
            k_share = ks[r, c]
            xf[0] = 0.0
            for j in range(n - 1):
                xf[j + 1] = xf[j] + 1.0 * (k_share * A_s[r, j + 1] + k_share * A_s[r, j]) * ds
            xb[n - 1] = 0.0
            for j in range(n - 2, -1, -1):
                xb[j] = xb[j + 1] + 1.0 * (k_share * A_s[r, j + 1] + k_share * A_s[r, j]) * ds
            for j in range(n):
                vf[j] = np.sqrt(xf[j])
                vb[j] = np.sqrt(xb[j])
            tf[0] = 0.0
            for j in range(n - 1):
                sf = vf[j + 1] + vf[j]
                tf[j + 1] = tf[j] + (2.0 * ds / sf if sf > 0 else 0.0)
            tb[n - 1] = 0.0
            for j in range(n - 2, -1, -1):
                sb = vb[j + 1] + vb[j]
                tb[j] = tb[j + 1] + (2.0 * ds / sb if sb > 0 else 0.0)
            lo = 0.0
            hi = V[r]
            for _ in range(bisections):
                mid = 0.5 * (lo + hi)
                _straight_profile(mid, xf, xb, vf, vb, tf, tb, g2[r], aj, jj, k_share, h, jerk_target, prof)
                cruise, window, s1, s2 = prof[1], prof[2], prof[3], prof[4]
                if (s2 >= s1) and (cruise >= window * (1.0 + margin) + margin_s):
                    lo = mid
                else:
                    hi = mid
            _straight_profile(lo, xf, xb, vf, vb, tf, tb, g2[r], aj, jj, k_share, h, jerk_target, prof)
            out_v[r, c] = lo
            out_total[r, c] = prof[0] if lo > 0 else np.inf
            out_s1[r, c] = prof[3]
            out_s2[r, c] = prof[4]


@njit(cache=True, nogil=True)
def _straight_profile(v, xf, xb, vf, vb, tf, tb, g2, aj, jj, k_share, h, jerk_target, out):
    """One profile of ``straight_search`` at cruise speed v: out = total, cruise, window, s1, s2."""
    n = len(xf)
    x = v * v
    # the counts of xf < x and xb < x, by bisection: xf rises, xb falls (sums of ramps >= 0)
    a, b = 0, n
    while a < b:
        m = (a + b) // 2
        if xf[m] < x:
            a = m + 1
        else:
            b = m
    below_f = a
    a, b = 0, n
    while a < b:
        m = (a + b) // 2
        if xb[m] < x:
            b = m
        else:
            a = m + 1
    below_b = n - a
    i = min(max(below_f - 1, 0), n - 2)
    f0, f1 = xf[i], xf[i + 1]
    s1 = (i + min(max((x - f0) / max(f1 - f0, 1e-300), 0.0), 1.0)) * h
    t_up = tf[i] + 2.0 * (s1 - i * h) / max(vf[i] + v, 1e-300)
    k = min(max(n - 1 - below_b + 1, 1), n - 1)
    b0, b1 = xb[k], xb[k - 1]
    s2 = (k - min(max((x - b0) / max(b1 - b0, 1e-300), 0.0), 1.0)) * h
    t_dn = tb[k] + 2.0 * (k * h - s2) / max(vb[k] + v, 1e-300)
    cruise = (s2 - s1) / max(v, 1e-300)
    window = -np.inf
    for j in range(len(aj)):
        c = max(max(max(g2[i, j], g2[i + 1, j]), g2[k, j]), g2[k - 1, j]) * x
        w = (k_share * aj[j] + c) / jj[j]
        if w > window:
            window = w
    window = window / jerk_target
    out[0] = t_up + cruise + t_dn + window
    out[1] = cruise
    out[2] = window
    out[3] = s1
    out[4] = s2


@njit(cache=True, inline="always")
def s_in(i, tau, knot_s, knot_sd, interval_sdd):
    """TOPP-RA's s tau seconds into interval i, held inside it (``ToppraPlan._locate``)."""
    return min(max(knot_s[i] + knot_sd[i] * tau + 0.5 * interval_sdd[i] * tau * tau, knot_s[i]), knot_s[i + 1])


@njit(cache=True, inline="always")
def tau_in(i, x, knot_t):
    """Time x as seconds into interval i, held inside it (``ToppraPlan._locate``)."""
    return min(max(x - knot_t[i], 0.0), knot_t[i + 1] - knot_t[i])


@njit(cache=True, inline="always")
def partial_row(i, h, knot_s, knot_sd, interval_sdd, interval_segment, geometry, ref, x_arc, w_arc):
    """The integral of P - ref over the first h seconds of TOPP-RA's interval i (3 coordinates):
    ``jerk.JerkLimitedPlan._partial_numpy``'s rule, in the same operations (the same bits): on a
    line in closed form (P = p0 + e1 (s - s0) with s quadratic in t), on an arc by 5-point
    Gauss-Legendre quadrature."""
    k = interval_segment[i]
    if geometry[0][k] == 0:
        p0, e1, s0 = geometry[2], geometry[3], geometry[1]
        si = h * (knot_s[i] - s0[k]) + h * h * (0.5 * knot_sd[i] + interval_sdd[i] * h / 6.0)
        return (h * (p0[k, 0] - ref[0]) + e1[k, 0] * si, h * (p0[k, 1] - ref[1]) + e1[k, 1] * si,
                h * (p0[k, 2] - ref[2]) + e1[k, 2] * si)
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    for g in range(len(x_arc)):
        q0, q1, q2 = point(s_in(i, 0.5 * h * (x_arc[g] + 1.0), knot_s, knot_sd, interval_sdd), k, geometry)
        a0 += w_arc[g] * (q0 - ref[0])
        a1 += w_arc[g] * (q1 - ref[1])
        a2 += w_arc[g] * (q2 - ref[2])
    return 0.5 * h * a0, 0.5 * h * a1, 0.5 * h * a2


@loop_kernel
def partial_integrals(ii, h, knot_s, knot_sd, interval_sdd, interval_segment, geometry, ref, x_arc, w_arc, out):
    """out[r] = ``partial_row`` of interval ii[r] over h[r] seconds, without the numpy form's
    (N, points, 3) temporaries."""
    for r in range(len(ii)):
        out[r, 0], out[r, 1], out[r, 2] = partial_row(ii[r], h[r], knot_s, knot_sd, interval_sdd, interval_segment,
                                                      geometry, ref, x_arc, w_arc)


@njit(cache=True, inline="always")
def search_right(x, sorted_values):
    """np.searchsorted(sorted_values, x, "right"), by bisection."""
    a, b = 0, len(sorted_values)
    while a < b:
        m = (a + b) >> 1
        if sorted_values[m] <= x:
            a = m + 1
        else:
            b = m
    return a


@njit(cache=True, inline="always")
def search_right_from(x, sorted_values, hint):
    """``search_right`` for values in order: stepping on from ``hint`` (the previous value's
    answer) when the answer is at most 8 further, else by bisection: the same index."""
    n = len(sorted_values)
    a = hint
    if a <= n and (a == 0 or sorted_values[a - 1] <= x):
        for _ in range(8):
            if a >= n or sorted_values[a] > x:
                return a
            a += 1
    return search_right(x, sorted_values)


@njit(cache=True, inline="always")
def interval_at(x, knot_t, n):
    """TOPP-RA's interval at time x: searchsorted(knot_t, x, "right") - 1, clipped to 0 .. n - 1."""
    return min(max(search_right(x, knot_t) - 1, 0), n - 1)


@njit(cache=True, inline="always")
def interval_from(x, knot_t, n, hint):
    """``interval_at`` for times in order: the last index whose knot is at or before x, found by
    stepping on from ``hint`` (the previous sample's) when it is at most 8 intervals on, else by
    bisection: the same index."""
    i = hint
    if knot_t[i] <= x:
        for _ in range(8):
            if i >= n - 1 or knot_t[i + 1] > x:
                return i
            i += 1
    return interval_at(x, knot_t, n)


@loop_kernel
def path_state(t, knot_t, knot_s, knot_sd, interval_sdd, interval_segment, s_out, seg_out, sd_out, u_out):
    """TOPP-RA's path state at times t: s, its segment, sdot and sddot, as ``plan.ToppraPlan.
    _locate`` gives them in numpy (the reference: the same operations in the same order, the same
    bits), point by point without its temporaries; ``path.evaluate_kernel.evaluate`` then gives
    P, P', P'' there (the width search's raw joint acceleration)."""
    n = len(interval_sdd)
    i = 0
    for r in range(len(t)):
        x = t[r]
        i = interval_from(x, knot_t, n, i)       # the samples come in time order, run by run
        tau = tau_in(i, x, knot_t)
        s_out[r] = s_in(i, tau, knot_s, knot_sd, interval_sdd)
        seg_out[r] = interval_segment[i]
        sd_out[r] = max(knot_sd[i] + interval_sdd[i] * tau, 0.0)
        u_out[r] = interval_sdd[i]


@njit(cache=True)
def run_sample_times(t0, delta, end, first, lo, out):
    """The width search's sample times lo .. lo + len(out) - 1 of runs laid end to end: run r's
    from index first[r], its k-th min(t0[r] + k delta[r], end[r]) (``jerk._run_accelerations``'
    numpy spelling, the same bits), without the run and sample index arrays."""
    r = 0
    while r + 1 < len(first) and first[r + 1] <= lo:
        r += 1
    for q in range(len(out)):
        while r + 1 < len(first) and first[r + 1] <= lo + q:
            r += 1
        out[q] = min(t0[r] + float(lo + q - first[r]) * delta[r], end[r])
    return out


@njit(cache=True)
def place_runs(a, first, count, at, ext):
    """ext[at[r] + k] = a[first[r] + k] for k < count[r]: ``jerk._batch_widths`` puts each run's
    accelerations between its zeros (a copy; numpy's spelling builds two index arrays of every
    sample first)."""
    for r in range(len(first)):
        for k in range(count[r]):
            for j in range(a.shape[1]):
                ext[at[r] + k, j] = a[first[r] + k, j]
    return ext


@njit(cache=True)
def _chord_distance(points, q, c, a, ab, ab_len2):
    """|points[q] - chord c| as ``jerk.ProgrammedPath.chord_distances`` computes it (the same bits)."""
    d0, d1, d2 = points[q, 0] - a[c, 0], points[q, 1] - a[c, 1], points[q, 2] - a[c, 2]
    t = min(max((d0 * ab[c, 0] + d1 * ab[c, 1] + d2 * ab[c, 2]) / ab_len2[c], 0.0), 1.0)
    x0 = points[q, 0] - (a[c, 0] + t * ab[c, 0])
    x1 = points[q, 1] - (a[c, 1] + t * ab[c, 1])
    x2 = points[q, 2] - (a[c, 2] + t * ab[c, 2])
    return np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)


@njit(cache=True)
def followed_chord_bound(points, start, follows, a, ab, ab_len2, reach, out):
    """out[q] = the distance from points[q] to the nearest chord a local search along the
    programmed polyline finds: from the chord where the point before it ended (``follows[q]``,
    the stream's next sample) or from ``start[q]``, on to the best chord within ``reach`` while
    that is nearer. Any chord's distance bounds the distance to the path from above; the stream
    moves along the path, so the search's start is near its end."""
    n = len(a)
    c = 0
    for q in range(len(points)):
        if not follows[q]:
            c = min(max(start[q], 0), n - 1)
        best = _chord_distance(points, q, c, a, ab, ab_len2)
        while True:
            nxt = c
            for cc in range(max(0, c - reach), min(n, c + reach + 1)):
                d = _chord_distance(points, q, cc, a, ab, ab_len2)
                if d < best:
                    best = d
                    nxt = cc
            if nxt == c:
                break
            c = nxt
        out[q] = best
    return out
