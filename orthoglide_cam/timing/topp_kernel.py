"""TOPP-RA's two passes for this product's constraints, compiled (numba).

toppra (``TOPPRA(..., solver_wrapper="seidel")``) spends nearly all of a plan in a Python loop per
gridpoint around a small LP in two variables (u = sddot, x = sdot^2): the backward pass computes
the controllable sets K_i, the forward pass the greatest controllable x_{i+1}. Every constraint
this product sets is linear in (u, x) at a gridpoint, so the LPs are all the same shape: rows
a u + b x + c <= 0 and bounds on x. This module is a line-by-line port of toppra 0.6's seidel
solver wrapper (``cy_seidel_solverwrapper.pyx``: the 1-D and 2-D LPs with their warm starts and
tolerances) and of ``ReachabilityAlgorithm.compute_parameterization`` (controllable sets, forward
pass with its retries), so the same instance gives the same profile: tests/test_topp_kernel.py
compares it with toppra itself on corpus paths. toppra stays the reference and the general solver
(``plan.plan(solver="toppra")``).

The rows are toppra's own: ``stage_rows`` builds them from the same per-gridpoint coefficients
as the ``OneSidedAccelerationConstraint`` and ``PathSpeedConstraint`` classes in ``plan.py``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .. import compiled  # noqa: F401  (keys numba's cache by the kernels' sources)

# toppra's constants, by the names its sources use
SEIDEL_TINY = 1e-10         # cy_seidel_solverwrapper.pyx: TINY
SEIDEL_SMALL = 1e-8         # ... SMALL
VAR_MIN = -100000000.0      # ... bounds on u and x inside the seidel LPs
VAR_MAX = 100000000.0
LP_INF = 10000000000.0      # ... the 1-D subproblems' own bounds
TINY = 1e-8                 # toppra/constants.py: TINY (the forward pass's shave)
SMALL = 1e-5                # ... SMALL (the start speed's controllability slack)
MAX_TRIES = 10              # ... MAX_TRIES


@njit(cache=True)
def _lp1d(v0, nrows, a, b, low, high):
    """max v0 * x s.t. a x + b <= 0, low <= x <= high: (feasible, x, active row)."""
    cur_min, act_min = low, -1
    cur_max, act_max = high, -2
    for i in range(nrows):
        if a[i] > SEIDEL_TINY:
            cur_x = -b[i] / a[i]
            if cur_x < cur_max:
                cur_max, act_max = cur_x, i
        elif a[i] < -SEIDEL_TINY:
            cur_x = -b[i] / a[i]
            if cur_x > cur_min:
                cur_min, act_min = cur_x, i
    if cur_min > cur_max:
        return False, 0.0, 0
    if abs(v0) < SEIDEL_TINY or v0 < 0:
        return True, cur_min, act_min
    return True, cur_max, act_max


@njit(cache=True)
def _lp2d(v0, v1, a, b, c, low0, low1, high0, high1, active, index_map, a_1d, b_1d, out):
    """max v . (u, x) s.t. a u + b x + c <= 0, low <= (u, x) <= high, warm-started from the two
    rows in ``active`` (updated in place on success). Writes (u, x) to ``out``; False if
    infeasible. toppra's ``cy_solve_lp2d``, statement for statement."""
    nrows = len(a)
    cur0 = high0 if v0 > SEIDEL_TINY else low0
    act0 = -2 if v0 > SEIDEL_TINY else -1
    cur1 = high1 if v1 > SEIDEL_TINY else low1
    act1 = -4 if v1 > SEIDEL_TINY else -3
    if low0 > high0 or low1 > high1:
        return False
    if 0 <= active[0] < nrows and 0 <= active[1] < nrows and active[0] != active[1]:
        index_map[0] = active[1]
        index_map[1] = active[0]
        cur_row = 2
        for i in range(nrows):
            if i != active[0] and i != active[1]:
                index_map[cur_row] = i
                cur_row += 1
    else:
        for i in range(nrows):
            index_map[i] = i
    for k in range(nrows):
        i = index_map[k]
        if a[i] * cur0 + b[i] * cur1 + c[i] < SEIDEL_TINY:
            continue
        act0 = i
        n2 = a[i] * a[i] + b[i] * b[i]
        zp0 = -a[i] * c[i] / n2
        zp1 = -b[i] * c[i] / n2
        dt0, dt1 = -b[i], a[i]
        v1d = dt0 * v0 + dt1 * v1
        nrows_1d = 4 + k
        for j in range(nrows_1d):
            if j == k:
                aj, bj, cj = -1.0, 0.0, low0
            elif j == k + 1:
                aj, bj, cj = 1.0, 0.0, -high0
            elif j == k + 2:
                aj, bj, cj = 0.0, -1.0, low1
            elif j == k + 3:
                aj, bj, cj = 0.0, 1.0, -high1
            else:
                m = index_map[j]
                aj, bj, cj = a[m], b[m], c[m]
            denom = dt0 * aj + dt1 * bj
            if denom > SEIDEL_TINY:
                a_1d[j] = 1.0
                b_1d[j] = (cj + zp1 * bj + zp0 * aj) / denom
            elif denom < -SEIDEL_TINY:
                a_1d[j] = -1.0
                b_1d[j] = -(cj + zp1 * bj + zp0 * aj) / denom
            else:
                if cj + zp1 * bj + zp0 * aj > SEIDEL_SMALL:
                    return False
                a_1d[j] = 0.0
                b_1d[j] = -1.0
        ok, t, act = _lp1d(v1d, nrows_1d, a_1d, b_1d, -LP_INF, LP_INF)
        if not ok:
            return False
        cur0 = zp0 + t * dt0
        cur1 = zp1 + t * dt1
        if act < 0:
            return False      # a 1-D subproblem's own bound is active: toppra calls it a failure
        elif act < k:
            act1 = index_map[act]
        elif act == k:
            act1 = -1
        elif act == k + 1:
            act1 = -2
        elif act == k + 2:
            act1 = -3
        elif act == k + 3:
            act1 = -4
        else:
            return False
    out[0] = cur0
    out[1] = cur1
    active[0] = act0
    active[1] = act1
    return True


@njit(cache=True)
def solve(a_arr, b_arr, c_arr, x_low, x_high, deltas, sd_start, sd_end):
    """toppra's ``compute_parameterization(sd_start, sd_end)`` on rows (N+1, nC) whose first two
    columns are free (the next stage's controllable set goes there), x bounds (N+1,) and the grid
    steps (N,). Returns (sd (N+1,) or NaN-filled on failure, K (N+1, 2))."""
    N = len(deltas)
    nC = a_arr.shape[1]
    index_map = np.zeros(nC, np.int64)
    a_1d = np.zeros(nC + 4)
    b_1d = np.zeros(nC + 4)
    bx_c = np.zeros(nC)
    up = np.zeros(2, np.int64)          # warm starts of the "upper" and "lower" solvers
    down = np.zeros(2, np.int64)
    out = np.zeros(2)
    K = np.zeros((N + 1, 2))
    sd = np.full(N + 1, np.nan)
    K[N, 0] = sd_end * sd_end
    K[N, 1] = sd_end * sd_end
    # ---- backward: the controllable sets
    for i in range(N - 1, -1, -1):
        a, b, c = a_arr[i], b_arr[i], c_arr[i]
        a[0], b[0], c[0] = -2.0 * deltas[i], -1.0, K[i + 1, 0]
        a[1], b[1], c[1] = 2.0 * deltas[i], 1.0, -K[i + 1, 1]
        # x_upper: min (1e-9 u - x), the "lower" solver; x_lower: min (-1e-9 u + x), the "upper"
        if not _lp2d(-1e-9, 1.0, a, b, c, VAR_MIN, x_low[i], VAR_MAX, x_high[i], down, index_map,
                     a_1d, b_1d, out):
            K[i, 0] = np.nan
            K[i, 1] = np.nan
            return sd, K
        hi = out[1]
        if not _lp2d(1e-9, -1.0, a, b, c, VAR_MIN, x_low[i], VAR_MAX, x_high[i], up, index_map,
                     a_1d, b_1d, out):
            K[i, 0] = np.nan
            return sd, K
        K[i, 0] = 0.0 if out[1] < 0 else out[1]
        K[i, 1] = hi
    # ---- forward: the greatest controllable x at each next stage
    xs = np.zeros(N + 1)
    x0 = sd_start * sd_start
    if x0 + SMALL < K[0, 0] or K[0, 1] + SMALL < x0:
        return sd, K
    xs[0] = x0
    tries = 0
    i = 0
    while i < N:
        a, b, c = a_arr[i], b_arr[i], c_arr[i]
        a[0], b[0], c[0] = -2.0 * deltas[i], -1.0, K[i + 1, 0]
        a[1], b[1], c[1] = 2.0 * deltas[i], 1.0, -K[i + 1, 1]
        for r in range(nC):
            bx_c[r] = b[r] * xs[i] + c[r]
        ok, u, act = _lp1d(2.0 * deltas[i], nC, a, bx_c, VAR_MIN, VAR_MAX)
        if not ok:
            if tries < MAX_TRIES:
                xs[i] = max(xs[i] - TINY, 0.999 * xs[i])
                tries += 1
                continue
            return sd, K
        down[0] = act
        tries = 0
        x_next = xs[i] + 2.0 * deltas[i] * u
        x_next = max(x_next - TINY, 0.9999 * x_next)
        xs[i + 1] = min(K[i + 1, 1], max(K[i + 1, 0], x_next))
        i += 1
    for i in range(N + 1):
        sd[i] = np.sqrt(xs[i])
    return sd, K


@njit(cache=True)
def solve_stretches(a_arr, b_arr, c_arr, x_low, x_high, deltas, first, last):
    """``solve`` from rest to rest on each stretch first[k]..last[k] of rows built for several
    stretches at once (``deltas[i]`` the step after gridpoint i; the steps between stretches are
    not read). Returns (sd (N+1,), NaN on a stretch that failed, ok (K,)); sd is clipped at 0 as
    ``plan._solve`` does."""
    sd_all = np.full(len(x_low), np.nan)
    ok = np.zeros(len(first), np.bool_)
    for k in range(len(first)):
        i0, i1 = first[k], last[k]
        sd, _ = solve(a_arr[i0:i1 + 1], b_arr[i0:i1 + 1], c_arr[i0:i1 + 1], x_low[i0:i1 + 1],
                      x_high[i0:i1 + 1], deltas[i0:i1], 0.0, 0.0)
        good = True
        for i in range(i1 - i0 + 1):
            if not np.isfinite(sd[i]):
                good = False
        if good:
            for i in range(i1 - i0 + 1):
                sd_all[i0 + i] = max(sd[i], 0.0)
        ok[k] = good
    return sd_all, ok


def stage_rows(constraints, path, gridpoints):
    """The seidel wrapper's rows for toppra constraint objects, assembled as
    ``seidelWrapper.__init__`` does (same products, same order): (a, b, c) of shape (N+1, 2 +
    rows), the first two columns left for the next stage's controllable set, and the bounds on x
    (low, high) per gridpoint."""
    G = len(gridpoints)
    a_cols, b_cols, c_cols = [np.zeros((G, 2))], [np.zeros((G, 2))], [np.zeros((G, 2))]
    x_low, x_high = np.full(G, VAR_MIN), np.full(G, VAR_MAX)
    for con in constraints:
        a, b, c, F, h, u_bound, x_bound = con.compute_constraint_params(path, gridpoints)
        if u_bound is not None or (a is not None and not con.identical):
            raise NotImplementedError("the compiled TOPP-RA takes identical linear constraints only")
        if a is not None:
            a_cols.append(a.dot(F.T))
            b_cols.append(b.dot(F.T))
            c_cols.append(c.dot(F.T) - h)
        if x_bound is not None:
            x_low = np.where(x_low > x_bound[:, 0], x_low, x_bound[:, 0])     # toppra's dbl_max
            x_high = np.where(x_high < x_bound[:, 1], x_high, x_bound[:, 1])  # ... dbl_min
    return (np.ascontiguousarray(np.concatenate(a_cols, axis=1)),
            np.ascontiguousarray(np.concatenate(b_cols, axis=1)),
            np.ascontiguousarray(np.concatenate(c_cols, axis=1)), x_low, x_high)


@njit(cache=True, error_model="numpy")
def speed_bounds(drho, dP, v, feed, xj, xf):
    """``plan._x_upper`` on a 3-coordinate path, point by point (the same bits): xj the least
    (v_j / |rho_j'|)^2 over the joints, xf (F / |P'|)^2 (inf on rapids, IEEE division)."""
    for r in range(drho.shape[0]):
        m = 0.0
        for j in range(drho.shape[1]):
            q = v[j] / max(abs(drho[r, j]), 1e-300)
            q = q * q
            if j == 0 or q < m:
                m = q
        xj[r] = m
        n = np.sqrt(dP[r, 0] * dP[r, 0] + dP[r, 1] * dP[r, 1] + dP[r, 2] * dP[r, 2])
        f = feed[r] / n
        xf[r] = f * f
