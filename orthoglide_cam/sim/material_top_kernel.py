"""The material-top screen's build, compiled (numba): one batch of segments lowering the cells of
their footprints, as ``MaterialTop._candidates`` and the record step after it do in numpy (the
reference: the same operations in the same order, the same bits; tests/test_material_top.py).
numpy builds each batch's candidates as arrays (2 M at a time: 3 s on the 60k relief); here each
segment's cells are visited in turn, nothing is held but the lowerings recorded."""
from __future__ import annotations

import math

from ..compiled import loop_kernel

FLAT, BALL, BULL, VEE, OTHER = 0, 1, 2, 3, 4     # the tool shapes ``lower_surface_mm`` knows


@loop_kernel
def _lower_surface(shape, R, rc, tan_half, flute, d):
    """``material_top.lower_surface_mm`` at one distance (its formulas, in its order)."""
    if shape == FLAT:
        h = 0.0 if d <= R else math.inf
    elif shape == BALL:
        h = R - math.sqrt(max(R * R - d * d, 0.0)) if d <= R else math.inf
    elif shape == BULL:
        e = d - (R - rc)
        if e <= 0:
            h = 0.0
        elif d <= R:
            h = rc - math.sqrt(max(rc * rc - e * e, 0.0))
        else:
            h = math.inf
    elif shape == VEE:
        h = d / tan_half if d <= R else math.inf
    else:
        h = math.inf
    return h if h <= flute else math.inf


@loop_kernel
def lower_batch(a, b, seg_tool, first_cut, i0, j0, ni, nj, box0, box1, cell, ny, half_diag,
                shape, radius, corner, tan_half, flute, top, running, out_cell, out_cut, out_top):
    """Segments a[k] -> b[k] of one batch (their footprints' first cells i0, j0 and sizes ni, nj,
    ``_footprints``), cut ``first_cut[k]`` each: every cell of a footprint where the segment's
    true cutter lowers the bound below ``top`` (the bound before the batch, which the flute
    condition reads too) and below every earlier lowering of that cell in the batch
    (``running``, equal to ``top`` on entry) is recorded (cell, cut, new top), in segment order.
    ``running`` is the bound after the batch on return. Returns the count recorded."""
    n = 0
    for k in range(len(a)):
        t = seg_tool[k]
        ax, ay, az = a[k, 0], a[k, 1], a[k, 2]
        dx, dy, dz = b[k, 0] - ax, b[k, 1] - ay, b[k, 2] - az
        L2 = dx * dx + dy * dy
        moving = L2 > 1e-18
        for li in range(ni[k]):
            ii = i0[k] + li
            cx = box0 + (ii + 0.5) * cell
            for lj in range(nj[k]):
                jj = j0[k] + lj
                c = ii * ny + jj
                cy = box1 + (jj + 0.5) * cell
                if moving:
                    s = ((cx - ax) * dx + (cy - ay) * dy) / L2
                else:
                    s = 0.0 if az <= b[k, 2] else 1.0
                s = min(max(s, 0.0), 1.0)
                px, py, pz = ax + s * dx, ay + s * dy, az + s * dz
                dist = math.sqrt((cx - px) ** 2 + (cy - py) ** 2) + half_diag
                if not pz + flute[t] >= top[c]:
                    continue
                bound = pz + _lower_surface(shape[t], radius[t], corner[t], tan_half[t], flute[t], dist)
                if bound < top[c] and bound < running[c]:
                    running[c] = bound
                    out_cell[n] = c
                    out_cut[n] = first_cut[k]
                    out_top[n] = bound
                    n += 1
    return n
