"""The one geometry of canonical arcs (``canon.ARC`` records): every stage that needs an arc's
centre, sweep, length, points or extent takes it from ``geometry`` (as trimesh's ``arc_center``
returns one record that every consumer reuses).

An ARC_FEED record holds its start, end, centre (with the start's normal coordinate), plane
(17/18/19: normal +z, +y, +x) and ``turns`` (> 0 counter-clockwise about the normal, |turns| - 1
extra full turns: rs274's ``rotation``). From these:

- the radius at the start ``r0`` and at the end ``r1``: rs274 accepts a small mismatch (the radius
  check's tolerance), and the path then runs with the radius linear in the angle, so it still ends
  on the programmed end;
- the sweep: the angle from the start to the end about the centre in the direction of motion, plus
  2 pi per extra turn. **Full-turn rule**: the arc is a full turn (2 pi, plus the extra turns) when
  its end stands within ``FULL_TURN_MM`` of its start in the plane, whatever the angle; otherwise
  the angle, however small. It is the rule of LinuxCNC's motion planner (posemath
  ``pmCircleInit``: start and end projected on the plane within ``CART_FUZZ`` = 1e-8 machine units
  make a circle), which is what the machine runs for the ``rotation`` rs274 prints; the
  interpreter's own ``find_turn`` only takes exactly equal angles as a full turn, which agrees
  with it on every printed program (a programmed full circle ends exactly on its start). The rule
  depends on a distance, not an angle: it is the same in every frame the record is mapped to;
- the axial (helix) travel: end minus start along the plane normal;
- the length: ``sqrt((r_mean sweep)^2 + (r1 - r0)^2 + axial^2)``, exact for circles and helices
  (r0 = r1), and the arc length of the spiral to second order otherwise.
  ``rs274_length_mm`` is the interpreter's (``find_arc_length``: the start radius), which rs274
  uses for inverse-time feed rates; the two are equal on circles;
- points at a parameter t in [0, 1] (angle, radius and axial travel linear in t), and the true
  bounding box: the end points and only the axis extremes the sweep passes through.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import canon

FULL_TURN_MM = 1e-8          # end within this of the start, in the plane: a full turn
TWO_PI = 2.0 * np.pi

_AXES = np.zeros((20, 3), dtype=np.intp)          # plane -> (first, second, normal) coordinates
_NORMALS = np.zeros((20, 3))
for _p, _ax in canon.PLANE_AXES.items():
    _AXES[_p] = _ax
    _NORMALS[_p] = canon.PLANE_NORMAL[_p]


@dataclass(frozen=True)
class Arcs:
    """Geometry of N arcs, in the frame of the records they came from (mm, rad)."""
    start: np.ndarray     # (N,3) the records' start and end points
    end: np.ndarray
    centre: np.ndarray    # (N,3) centre, with the start's normal coordinate
    axes: np.ndarray      # (N,3) coordinate indices: first and second in-plane axes, normal
    normal: np.ndarray    # (N,3) unit plane normal (+z, +y, +x for G17, G18, G19)
    axis: np.ndarray      # (N,3) normal times the direction: the motion turns counter-clockwise about it
    e1: np.ndarray        # (N,3) unit in-plane direction from the centre to the start
    e2: np.ndarray        # (N,3) axis x e1: the in-plane direction of motion at the start
    r0: np.ndarray        # (N,) radius at the start
    r1: np.ndarray        # (N,) radius at the end
    start_angle: np.ndarray  # (N,) angle of the start from the first axis towards the second
    sweep: np.ndarray     # (N,) signed sweep, counter-clockwise about the normal > 0, extra turns in
    axial: np.ndarray     # (N,) end - start along the normal

    def __len__(self):
        return len(self.r0)

    @property
    def turn_angle(self) -> np.ndarray:
        """(N,) |sweep|: the angle turned about ``axis``, rad (> 0)."""
        return np.abs(self.sweep)

    @property
    def rise(self) -> np.ndarray:
        """(N,) travel along ``axis`` (the helix rise in the direction the motion turns about)."""
        return np.where(self.sweep >= 0, self.axial, -self.axial)

    @property
    def length_mm(self) -> np.ndarray:
        rmean = self.r0 + 0.5 * (self.r1 - self.r0)
        return np.sqrt((rmean * self.turn_angle) ** 2 + (self.r1 - self.r0) ** 2 + self.axial ** 2)

    @property
    def rs274_length_mm(self) -> np.ndarray:
        """LinuxCNC's interpreter length (``find_arc_length``): the start radius over the sweep,
        with the axial travel; what rs274 prices inverse-time arcs with."""
        return np.hypot(self.r0 * self.turn_angle, self.axial)

    def points(self, t, k=None) -> np.ndarray:
        """Points at parameters ``t`` (0 = start, 1 = end) of arcs ``k`` (default: all, one t
        each); ``t`` may carry a trailing axis of several parameters per arc: (N, M) -> (N, M, 3)."""
        k = np.arange(len(self)) if k is None else np.asarray(k, np.intp)
        t = np.asarray(t, float)
        ex = (slice(None),) + (None,) * (t.ndim - 1)         # per-arc values against t's axes
        th = t * self.turn_angle[k][ex]
        r = self.r0[k][ex] + t * (self.r1 - self.r0)[k][ex]
        radial = np.cos(th)[..., None] * self.e1[k][ex] + np.sin(th)[..., None] * self.e2[k][ex]
        return (self.centre[k][ex] + r[..., None] * radial
                + (t * self.axial[k][ex])[..., None] * self.normal[k][ex])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(N,3) lowest and highest coordinates of each arc: its end points and the in-plane axis
        extremes its sweep passes through (the radius there as the path has it, linear in the
        angle). Exact for circles; on rs274's slightly spiral arcs the extreme of r(theta) cos
        theta moves off the axis by about (r1 - r0) / (r sweep) rad, a shift of r times half its
        square in the coordinate (below 1e-6 mm for radius mismatches rs274 accepts)."""
        lo = np.minimum(self.start, self.end)
        hi = np.maximum(self.start, self.end)
        rows = np.arange(len(self))
        ccw = self.sweep >= 0
        total = self.turn_angle
        for phi, coord, sign in ((0.0, 0, 1.0), (0.5 * np.pi, 1, 1.0), (np.pi, 0, -1.0),
                                 (1.5 * np.pi, 1, -1.0)):
            # angle turned from the start until the motion first points at phi
            to_phi = np.where(ccw, np.mod(phi - self.start_angle, TWO_PI),
                              np.mod(self.start_angle - phi, TWO_PI))
            hit = np.flatnonzero(to_phi <= total)
            if not len(hit):
                continue
            t = to_phi[hit] / total[hit]
            r = self.r0[hit] + t * (self.r1 - self.r0)[hit]
            ax = self.axes[hit, coord]
            v = self.centre[hit, ax] + sign * r
            cur = (lo if sign < 0 else hi)
            cur[rows[hit], ax] = np.minimum(cur[hit, ax], v) if sign < 0 else np.maximum(cur[hit, ax], v)
        return lo, hi


def geometry(arcs: np.ndarray) -> Arcs:
    """The geometry of ``canon.ARC`` records (``canon.MOTION_DTYPE`` rows, any frame the records
    are in; every field from ``start``, ``end``, ``center``, ``plane`` and ``turns``)."""
    start = np.asarray(arcs["start"], float)
    end = np.asarray(arcs["end"], float)
    centre = np.asarray(arcs["center"], float)
    plane = np.asarray(arcs["plane"]).astype(np.intp)
    turns = np.asarray(arcs["turns"]).astype(np.int64)
    axes = _AXES[plane]
    normal = _NORMALS[plane]
    direction = np.where(turns >= 0, 1.0, -1.0)
    axis = normal * direction[:, None]
    rs = start - centre
    rs -= (rs * normal).sum(1, keepdims=True) * normal
    r0 = np.linalg.norm(rs, axis=1)
    e1 = rs / np.where(r0 > 0, r0, 1.0)[:, None]
    e2 = np.cross(axis, e1)
    re = end - centre
    axial = (re * normal).sum(1)
    re_plane = re - axial[:, None] * normal
    r1 = np.linalg.norm(re_plane, axis=1)
    angle = np.mod(np.arctan2((re_plane * e2).sum(1), (re_plane * e1).sum(1)), TWO_PI)
    full = np.linalg.norm(re_plane - rs, axis=1) < FULL_TURN_MM
    angle = np.where(full | (angle == 0.0), TWO_PI, angle)
    turned = angle + TWO_PI * (np.maximum(np.abs(turns), 1) - 1)
    rows = np.arange(len(r0))
    start_angle = np.arctan2(rs[rows, axes[:, 1]], rs[rows, axes[:, 0]])
    return Arcs(start=start, end=end, centre=centre, axes=axes, normal=normal, axis=axis, e1=e1,
                e2=e2, r0=r0, r1=r1, start_angle=start_angle, sweep=direction * turned, axial=axial)


def motion_bounds(motions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box (lowest, highest point) of the motions' path in the records' frame: every
    line's end points and every arc's true extent; (0, 0, 0) twice without motions."""
    mv = motions[np.isin(motions["kind"], canon.MOTION_KINDS)]
    if not len(mv):
        return np.zeros(3), np.zeros(3)
    lo = np.minimum(mv["start"].min(0), mv["end"].min(0))
    hi = np.maximum(mv["start"].max(0), mv["end"].max(0))
    a = mv[mv["kind"] == canon.ARC]
    if len(a):
        alo, ahi = geometry(a).bounds()
        lo, hi = np.minimum(lo, alo.min(0)), np.maximum(hi, ahi.max(0))
    return lo, hi


def arc_chord_counts(geo: Arcs, sagitta_mm: float) -> np.ndarray:
    """Chords per arc so that each chord's sagitta stays within ``sagitta_mm``."""
    r = np.maximum(geo.r0, geo.r1)
    # chord angle with sagitta r (1 - cos(a/2)) <= tol
    c = np.clip(1.0 - sagitta_mm / np.maximum(r, 1e-12), -1.0, 1.0)
    step = np.maximum(2.0 * np.arccos(c), 1e-6)
    return np.maximum(1, np.ceil(geo.turn_angle / step)).astype(int)


def split_motions(mv: np.ndarray, counts: np.ndarray, geo: Arcs | None):
    """Motion records ``mv`` cut into ``counts`` (per record, >= 1) straight pieces of equal
    parameter: lines at their points, arcs (``geo``: the ``geometry`` of the ARC records among
    ``mv``, in order; None when there are none) at the arc's, an arc's first start and last end
    its record's own (no drift from the arc formula where rs274 rounded the radius). Returns
    (owner, j, t0, t1, start, end) per piece: its record, its rank within it, its parameter
    interval [t0, t1] and its end points, in the records' frame."""
    arc = mv["kind"] == canon.ARC
    ends = np.cumsum(counts)
    total = int(ends[-1]) if len(ends) else 0
    arc_rank = np.cumsum(arc) - 1                # index of each arc motion within geo
    g = np.arange(total, dtype=np.int64)
    owner = np.searchsorted(ends, g, side="right")
    j = g - (ends - counts)[owner]
    t0, t1 = j / counts[owner], (j + 1) / counts[owner]
    d = (mv["end"] - mv["start"])[owner]
    s = mv["start"][owner] + t0[:, None] * d
    e = mv["start"][owner] + t1[:, None] * d
    if geo is not None:
        sel = arc[owner]
        k = arc_rank[owner[sel]]
        s[sel] = geo.points(t0[sel], k)
        e[sel] = geo.points(t1[sel], k)
        last = sel & (j == counts[owner] - 1)
        e[last] = mv["end"][owner[last]]
        firsts = sel & (j == 0)
        s[firsts] = mv["start"][owner[firsts]]
    return owner, j, t0, t1, s, e
