"""An upper bound on the top of the material left, per cell of a grid over the stock, at every
moment of the program: a screen that proves, in one vectorised lookup, that a sweep meets no
material, so that the exact check (manifold3d, ``timeline.Timeline``) runs only for the others.

The bound only ever errs upwards (more material than there is), so "clear" is a proof:

- at the start, the stock box's top over every cell (a mesh stock lies inside its box);
- a cut lowers a cell's bound to the highest the *true* cutter's lower surface can be over the
  whole cell, taken at one position of the cutter on the segment (any position bounds the
  lowest of them), and only where that cutter's flutes reach above the cell's bound there, so
  that the material between the two is gone. The simulated cut is the circumscribed polyhedron,
  which holds the true cutter: the real removal is at least this much;
- a sweep whose lowest point is at or above the bound of every cell under its box meets no
  material (at most touches it): ``clear``.

The field is kept as the history of each cell's lowerings, (cell, cut, new top), so a question
about any moment is answered by a binary search: the removal time of each cell's material
above a height is when its bound first went below it.
"""
from __future__ import annotations

import math

import numpy as np

from ..compiled import use_compiled
from ..machine import Tool

COMPILED_MIN_CANDIDATES = 2_000_000  # cells under the cuts' footprints from which the build runs compiled
#   (numba's start-up, 0.45 s, against numpy's 250 ns a cell: the 60k relief's 12 M cells 3.0 -> 0.3 s,
#   bear.nc's 3.1 M 1.2 -> 0.1 s)
MAX_CELLS = 2_000_000          # the grid goes coarser on big stocks (a coarser bound is still a bound)
CELLS_PER_RADIUS = 6           # cell size = the smallest cutter radius / this


def lower_surface_mm(tool: Tool, d: np.ndarray) -> np.ndarray:
    """Height above the tip of the true cutter's lower surface at radial distance ``d`` (mm);
    inf where the cutter, up to its flute length, does not reach that far out."""
    R = tool.diameter_mm / 2.0
    d = np.asarray(d, float)
    with np.errstate(invalid="ignore"):
        if tool.shape == "flat":
            h = np.where(d <= R, 0.0, np.inf)
        elif tool.shape == "ball":
            h = np.where(d <= R, R - np.sqrt(np.maximum(R * R - d * d, 0.0)), np.inf)
        elif tool.shape == "bull":
            rc = tool.corner_radius_mm
            e = d - (R - rc)
            h = np.where(e <= 0, 0.0, np.where(d <= R, rc - np.sqrt(np.maximum(rc * rc - e * e, 0.0)), np.inf))
        elif tool.shape in ("vee", "drill"):
            h = np.where(d <= R, d / math.tan(math.radians(tool.tip_angle_deg) / 2.0), np.inf)
        else:
            h = np.full(d.shape, np.inf)    # unknown shape: no removal is claimed
    return np.where(h <= tool.flute_length_mm, h, np.inf)


class MaterialTop:
    """The bound over time. ``paths``/``offsets``: each cut's tip path (the stock simulation's
    groups, in program order); ``tools``: the true tool of each cut; ``stock_box``: (6,).
    ``compiled`` (``compiled.use_compiled``): the build through ``material_top_kernel`` from
    ``COMPILED_MIN_CANDIDATES`` cells under the cuts' footprints, the numpy form the reference (the same records)."""

    def __init__(self, paths: np.ndarray, offsets: np.ndarray, tools: list, stock_box, compiled="auto"):
        sb = np.asarray(stock_box, float).reshape(6)
        self.box = sb
        radii = [t.diameter_mm / 2.0 for t in tools] or [1.0]
        size = sb[3:5] - sb[:2]
        cell = min(radii) / CELLS_PER_RADIUS
        if np.prod(np.ceil(size / cell)) > MAX_CELLS:
            cell = math.sqrt(np.prod(size) / MAX_CELLS) * 1.01
        self.cell = cell
        self.nx, self.ny = (int(v) for v in np.maximum(1, np.ceil(size / cell)))
        # the segments: each cut's path, point to point (a cut's hull holds each of its segments' sweeps)
        offsets = np.asarray(offsets, np.int64)
        G = len(offsets) - 1
        first = np.arange(max(int(offsets[-1]) - 1, 0))
        first = first[~np.isin(first + 1, offsets[1:-1])]       # no segment from one cut to the next
        cut_of = np.searchsorted(offsets, first, side="right") - 1
        a, b = paths[first], paths[first + 1]
        self._tools = list({id(t): t for t in tools}.values())
        tool_index = {id(t): i for i, t in enumerate(self._tools)}
        seg_tool = np.array([tool_index[id(tools[g])] for g in cut_of.tolist()], dtype=np.int64)
        top = np.full(self.nx * self.ny, sb[5])
        cells, cuts, tops = [], [], []
        # in batches of segments, in program order: each batch's candidates against the bound
        # before it (an older bound is higher: the flute condition only gets stricter)
        lower = self._lower_numpy
        if len(cut_of) and use_compiled(compiled, self._candidate_count(a, b, seg_tool), COMPILED_MIN_CANDIDATES,
                                        f"{__package__}.material_top_kernel"):
            lower = self._kernel_lowering(top)     # the same records, in segment order
        start = 0
        while start < len(cut_of):
            stop = self._batch_end(a, b, seg_tool, start)
            for found, rec in zip((cells, cuts, tops), lower(a[start:stop], b[start:stop], seg_tool[start:stop],
                                                             cut_of[start:stop], top)):
                found.append(rec)
            start = stop
        cells = np.concatenate(cells) if cells else np.zeros(0, np.int64)
        cuts = np.concatenate(cuts) if cuts else np.zeros(0, np.int64)
        tops = np.concatenate(tops) if tops else np.zeros(0)
        order = np.lexsort((cuts, cells))
        self._stride = G + 1                            # > every cut index
        self._key = cells[order] * self._stride + cuts[order]
        self._top = tops[order]

    def _candidate_count(self, a, b, seg_tool) -> int:
        """The cells under every segment's footprint box: the numpy build's work."""
        _, _, ni, nj = self._footprints(a, b, seg_tool)
        return int(np.sum(ni * nj))

    def _lower_numpy(self, a, b, seg_tool, cut_of, top):
        """One batch of segments (cut ``cut_of`` each) lowering the bound ``top`` (in place):
        its candidates against the bound before it; a candidate lowers its cell if it is below
        every earlier one of the batch in that cell. The records (cells, cuts, new tops)."""
        c_cell, c_seg, c_top = self._candidates(a, b, seg_tool, top)
        keep = c_top < top[c_cell]
        c_cell, c_seg, c_top = c_cell[keep], c_seg[keep], c_top[keep]
        if not len(c_top):
            return c_cell, cut_of[c_seg], c_top
        order = np.lexsort((c_seg, c_cell))
        c_cell, c_seg, c_top = c_cell[order], c_seg[order], c_top[order]
        rank = np.empty(len(c_top), np.int64)
        rank[np.argsort(c_top, kind="stable")] = np.arange(len(c_top))
        n = len(c_top) + 1
        running = np.minimum.accumulate(rank - c_cell * n) + c_cell * n   # per-cell running min
        prev = np.r_[np.iinfo(np.int64).max, running[:-1]]
        record = (np.r_[True, c_cell[1:] != c_cell[:-1]]) | (rank < prev)
        np.minimum.at(top, c_cell, c_top)
        return c_cell[record], cut_of[c_seg[record]], c_top[record]

    def _kernel_lowering(self, top):
        """``_lower_numpy`` through ``material_top_kernel.lower_batch``: each segment's footprint
        cells in turn, no candidate arrays (the numpy form's 2 M a batch)."""
        from . import material_top_kernel as kernel     # numba loads on first use
        shapes = {"flat": kernel.FLAT, "ball": kernel.BALL, "bull": kernel.BULL, "vee": kernel.VEE,
                  "drill": kernel.VEE}
        shape = np.array([shapes.get(t.shape, kernel.OTHER) for t in self._tools], np.int64)
        radius = np.array([t.diameter_mm / 2.0 for t in self._tools])
        corner = np.array([float(t.corner_radius_mm or 0.0) if t.shape == "bull" else 0.0 for t in self._tools])
        tan_half = np.array([math.tan(math.radians(t.tip_angle_deg) / 2.0) if t.shape in ("vee", "drill") else 1.0
                             for t in self._tools])
        flute = np.array([float(t.flute_length_mm) for t in self._tools])
        running = top.copy()          # the bound as the batch lowers it; ``top`` its start

        def lower(a, b, seg_tool, cut_of, top):
            i0, j0, ni, nj = self._footprints(a, b, seg_tool)
            cap = int(np.sum(ni * nj))
            out_cell, out_cut, out_top = np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap)
            n = kernel.lower_batch(np.ascontiguousarray(a, float), np.ascontiguousarray(b, float),
                                   np.ascontiguousarray(seg_tool, np.int64), np.ascontiguousarray(cut_of, np.int64),
                                   i0, j0, ni, nj, float(self.box[0]), float(self.box[1]), float(self.cell),
                                   self.ny, self.cell * math.sqrt(0.5), shape, radius, corner, tan_half, flute,
                                   top, running, out_cell, out_cut, out_top)
            np.copyto(top, running)
            return out_cell[:n], out_cut[:n], out_top[:n]
        return lower

    def _rect(self, lo_xy, hi_xy):
        """Cell index ranges (i0, i1, j0, j1), inclusive, of the boxes [lo_xy, hi_xy] (N, 2)."""
        sb, c = self.box, self.cell
        i0 = np.maximum(0, np.floor((lo_xy[:, 0] - sb[0]) / c)).astype(np.int64)
        i1 = np.minimum(self.nx - 1, np.floor((hi_xy[:, 0] - sb[0]) / c)).astype(np.int64)
        j0 = np.maximum(0, np.floor((lo_xy[:, 1] - sb[1]) / c)).astype(np.int64)
        j1 = np.minimum(self.ny - 1, np.floor((hi_xy[:, 1] - sb[1]) / c)).astype(np.int64)
        return i0, i1, j0, j1

    def _footprints(self, a, b, seg_tool):
        r = np.array([t.diameter_mm / 2.0 for t in self._tools])[seg_tool]
        lo = np.minimum(a, b)[:, :2] - r[:, None]
        hi = np.maximum(a, b)[:, :2] + r[:, None]
        i0, i1, j0, j1 = self._rect(lo, hi)
        return i0, j0, np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)

    BATCH_CANDIDATES = 2_000_000

    def _batch_end(self, a, b, seg_tool, start):
        step = 4096
        while True:
            stop = min(len(a), start + step)
            _, _, ni, nj = self._footprints(a[start:stop], b[start:stop], seg_tool[start:stop])
            total = np.cumsum(ni * nj)
            if stop == len(a) or total[-1] > self.BATCH_CANDIDATES or step > 1 << 20:
                if total[-1] > self.BATCH_CANDIDATES:
                    stop = start + max(1, int(np.searchsorted(total, self.BATCH_CANDIDATES)))
                return stop
            step *= 4

    def _candidates(self, a, b, seg_tool, top):
        """(cell, segment, bound) for every cell in each segment's footprint box where the
        segment's true cutter lowers the bound (``_bound``)."""
        i0, j0, ni, nj = self._footprints(a, b, seg_tool)
        count = ni * nj
        seg = np.repeat(np.arange(len(a)), count)
        local = np.arange(len(seg)) - np.repeat(np.cumsum(count) - count, count)
        ii = i0[seg] + local // nj[seg]
        jj = j0[seg] + local % nj[seg]
        cell = ii * self.ny + jj
        cx = self.box[0] + (ii + 0.5) * self.cell
        cy = self.box[1] + (jj + 0.5) * self.cell
        bound = np.full(len(seg), np.inf)
        for t, tool in enumerate(self._tools):
            sel = np.flatnonzero(seg_tool[seg] == t)
            if len(sel):
                s = seg[sel]
                bound[sel] = self._bound(a[s], b[s], cx[sel], cy[sel], self.cell * math.sqrt(0.5), tool,
                                         top[cell[sel]])
        ok = np.isfinite(bound)
        return cell[ok], seg[ok], bound[ok]

    def _cells_in(self, lo_xy, hi_xy):
        """Flat indices of the cells meeting the box [lo_xy, hi_xy], or None."""
        i0, i1, j0, j1 = (int(v[0]) for v in self._rect(np.asarray(lo_xy, float)[None, :2],
                                                       np.asarray(hi_xy, float)[None, :2]))
        if i1 < i0 or j1 < j0:
            return None
        return (np.arange(i0, i1 + 1)[:, None] * self.ny + np.arange(j0, j1 + 1)[None, :]).ravel()

    @staticmethod
    def _bound(a, b, cx, cy, half_diag, tool, top_now):
        """Per cell: the highest the true cutter's lower surface can be over the cell with the
        cutter at the point of its segment nearest to the cell's centre (the lower end of a
        vertical one); inf where the cutter there does not cover the whole cell or its flutes do
        not reach the cell's bound."""
        d = b - a
        L2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        moving = L2 > 1e-18
        s = np.where(moving, ((cx - a[:, 0]) * d[:, 0] + (cy - a[:, 1]) * d[:, 1]) / np.where(moving, L2, 1.0),
                     np.where(a[:, 2] <= b[:, 2], 0.0, 1.0))
        s = np.clip(s, 0.0, 1.0)
        px, py, pz = a[:, 0] + s * d[:, 0], a[:, 1] + s * d[:, 1], a[:, 2] + s * d[:, 2]
        dist = np.sqrt((cx - px) ** 2 + (cy - py) ** 2) + half_diag      # to the cell's farthest point
        return np.where(pz + tool.flute_length_mm >= top_now, pz + lower_surface_mm(tool, dist), np.inf)

    def top_before(self, idx: np.ndarray, cut) -> np.ndarray:
        """The bound over the cells ``idx`` before cut ``cut`` (after the cuts 0..cut-1; one cut
        for all, or one per cell)."""
        key = idx.astype(np.int64) * self._stride + np.asarray(cut, np.int64)
        pos = np.searchsorted(self._key, key, side="left") - 1
        ok = pos >= 0
        pos = np.maximum(pos, 0)
        same = ok & (self._key[pos] // self._stride == idx) if len(self._key) else np.zeros(len(idx), bool)
        return np.where(same, self._top[pos] if len(self._top) else 0.0, self.box[5])

    def clear(self, lo, hi, before_cut: int) -> bool:
        """The box [lo, hi] (a sweep's) holds no material before cut ``before_cut``: its bottom is
        at or above the bound over every cell under it (or it is beside the stock)."""
        return bool(self.clear_many(np.asarray(lo, float)[None], np.asarray(hi, float)[None],
                                    np.array([before_cut]))[0])

    def clear_many(self, lo: np.ndarray, hi: np.ndarray, before_cut: np.ndarray) -> np.ndarray:
        """``clear`` for many boxes (Q, 3) at once, each before its own cut (Q,)."""
        return lo[:, 2] >= self.highest_before(lo, hi, before_cut)

    def highest_before(self, lo: np.ndarray, hi: np.ndarray, before_cut: np.ndarray) -> np.ndarray:
        """Per box (Q, 3): the highest the material can reach under it before its cut (Q,); -inf
        for a box beside the stock."""
        i0, i1, j0, j1 = self._rect(lo[:, :2], hi[:, :2])
        ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
        count = ni * nj
        highest = np.full(len(lo), -np.inf)
        if not count.sum():
            return highest
        q = np.repeat(np.arange(len(lo)), count)
        local = np.arange(len(q)) - np.repeat(np.cumsum(count) - count, count)
        idx = (i0[q] + local // nj[q]) * self.ny + j0[q] + local % nj[q]
        np.maximum.at(highest, q, self.top_before(idx, np.asarray(before_cut)[q]))
        return highest
