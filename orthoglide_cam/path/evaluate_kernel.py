"""The tool path's evaluation, compiled (numba): ``ToolPath.evaluate``'s P, P', P'' on lines, arcs
and helices (``point``: P alone, what the stream's kernels and the filter's integrals take), the
numpy form its reference (the same operations in the same order: the same bits, tested in
tests/test_toolpath.py). TOPP-RA's windows evaluate every gridpoint with it. The kernels take the
tool path's arrays as ``ToolPath.geometry`` gives them."""
from __future__ import annotations

import numpy as np
from numba import njit

from .. import compiled  # noqa: F401  (keys numba's cache by the kernels' sources)


@njit(cache=True)
def evaluate(s, seg, kind, s0, p0, e1, e2, nn, r0, dr, sweep, rise, P, dP, ddP):
    """P, dP/ds, d2P/ds2 (3 coordinates) at arc lengths s on segments seg."""
    for r in range(len(s)):
        k = seg[r]
        sigma = s[r] - s0[k]
        if kind[k] == 0:
            for c in range(3):
                P[r, c] = e1[k, c] * sigma + p0[k, c]
                dP[r, c] = e1[k, c]
                ddP[r, c] = 0.0
        else:
            Th = sweep[k]
            kk = Th / (s0[k + 1] - s0[k])
            th = sigma * kk
            drr = dr[k] / Th
            rad = r0[k] + drr * th
            co, sn = np.cos(th), np.sin(th)
            hr = rise[k] / Th
            for c in range(3):
                radial = co * e1[k, c] + sn * e2[k, c]
                tang = co * e2[k, c] - sn * e1[k, c]
                P[r, c] = p0[k, c] + rad * radial + (hr * th) * nn[k, c]
                dP[r, c] = kk * (drr * radial + rad * tang + hr * nn[k, c])
                ddP[r, c] = (kk * kk) * (2 * drr * tang - rad * radial)


@njit(cache=True, inline="always")
def point(s, k, geometry):
    """P (x, y, z) at arc length s on segment k: ``evaluate``'s P (``ToolPath.position``'s)."""
    kind, s0, p0, e1, e2, nn, r0, dr, sweep, rise = geometry
    sigma = s - s0[k]
    if kind[k] == 0:
        return (e1[k, 0] * sigma + p0[k, 0], e1[k, 1] * sigma + p0[k, 1], e1[k, 2] * sigma + p0[k, 2])
    Th = sweep[k]
    th = sigma * (Th / (s0[k + 1] - s0[k]))
    rad = r0[k] + (dr[k] / Th) * th
    co, sn = np.cos(th), np.sin(th)
    h = (rise[k] / Th) * th
    return (p0[k, 0] + rad * (co * e1[k, 0] + sn * e2[k, 0]) + h * nn[k, 0],
            p0[k, 1] + rad * (co * e1[k, 1] + sn * e2[k, 1]) + h * nn[k, 1],
            p0[k, 2] + rad * (co * e1[k, 2] + sn * e2[k, 2]) + h * nn[k, 2])
