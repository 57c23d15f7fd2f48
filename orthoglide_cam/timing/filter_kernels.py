"""The jerk filter's hot loops, compiled (numba); ``jerk.py`` keeps each one's numpy form as the
reference the tests compare them with (tests/test_jerk_planner.py)."""
from __future__ import annotations

from numba import njit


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
