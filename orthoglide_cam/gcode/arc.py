"""Arcs (LinuxCNC's ``interp_arc``): the centre from R words (``arc_data_r``) or from I J K
offsets (``arc_data_ijk``), and LinuxCNC's rule for how far the end may be off the start's circle,
written once here and used by the full interpreter and the fast path alike.
"""
from __future__ import annotations

import math

import numpy as np

from .. import canon
from .find import arc_length, feed_fields, find_end, find_end_abc, inverse_time_s
from .state import INCH_MM

PLANE_OFFSET_LETTERS = {17: ("i", "j"), 18: ("k", "i"), 19: ("j", "k")}
# below this, a radius is no arc at all, mm
ZERO_RADIUS_MM = 1e-9


def radius_tolerance_mm(metric: bool) -> float:
    """LinuxCNC's tolerance on an arc's end (0.01 mm or 0.001 in, over the diagonal)."""
    return (0.01 if metric else 0.001 * INCH_MM) * 2 * math.sqrt(2)


def radius_mismatch(r1, r2, metric: bool):
    """LinuxCNC's centre-format check: start radius ``r1`` and end radius ``r2`` (mm; floats or
    arrays) -> (refused, absolute error mm, relative error). Refused: a zero radius, or an end
    off the circle by more than 100 tolerances, or by more than a tolerance and 0.1 %."""
    tol = radius_tolerance_mm(metric)
    err = abs(r1 - r2)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = err / np.maximum(r1, r2)
    refused = (r1 < ZERO_RADIUS_MM) | (r2 < ZERO_RADIUS_MM) | (err > 100 * tol) | \
        ((err > tol) & (rel > 0.001))
    return refused, err, rel


def arc_data_r(it, cw: bool, s1, s2, e1, e2, radius_mm: float):
    """Centre of the arc from (s1, s2) to (e1, e2) of signed radius R (the short arc for R > 0,
    the long one for R < 0)."""
    d = math.hypot(e1 - s1, e2 - s2)
    if d == 0.0:
        raise it.error("Current point same as end point of arc")
    if abs(radius_mm) < 1e-12:
        raise it.error("Zero-radius arc")
    half = d / 2.0
    rr = abs(radius_mm)
    if rr < half:
        if half - rr > radius_tolerance_mm(it.setup.metric):
            raise it.error("Arc radius too small to reach end point")
        rr = half
    h = math.sqrt(max(rr * rr - half * half, 0.0))
    mx, my = (s1 + e1) / 2.0, (s2 + e2) / 2.0
    ux, uy = (e1 - s1) / d, (e2 - s2) / d
    side = 1.0 if (cw == (radius_mm < 0)) else -1.0   # left of chord for CCW short arcs
    return mx - side * h * uy, my + side * h * ux


def arc_data_ijk(it, plane: int, s1, s2, e1, e2, o1, o2):
    """Centre from the I J K offsets ``o1``, ``o2`` (mm; incremental under G91.1), checked with
    LinuxCNC's rule."""
    s = it.setup
    c1, c2 = (s1 + o1, s2 + o2) if s.arc_incremental else (o1, o2)
    r1 = math.hypot(s1 - c1, s2 - c2)
    r2 = math.hypot(e1 - c1, e2 - c2)
    refused, abs_err, rel_err = radius_mismatch(r1, r2, s.metric)
    if refused:
        if r1 < ZERO_RADIUS_MM or r2 < ZERO_RADIUS_MM:
            raise it.error("Zero-radius arc")
        u = s.scale
        a1, a2, _ = canon.PLANE_AXES[plane]
        n1, n2 = "XYZ"[a1], "XYZ"[a2]
        raise it.error(
            "Radius to end of arc differs from radius to start: "
            f"start=({n1}{s1 / u:.4f},{n2}{s2 / u:.4f}) "
            f"center=({n1}{c1 / u:.4f},{n2}{c2 / u:.4f}) "
            f"end=({n1}{e1 / u:.4f},{n2}{e2 / u:.4f}) "
            f"r1={r1 / u:.4f} r2={r2 / u:.4f} abs_err={abs_err / u:.4g} "
            f"rel_err={rel_err * 100:.4f}%")
    return c1, c2


def convert_arc(it, code: int, w: dict) -> None:
    """G2 (code 20) / G3 (30) with the line's words ``w``."""
    s = it.setup
    if s.arc_not_allowed:
        raise it.error("The move just after exiting cutter compensation mode must be straight, "
                       "not an arc")
    plane = s.plane
    a1, a2, an = canon.PLANE_AXES[plane]
    offs = PLANE_OFFSET_LETTERS[plane]
    if s.origins[s.cs][3] != 0.0 and plane != 17:
        raise it.error("Arcs in G18/G19 are not supported in a rotated coordinate system")
    has_r = "r" in w
    if not has_r and offs[0] not in w and offs[1] not in w:
        if any(k in w for k in "ijk"):
            raise it.error({17: "I and J words missing for arc in XY plane",
                            18: "I and K words missing for arc in XZ plane",
                            19: "J and K words missing for arc in YZ plane"}[plane])
        raise it.error("R i j k words all missing for arc")
    if has_r and any(k in w for k in "ijk"):
        raise it.error("Mixed radius-ijk format for arc")
    if not ("xyz"[a1] in w or "xyz"[a2] in w):
        if has_r:
            raise it.error({17: "X and Y words missing for arc in XY plane",
                            18: "X and Z words missing for arc in XZ plane",
                            19: "Y and Z words missing for arc in YZ plane"}[plane])
    feed, dur = feed_fields(it, "arc")
    turns_extra = 1
    if "p" in w:
        p = w["p"]
        if p != int(p) or p < 1:
            raise it.error("P word in arc must be a positive integer")
        turns_extra = int(p)
    end_abs = find_end(it, w)
    if it.comp.active() and plane in (17, 18):
        it.comp.arc(code, w, s.to_prog(end_abs), turns_extra, feed)
        return
    start_prog = s.to_prog(s.pos)
    end_prog = s.to_prog(end_abs)
    s1, s2 = start_prog[a1], start_prog[a2]
    e1, e2 = end_prog[a1], end_prog[a2]
    cw = code == 20
    if has_r:
        c1, c2 = arc_data_r(it, cw, s1, s2, e1, e2, w["r"] * s.scale)
    else:
        c1, c2 = arc_data_ijk(it, plane, s1, s2, e1, e2, w.get(offs[0], 0.0) * s.scale,
                              w.get(offs[1], 0.0) * s.scale)
    centre_prog = list(start_prog)
    centre_prog[a1], centre_prog[a2] = c1, c2
    turns = -turns_extra if cw else turns_extra
    if dur == dur:
        dur = inverse_time_s(s, arc_length(s1, s2, start_prog[an], c1, c2, turns, e1, e2,
                                           end_prog[an]))
    # the rotary axes move linearly with the arc (LinuxCNC's ARC_FEED a, b, c)
    it.out.motion(canon.ARC, end_abs, center=s.to_abs(centre_prog), turns=turns, feed=feed,
                  duration=dur, plane=plane, abc=find_end_abc(it, w) if s.rotary else None)
