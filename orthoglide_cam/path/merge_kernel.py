"""G64 Q's greedy merge of collinear feeds, compiled (numba): ``toolpath._merge_runs_numpy`` is
the same loop in numpy, the reference the tests compare it with, with the same arithmetic in the
same order (sums of products written out, no BLAS), so the runs are the same bit for bit."""
from __future__ import annotations

import numpy as np
from numba import njit

from .. import compiled  # noqa: F401  (keys numba's cache by the kernels' sources)


@njit(cache=True)
def merge_runs(start, end, q, mergeable, joins, max_points, zero_length2, t_slack):
    """Each run's first and last row: from a mergeable row i, the run grows to row j + 1 while
    that joins, it holds fewer than ``max_points`` rows, the chord a = start[i] -> end[j + 1] is
    not shorter than sqrt(zero_length2), and every end[i .. j] lies within q[i] of the chord,
    in order along it and between its ends (to ``t_slack`` of its length)."""
    n = len(start)
    first = np.empty(n, np.int64)
    last = np.empty(n, np.int64)
    k = 0
    i = 0
    while i < n:
        j = i
        if mergeable[i]:
            a0, a1, a2 = start[i, 0], start[i, 1], start[i, 2]
            q2 = q[i] * q[i]
            while j + 1 < n and joins[j + 1] and j + 1 - i < max_points:
                d0, d1, d2 = end[j + 1, 0] - a0, end[j + 1, 1] - a1, end[j + 1, 2] - a2
                L2 = d0 * d0 + d1 * d1 + d2 * d2
                if L2 < zero_length2:
                    break
                ok = True
                t_prev = 0.0
                for m in range(i, j + 1):
                    r0, r1, r2 = end[m, 0] - a0, end[m, 1] - a1, end[m, 2] - a2
                    t = (r0 * d0 + r1 * d1 + r2 * d2) / L2
                    e0, e1, e2 = r0 - t * d0, r1 - t * d1, r2 - t * d2
                    if (e0 * e0 + e1 * e1 + e2 * e2 > q2 or (m > i and t - t_prev < -t_slack)
                            or t < -t_slack or t > 1.0 + t_slack):
                        ok = False
                        break
                    t_prev = t
                if not ok:
                    break
                j += 1
        first[k] = i
        last[k] = j
        k += 1
        i = j + 1
    return first[:k], last[:k]
