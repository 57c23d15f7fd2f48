"""The cuts in program order, for the moment checks' question "is there material here at this
moment": the stock minus the cuts made *before* a sweep, only where its bounding box meets them,
the latest first, and a sweep cleared as soon as they leave no more than the contact threshold in
it (``Timeline.material_met``). Two screens answer without a boolean: the material-top bound
(``material_top``) and a retract straight up from the cut just made (``retracts_inside_previous``
and ``within_top_section``: its sweep is inside what that cut removed).
"""
from __future__ import annotations

import numpy as np

from .material_top import MaterialTop
from .solids import hull_of
from .stock import Stock


def within_top_section(points: np.ndarray) -> bool:
    """Every point of the polyhedron lies, seen from above, inside its top face (the highest
    points' polygon): then its horizontal sections never shrink upwards (the section at any
    height holds every lower one, by convexity), so the tool moved straight up from p sweeps,
    up to its top, nothing outside the tool at p."""
    z = points[:, 2]
    top = points[z >= z.max() - 1e-12, :2]
    if len(top) < 3:
        return False
    c = top.mean(axis=0)
    ring = top[np.argsort(np.arctan2(top[:, 1] - c[1], top[:, 0] - c[0]))]
    edge = np.roll(ring, -1, axis=0) - ring
    rel = points[:, None, :2] - ring[None, :, :]
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    return bool(np.all(cross >= -1e-12))


def retracts_inside_previous(paths, offsets, group_tool, solids, stock_top: float) -> np.ndarray:
    """Per group: it is one straight move up from where the group before it ended, with the same
    tool, whose cutter's sections never shrink upwards (``within_top_section``) and whose flutes
    reach the stock top from the start. In the stock, its cutter sweep is then inside the tool
    at that start, which the group before has already cut: it meets no material and removes none.
    (The material-top screen cannot see this: the retract's bottom is the cut's own.)"""
    G = len(offsets) - 1
    out = np.zeros(G, dtype=bool)
    if G < 2:
        return out
    grows = {t: within_top_section(sol.cutter_points) for t, sol in solids.items()}
    n_pts = np.diff(offsets)
    a, b = paths[offsets[:-1]], paths[offsets[:-1] + 1]
    prev_end = paths[offsets[:-1] - 1]
    reach = np.array([solids[int(t)].reach_mm for t in group_tool])
    out[1:] = ((n_pts[1:] == 2) & (group_tool[1:] == group_tool[:-1])
               & np.all(np.abs(a[1:, :2] - b[1:, :2]) <= 1e-12, axis=1) & (b[1:, 2] > a[1:, 2])
               & np.all(np.abs(a[1:] - prev_end[1:]) <= 1e-9, axis=1)
               & (a[1:, 2] + reach[1:] >= stock_top)
               & np.array([grows[int(t)] for t in group_tool[1:]], dtype=bool))
    return out


class Timeline:
    """Cuts in program order, for 'is there material here at this moment' questions.

    ``exhaustive`` (tests only: the reference the early clearing is compared with) subtracts
    every overlapping earlier cut from every sweep before judging it."""

    exhaustive = False

    def __init__(self, stock: Stock, paths, offsets, group_tool, solids, lo, hi):
        self.stock, self.paths, self.offsets = stock, paths, offsets
        self.group_tool, self.solids, self.lo, self.hi = group_tool, solids, lo, hi
        self._hulls = {}
        self.top = MaterialTop(paths, offsets, [solids[int(t)].tool for t in group_tool], stock.box_mm)
        self.inside_previous = retracts_inside_previous(paths, offsets, group_tool, solids, float(stock.box_mm[5]))

    def clear(self, lo, hi, before_group: int) -> bool:
        """The box [lo, hi] provably holds no material before group ``before_group``
        (``material_top``: no boolean needed); False in the exhaustive reference."""
        return not self.exhaustive and self.top.clear(lo, hi, before_group)

    def clear_many(self, lo, hi, before_group) -> np.ndarray:
        """``clear`` for boxes (Q, 3), each before its own group (Q,)."""
        if self.exhaustive:
            return np.zeros(len(lo), dtype=bool)
        return self.top.clear_many(np.asarray(lo, float), np.asarray(hi, float), np.asarray(before_group))

    def hull(self, g):
        h = self._hulls.get(g)
        if h is None:
            path = self.paths[self.offsets[g]:self.offsets[g + 1]]
            h = hull_of(self.solids[self.group_tool[g]].cutter_points, path)
            self._hulls[g] = h
        return h

    def material_met(self, sweep, lo, hi, before_group: int, threshold_mm3: float = 0.0) -> float:
        """Volume (mm^3) of stock still there, before group ``before_group``, inside ``sweep``;
        0 when no more than ``threshold_mm3`` of it is left.

        The earlier cuts are subtracted one by one, the latest first, each only while its box still
        meets what is left, and the answer is 0 as soon as no more than the threshold is left: what
        is left only shrinks with each cut, so the sweep is cleared by the few cuts around it (a
        retract by the cut it leaves, a rapid over a machined area by the passes under it), not by
        every earlier cut whose box overlaps its own. (One batch subtraction of all of them first
        unions them: 2-8 times the CPU on tort.ngc's crashes, and quadratic in the program where
        the rapids cross machined areas.) Where material is met, every overlapping cut has been
        subtracted: the volume reported is the exact one."""
        sb = self.stock.box_mm
        if np.any(hi < sb[:3]) or np.any(lo > sb[3:]) or self.clear(lo, hi, before_group):
            return 0.0
        inter = sweep ^ self.stock.solid
        v = inter.volume()
        if v <= threshold_mm3:
            return 0.0
        n = before_group
        prior = np.flatnonzero(np.all(self.lo[:n] <= hi, axis=1) & np.all(self.hi[:n] >= lo, axis=1))
        left_lo, left_hi = np.asarray(lo, float), np.asarray(hi, float)
        for g in prior[::-1].tolist():
            if np.any(self.lo[g] > left_hi) or np.any(self.hi[g] < left_lo):
                continue
            inter = inter - self.hull(g)
            v = inter.volume()
            if v <= threshold_mm3 and not self.exhaustive:
                return 0.0
            box = inter.bounding_box()
            left_lo, left_hi = np.asarray(box[:3], float), np.asarray(box[3:], float)
        return float(v) if v > threshold_mm3 else 0.0
