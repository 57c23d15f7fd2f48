"""Tool path geometry from the canonical motion stream, in the machine frame, along arc length.

Segments are exact lines and circular/helical arcs (corner blends are circular arcs too), stored as
flat arrays so a whole program evaluates position, first and second derivative along arc length
at many s at once. Corners:

- G64 (BLEND): a corner between two lines is replaced by the circular arc tangent to both whose
  deviation from the programmed corner is at most the tolerance (G64 P, else the machine file's
  default) and which uses at most half of either line (so neighbouring blends never overlap).
  The blended path is tangent-continuous (its curvature jumps at the tangent points). A move
  left between two blends is either used up or at least REMAINDER_MIN_MM long (the blends shrink
  a little otherwise): CAM rasters of short moves would leave rounding-size slivers.
- The controlled point is the tool tip (canonical position - tool_offset, G43) plus the tool's
  gauge length along the tool axis.
- Corners that involve an arc: a join tangent within rs274's printed precision (up to 5 mrad)
  passes with a speed cap that keeps the residual kink's acceleration spike below 0.5 % of the
  joint limit at the servo rate; a sharper one gets a biarc (two circular arcs, tangent at both
  ends and to each other) between the moves trimmed by the same tangent distance as a line corner
  (at most half a move, a quarter of an arc's radius), halved until the biarc stays within the
  tolerance of the corner.
- G61/G61.1, reversals, and every event (dwell, M0/M1/M60, M2/M30, tool change, spindle change)
  stop the machine, as do probe moves (G38.x) at both ends: a straight feed at their F to the
  programmed target, then a connecting rapid to rs274's rest point where the program goes on.
- G64 Q (else P, as LinuxCNC): runs of straight feeds at the same feed whose points stay within Q
  of one straight line are merged into that line (LinuxCNC's naive CAM detector).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from . import arcs, frames
from .. import canon
from ..errors import OrthoglideError
from ..compiled import use_compiled

LINE = 0
ARC = 1

ZERO_LENGTH_MM = 1e-6        # motions shorter than this are dropped (rs274 prints 4 decimals)
TANGENT_RAD = 1e-7           # joins straighter than this are smooth: no blend, no cap
ARC_KINK_RAD = 5e-3          # arc-involved joins up to this pass with a kink speed cap
REVERSAL_RAD = math.pi - 1e-4  # line corners sharper than this stop instead of blending
SHARP_STOP_MOVES = 4.0      # ``stop_above_rad`` stops a corner whose moves are this many blend trims long
KINK_ACCEL_SHARE = 0.005     # a kink's velocity jump may cost this share of a_max over one period
Q_MERGE_MAX_POINTS = 200     # G64 Q: longest run merged into one line
MERGE_COMPILED_MIN = 20_000  # ... merged by the compiled loop from this many moves on
MERGE_T_SLACK = 1e-12        # ... a point at a chord's end (t = 1, a repeated point) is on it, however
#   the sums round (rounded to 1 + 2e-16 by BLAS, it broke vcarve.ngc's runs 20 times)
REMAINDER_MIN_MM = 1e-3      # a move left between two blends is either used up or at least this


@dataclass
class ToolPath:
    """A program's tool path: K segments along a global arc length s (mm), machine frame.

    Lines: P = p0 + sigma u.  Arcs: P = c + r(theta) (cos theta e1 + sin theta e2) + h theta/Theta n,
    theta = sigma Theta / length, r linear in theta from r0 by dr (rs274 tolerates a small radius
    mismatch between start and end; for true circles dr = 0 and sigma is exact arc length).
    """
    kind: np.ndarray          # (K,) LINE/ARC
    s0: np.ndarray            # (K+1,) start of each segment along the path, mm; s0[-1] = total
    p0: np.ndarray            # (K,3) line start / arc centre
    e1: np.ndarray            # (K,3) line direction / arc start radial direction
    n: np.ndarray             # (K,3) arc axis (motion is counter-clockwise about it); 0 on lines
    r0: np.ndarray            # (K,) arc start radius
    dr: np.ndarray            # (K,) arc end radius - start radius
    sweep: np.ndarray         # (K,) arc angle Theta, rad (> 0)
    rise: np.ndarray          # (K,) helix rise along n over the arc, mm
    motion: np.ndarray        # (K,) int32 index into ``motions`` this segment executes (blends: next)
    line: np.ndarray          # (K,) int32 source line
    file: np.ndarray          # (K,) int16 source file index
    feed_mm_s: np.ndarray     # (K,) tool-tip speed limit, inf for rapids
    rapid: np.ndarray         # (K,) bool
    blend: np.ndarray         # (K,) bool, a G64 corner blend
    stop_after: np.ndarray    # (K,) bool, the machine stops at the end of this segment
    cap_after_mm_s: np.ndarray  # (K,) speed cap at the join after this segment (kinks), inf if none
    mark_s: np.ndarray        # (M,) where each source line starts along s (sorted)
    mark_line: np.ndarray     # (M,)
    mark_file: np.ndarray     # (M,)
    event_stop: np.ndarray    # (E,) index into s0 of the stop each event happens at
    event_motion: np.ndarray  # (E,) index into ``motions``
    event_duration_s: np.ndarray  # (E,) dwell time (0 for events without one)
    motions: np.ndarray = field(repr=False, default=None)
    blend_tolerance_mm: np.ndarray = field(repr=False, default=None)  # (K,) float32 tolerance used
    # A table machine's angles (``kinematics.coordinate_names[3:]``, deg), None on a 3-D machine:
    # linear in s along every segment, from ``a0`` at its start at ``da`` deg per unit of s. The
    # parameter s is the part-frame x, y, z arc length, except on a move of the angles alone
    # (``rotary_only``), whose parameter is its angle length sqrt(sum dA^2) in degrees (the canon
    # feed rule: its feed is deg/s).
    a0: np.ndarray | None = field(repr=False, default=None)        # (K, k) deg
    da: np.ndarray | None = field(repr=False, default=None)        # (K, k) deg per unit of s
    rotary_only: np.ndarray | None = field(repr=False, default=None)  # (K,) bool

    @property
    def n_angles(self) -> int:
        return 0 if self.a0 is None else self.a0.shape[1]

    def feed_speed(self, dX, seg) -> np.ndarray:
        """|dX/ds| the programmed feed applies to, per row: the x, y, z speed, or on a move of the
        angles alone the angle speed (deg per unit of s)."""
        if self.a0 is None:
            return np.linalg.norm(dX, axis=1)
        return np.where(self.rotary_only[seg], np.linalg.norm(dX[:, 3:], axis=1),
                        np.linalg.norm(dX[:, :3], axis=1))

    def _with_angles(self, seg, sigma, P, dP=None, ddP=None):
        """The controlled coordinates (N, 3 + k): x, y, z then the angles, linear in s."""
        da = self.da[seg]
        X = np.concatenate([P, self.a0[seg] + sigma[:, None] * da], axis=1)
        if dP is None:
            return X
        return X, np.concatenate([dP, da], axis=1), np.concatenate([ddP, np.zeros_like(da)], axis=1)

    @functools.cached_property
    def e2(self) -> np.ndarray:
        """(K,3) arc in-plane direction of motion at theta = 0: n x e1 (derived once; the
        evaluations index it rather than take a cross product per point)."""
        return np.cross(self.n, self.e1)

    @property
    def geometry(self) -> tuple:
        """The segments' arrays as the compiled kernels take them (``path.evaluate_kernel``)."""
        return (self.kind, self.s0, self.p0, self.e1, self.e2, self.n, self.r0, self.dr, self.sweep, self.rise)

    # ------------------------------------------------------------------ basic figures
    @property
    def n_segments(self) -> int:
        return len(self.kind)

    @property
    def length(self) -> np.ndarray:
        return np.diff(self.s0)

    @property
    def path_length_mm(self) -> float:
        """The tool path's length in x, y, z (mm); a move of the angles alone, whose parameter is
        in degrees, is not part of it (``rotary_only_deg``)."""
        if self.rotary_only is None:
            return float(self.s0[-1])
        return float(np.sum(self.length[~self.rotary_only]))

    @property
    def rotary_only_deg(self) -> float:
        """The angle length of the moves of the angles alone, sqrt(sum dA^2) each (deg)."""
        return 0.0 if self.rotary_only is None else float(np.sum(self.length[self.rotary_only]))

    def segment_at(self, s) -> np.ndarray:
        """Segment index of each s (a join belongs to the segment that starts there)."""
        return np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, self.n_segments - 1)

    def line_at(self, s) -> np.ndarray:
        i = np.clip(np.searchsorted(self.mark_s, s, side="right") - 1, 0, len(self.mark_s) - 1)
        return self.mark_line[i]

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, s, seg=None, compiled: bool = False):
        """P, dP/ds, d2P/ds2 (each (N,3), machine frame, mm) at arc lengths s (N,); on a table
        machine the controlled coordinates (N, 3 + k): part-frame x, y, z and the angles.
        ``seg`` forces the segment (to take the left side of a join). ``compiled``: on a
        3-coordinate path, by ``evaluate_kernel`` (the same bits)."""
        if compiled and self.a0 is None:
            from .evaluate_kernel import evaluate    # numba loads on first use
            s = np.ascontiguousarray(np.asarray(s, float).ravel())
            seg = self.segment_at(s) if seg is None else np.ascontiguousarray(np.asarray(seg, np.intp).ravel())
            n = len(s)
            out = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
            evaluate(s, seg, *self.geometry, *out)
            return out
        s, seg, sigma = self._where(s, seg)
        P = self._line_points(seg, sigma)      # the arcs' rows are replaced below
        dP = self.e1[seg]
        ddP = np.zeros((len(s), 3))
        ai = np.flatnonzero(self.kind[seg] != LINE)
        if not len(ai):
            return (P, dP, ddP) if self.a0 is None else self._with_angles(seg, sigma, P, dP, ddP)
        k = seg[ai]
        P[ai], kk, th, drr, r, radial, e2, hr = self._arc_points(k, sigma[ai])
        tang = np.cos(th)[:, None] * e2 - np.sin(th)[:, None] * self.e1[k]
        dP[ai] = kk[:, None] * (drr[:, None] * radial + r[:, None] * tang + hr * self.n[k])
        ddP[ai] = (kk * kk)[:, None] * (2 * drr[:, None] * tang - r[:, None] * radial)
        return (P, dP, ddP) if self.a0 is None else self._with_angles(seg, sigma, P, dP, ddP)

    def position(self, s, seg=None) -> np.ndarray:
        """P alone (N,3) at arc lengths s: ``evaluate`` without the derivatives, for the setpoint
        writers and the distance checks (about half its work on line-heavy CAM paths)."""
        s, seg, sigma = self._where(s, seg)
        P = self._line_points(seg, sigma)
        ai = np.flatnonzero(self.kind[seg] != LINE)
        if len(ai):
            P[ai] = self._arc_points(seg[ai], sigma[ai])[0]
        return P if self.a0 is None else self._with_angles(seg, sigma, P)

    def _where(self, s, seg):
        s = np.asarray(s, float).ravel()
        seg = self.segment_at(s) if seg is None else np.asarray(seg, np.intp).ravel()
        return s, seg, s - self.s0[seg]

    def _line_points(self, seg, sigma) -> np.ndarray:
        """p0 + sigma e1 for every row, as on a line (a new array)."""
        P = self.e1[seg]
        P *= sigma[:, None]
        P += self.p0[seg]
        return P

    def _arc_points(self, k, sigma):
        """Points on arcs/helices ``k`` at sigma along them, and what the derivatives need:
        (P, dtheta/ds, theta, dr/dtheta, r, radial unit vector, e2, rise per radian)."""
        Th = self.sweep[k]
        kk = Th / (self.s0[k + 1] - self.s0[k])       # dtheta/ds
        th = sigma * kk
        drr = self.dr[k] / Th                         # dr/dtheta
        r = self.r0[k] + drr * th
        e1, nn, e2 = self.e1[k], self.n[k], self.e2[k]
        radial = np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2
        hr = (self.rise[k] / Th)[:, None]
        P = self.p0[k] + r[:, None] * radial + (hr * th[:, None]) * nn
        return P, kk, th, drr, r, radial, e2, hr

    def sample_points(self, step_mm: float = 0.05, arc_step_rad: float = 0.02,
                      chunk: int = 1 << 18, arc_sag_mm: float | None = None) -> np.ndarray:
        """Dense points on the path (machine frame) for distance checks: every segment start, at
        most ``step_mm`` / ``arc_step_rad`` apart (or, with ``arc_sag_mm``, as far apart on arcs
        as keeps each chord within that of its arc), and the path's end. The path is continuous,
        so a segment's end is the next one's start and is not repeated; positions only,
        evaluated in chunks (no derivative temporaries)."""
        parts = list(self.iter_sample_points(step_mm, arc_step_rad, chunk, arc_sag_mm))
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def iter_sample_points(self, step_mm: float = 0.05, arc_step_rad: float = 0.02,
                           chunk: int = 1 << 18, arc_sag_mm: float | None = None):
        """``sample_points`` in pieces of at most ``chunk`` points, in path order (for checks over
        millions of points whose temporaries should not all exist at once)."""
        L = self.length
        n = np.maximum(1, np.ceil(L / step_mm)).astype(np.int64)
        on_arc = self.kind == ARC
        if arc_sag_mm is None:
            step_rad = np.full(int(on_arc.sum()), float(arc_step_rad))
        else:
            # a chord of angle a sags r (1 - cos(a / 2)) from its arc: the widest angle within
            # arc_sag_mm on the arc's smallest radius (a spiral's radius changes along it)
            r = np.maximum(np.minimum(self.r0[on_arc], self.r0[on_arc] + self.dr[on_arc]), 1e-12)
            step_rad = 2.0 * np.arccos(np.clip(1.0 - arc_sag_mm / r, -1.0, 1.0))
        n[on_arc] = np.maximum(n[on_arc], np.ceil(self.sweep[on_arc] / step_rad)).astype(np.int64)
        first = np.cumsum(n) - n
        total = int(n.sum())
        for lo in range(0, total, chunk):
            hi = min(total, lo + chunk)
            idx = np.arange(lo, hi)
            seg = np.searchsorted(first, idx, side="right") - 1
            s = self.s0[seg] + L[seg] * ((idx - first[seg]) / n[seg])
            yield self.position(s, seg)
        yield self.position(np.array([self.s0[-1]]), np.array([self.n_segments - 1]))


# ================================================================================= building
class _Rows:
    """Fields of some rows of a motion array, taken one field at a time (a structured-row copy
    would hold all ~180 B of every row at once)."""

    def __init__(self, motions, index):
        self.motions, self.index = motions, index

    def __getitem__(self, key):
        if isinstance(key, str):
            return self.motions[key][self.index]
        return self.motions[self.index[key]]

    def __len__(self):
        return len(self.index)


def _merge_collinear(motions: np.ndarray, moves: np.ndarray, compiled="auto"):
    """G64 Q: merge runs of straight feeds within Q of one line. Returns the kept move indices,
    their new end points and, per kept move, the first and last original move of its run
    (``(first, last)`` arrays of motion indices; a run is consecutive motions). ``compiled``:
    the loop compiled (``merge_kernel``), numpy (False: the reference, the same runs), or
    "auto": compiled from ``MERGE_COMPILED_MIN`` moves on (numba's start-up is 0.5 s)."""
    def field(name):        # one field at a time: a copy of the moves' rows is 260 MB on 1M lines
        return motions[name][moves]
    q = field("naive_tol_mm")
    start, end = field("start"), field("end")
    mergeable = ((field("kind") == canon.FEED) & np.isfinite(q) & (q > 0) & (field("path_mode") == canon.BLEND)
                 & np.isnan(field("duration_s")) & np.all(field("start_abc") == field("end_abc"), axis=1))
    # move j can extend a run ending at move j-1: same feed and tool, no event between, joined
    joins = np.zeros(len(moves), bool)
    feed, tool = field("feed_mm_s"), field("tool")
    joins[1:] = (mergeable[1:] & mergeable[:-1] & (moves[1:] == moves[:-1] + 1)
                 & (feed[1:] == feed[:-1]) & (tool[1:] == tool[:-1])
                 & np.all(start[1:] == end[:-1], axis=1))
    del feed, tool
    if use_compiled(compiled, len(moves), MERGE_COMPILED_MIN, f"{__package__}.merge_kernel"):
        from .merge_kernel import merge_runs
        first, last = merge_runs(np.ascontiguousarray(start), np.ascontiguousarray(end), q, mergeable,
                                 joins, Q_MERGE_MAX_POINTS, ZERO_LENGTH_MM ** 2, MERGE_T_SLACK)
    else:
        first, last = _merge_runs_numpy(start, end, q, mergeable, joins)
    return moves[first], end[last], (moves[first], moves[last])


def _merge_runs_numpy(start, end, q, mergeable, joins):
    """``merge_kernel.merge_runs`` in numpy (the reference): the sums of products written out
    in the kernel's order."""
    first, last = [], []
    i, n = 0, len(start)
    zero_length2 = ZERO_LENGTH_MM ** 2
    while i < n:
        j = i
        if mergeable[i]:
            a = start[i]
            while j + 1 < n and joins[j + 1] and j + 1 - i < Q_MERGE_MAX_POINTS:
                d = end[j + 1] - a
                L2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
                if L2 < zero_length2:
                    break
                rel = end[i:j + 1] - a                  # the intermediate points stay within Q
                t = (rel[:, 0] * d[0] + rel[:, 1] * d[1] + rel[:, 2] * d[2]) / L2
                e = rel - t[:, None] * d
                dist2 = e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] + e[:, 2] * e[:, 2]
                if (np.any(dist2 > q[i] * q[i]) or np.any(np.diff(t) < -MERGE_T_SLACK)
                        or t.min() < -MERGE_T_SLACK or t.max() > 1.0 + MERGE_T_SLACK):
                    break
                j += 1
        first.append(i)
        last.append(j)
        i = j + 1
    return np.array(first, np.intp), np.array(last, np.intp)


def _arc_through(P, t, Q):
    """The circular arc leaving P with unit tangent t and passing through Q (rows): returns
    (is_line, centre, e1, e2, n, r, sweep, length); nearly straight ones are lines P -> Q."""
    c = Q - P
    cl2 = (c * c).sum(1)
    m = np.cross(t, c)
    mn = np.linalg.norm(m, axis=1)
    is_line = mn <= 1e-9 * np.sqrt(cl2)
    m = m / np.where(is_line, 1.0, mn)[:, None]
    u = np.cross(m, t)                                 # in-plane, perpendicular to t, towards Q
    uc = (u * c).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(is_line, 0.0, cl2 / (2 * uc))
    centre = P + r[:, None] * u
    e1 = -u
    e2 = t
    n = np.cross(e1, e2)
    w = Q - centre
    sweep = np.mod(np.arctan2((w * e2).sum(1), (w * e1).sum(1)), 2 * np.pi)
    length = np.where(is_line, np.sqrt(cl2), r * sweep)
    return is_line, centre, e1, e2, n, r, sweep, length


def _biarc(PA, tA, PB, tB):
    """Equal-tangent-length biarc from (PA, tA) to (PB, tB): the joint point J and both arcs."""
    v = PB - PA
    tt = tA + tB
    c = 1.0 - (tA * tB).sum(1)
    vt = (v * tt).sum(1)
    vv = (v * v).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(c > 1e-12, (-vt + np.sqrt(vt * vt + 2 * c * vv)) / (2 * c), vv / (2 * vt))
    J = 0.5 * (PA + d[:, None] * tA + PB - d[:, None] * tB)
    tJ = (PB - d[:, None] * tB) - (PA + d[:, None] * tA)
    tJ /= np.linalg.norm(tJ, axis=1, keepdims=True)
    return J, _arc_through(PA, tA, J), _arc_through(J, tJ, PB)


def _move_point(kind, p0, e1, e2, n, r0, dr, sweep, rise, length, sigma):
    """Position and unit tangent of moves at arc length sigma from their start (rows)."""
    P = p0 + sigma[:, None] * e1
    T = e1.copy()
    on_arc = kind == ARC
    if np.any(on_arc):
        a = np.flatnonzero(on_arc)
        Th = sweep[a]
        th = sigma[a] * Th / length[a]
        drr = dr[a] / Th
        r = r0[a] + drr * th
        cs, sn = np.cos(th)[:, None], np.sin(th)[:, None]
        radial = cs * e1[a] + sn * e2[a]
        tang = cs * e2[a] - sn * e1[a]
        hr = (rise[a] / Th)[:, None]
        P[a] = p0[a] + r[:, None] * radial + hr * th[:, None] * n[a]
        v = drr[:, None] * radial + r[:, None] * tang + hr * n[a]
        T[a] = v / np.linalg.norm(v, axis=1, keepdims=True)
    return P, T


def _no_sliver_remainders(d, length):
    """Blend sizes d (per join) so that every move's remainder between its two blends is either
    used up or at least REMAINDER_MIN_MM (a quarter of the move if shorter). On CAM rasters of
    short moves each blend takes half of the shorter neighbour, which leaves slivers of rounding
    size (1e-7..1e-4 mm) between blends; their gridpoint intervals make toppra's LPs singular.
    A sliver's two blends shrink by the larger target of their two moves, so a move used up before
    gets at least its target too (one pass, no cascade); a blend shrinks by at most half."""
    if len(d) == 0:
        return d
    rem = length - np.concatenate([[0.0], d]) - np.concatenate([d, [0.0]])
    target = np.minimum(REMAINDER_MIN_MM, 0.25 * length)
    sliver = (rem > 1e-9 * (1.0 + length)) & (rem < target)
    if not np.any(sliver):
        return d
    shrink = np.where(sliver[:-1] | sliver[1:], np.maximum(target[:-1], target[1:]), 0.0)
    return d - np.minimum(shrink, 0.5 * d)


@dataclass
class _Moves:
    """The kept moves in the machine frame, one row per move, with the segment fields of
    ``ToolPath`` (lines: p0 start, e1 direction; arcs: p0 centre, e1, e2, n, r0, dr, sweep, rise),
    before any join is decided. Zero-length moves are dropped."""
    motion: np.ndarray         # (n,) index into the motions
    kind: np.ndarray
    p0: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    n: np.ndarray
    r0: np.ndarray
    dr: np.ndarray
    sweep: np.ndarray
    rise: np.ndarray
    length: np.ndarray
    feed: np.ndarray           # tool-tip speed limit (inverse time: length / duration), inf for rapids
    A: np.ndarray              # (n,3) start and end points
    B: np.ndarray
    events_before: np.ndarray  # (n,) events in the stream before each move
    absorbed: tuple | None     # G64 Q: (first, last) motion of each kept move's merged run
    a_start: np.ndarray = None  # (n, k) a table machine's angles at each move's start and end, deg
    a_end: np.ndarray = None    # (k = 0 on a 3-D machine)
    rotary_only: np.ndarray = None  # (n,) a move of the angles alone: its length is in degrees

    @property
    def turning(self) -> np.ndarray:
        """(n,) moves along which an angle changes."""
        return np.any(self.a_end != self.a_start, axis=1)

    def __len__(self):
        return len(self.motion)

    def rows(self, k):
        """The geometry of moves k, in ``_move_point``'s argument order."""
        return tuple(x[k] for x in (self.kind, self.p0, self.e1, self.e2, self.n, self.r0,
                                    self.dr, self.sweep, self.rise, self.length))

    def tangents(self, at_end: bool) -> np.ndarray:
        """(n,3) unit tangents at each move's start or end."""
        t = self.e1.copy()
        on_arc = self.kind == ARC
        if np.any(on_arc):
            sweep, dr, r0 = self.sweep, self.dr, self.r0
            th = (sweep if at_end else np.zeros_like(sweep))[on_arc]
            c_, s_ = np.cos(th)[:, None], np.sin(th)[:, None]
            drr = (dr / np.where(sweep > 0, sweep, 1))[on_arc, None]
            r = (r0 + (dr if at_end else 0.0))[on_arc, None]
            hr = (self.rise / np.where(sweep > 0, sweep, 1))[on_arc, None]
            e1, e2 = self.e1[on_arc], self.e2[on_arc]
            v = drr * (c_ * e1 + s_ * e2) + r * (c_ * e2 - s_ * e1) + hr * self.n[on_arc]
            t[on_arc] = v / np.linalg.norm(v, axis=1, keepdims=True)
        return t


@dataclass
class _Joins:
    """What happens at each join between kept moves j and j + 1 (arrays of n - 1, except the
    per-move ``tolerance``, ``gap`` and tangents)."""
    tolerance: np.ndarray      # (n,) blend tolerance of each move (G64 P, else the machine's)
    blend_tolerance: np.ndarray  # (n,) what its blends and biarcs take of it (``build``'s blend_share)
    gap: np.ndarray            # (n,) a connecting rapid before move j (the stream jumps)
    t_start: np.ndarray        # (n,3) tangents at each move's start and end
    t_end: np.ndarray
    phi: np.ndarray            # turn angle at the join
    stop: np.ndarray           # the machine stops there
    kink: np.ndarray           # passes with a speed cap (nearly tangent, an arc involved)
    blend: np.ndarray          # two lines: a circular blend of radius ``blend_radius``
    blend_radius: np.ndarray
    trim: np.ndarray           # tangent distance cut from both moves (blends and biarcs)
    biarc: np.ndarray          # arc corners with a biarc (``_fit_biarcs`` clears those it cannot fit)
    # the fitted biarcs (m of them): their joins, start (the trimmed incoming move's end), joint
    # and end points (m,3), and their two arcs as ``_arc_through`` returns them
    biarc_at: np.ndarray | None = None
    biarc_start: np.ndarray | None = None
    biarc_joint: np.ndarray | None = None
    biarc_end: np.ndarray | None = None
    biarc_arcs: tuple | None = None

    @property
    def trim_in(self) -> np.ndarray:
        """(n,) cut from each move's start."""
        return np.concatenate([[0.0], self.trim])

    @property
    def trim_out(self) -> np.ndarray:
        """(n,) cut from each move's end."""
        return np.concatenate([self.trim, [0.0]])


class _SegmentTable:
    """The tool path's K segments, laid out as four slots per kept move: 0 the connecting rapid
    before it, 1 the move (trimmed by the blends), 2-3 the blend after it (a biarc takes both).
    Which slots exist is decided first, then every field is written straight into the final
    (K,) arrays (no 4-slots-per-move staging copy of the geometry: peak memory)."""
    SLOTS = 4

    def __init__(self, present: np.ndarray, n_angles: int = 0):
        self.present = present.ravel()
        self.order = np.flatnonzero(self.present)              # slot of each segment
        K = len(self.order)
        self.rank = (np.cumsum(self.present) - 1).astype(np.int32 if K < 2 ** 31 else np.int64)
        self.kind = np.zeros(K, np.int8)
        self.p0 = np.zeros((K, 3)); self.e1 = np.zeros((K, 3)); self.n = np.zeros((K, 3))
        self.r0 = np.zeros(K); self.dr = np.zeros(K); self.sweep = np.zeros(K)
        self.rise = np.zeros(K); self.length = np.zeros(K)
        self.motion = np.zeros(K, np.int32); self.feed = np.zeros(K)
        self.rapid = np.zeros(K, bool); self.blend = np.zeros(K, bool)
        self.stop = np.zeros(K, bool); self.cap = np.full(K, np.inf)
        self.tolerance = np.zeros(K, np.float32)
        self.n_angles = n_angles
        self.a0 = np.zeros((K, n_angles)); self.da = np.zeros((K, n_angles))
        self.rotary_only = np.zeros(K, bool)

    def put(self, field_name: str, slots, values):
        """Write values (one per slot, or one for all) into the segments of those slots that exist."""
        ok = self.present[slots]
        v = np.asarray(values)
        if v.ndim and len(v) == len(slots):
            v = v[ok]
        getattr(self, field_name)[self.rank[slots[ok]]] = v

    @property
    def s0(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(self.length)])


def build(motions: np.ndarray, machine, *, program=None, stop_above_rad: float = REVERSAL_RAD,
          blend_share: float = 1.0) -> ToolPath:
    """Tool path of a canonical motion stream (``canon.MOTION_DTYPE``) on ``machine``: the moves
    (feed checks, G64 Q merging, machine frame, arcs), the joins (stops, kinks, blends, biarcs),
    the segment table, then the line marks and the events. ``stop_above_rad``: corners turning
    by more than this stop instead of blending where both moves are at least
    ``SHARP_STOP_MOVES`` x the blend's trim long (the jerk-limited stream's choice: passing the
    tiny blend such a corner gets within the tolerance is slower than stopping there; on a
    polyline of moves as short as the blend, stopping at every vertex is slower).
    ``blend_share``: the blends and biarcs stay within this share of each corner's tolerance
    (the jerk-limited stream's tool path leaves the rest to its filter, whose window pulls the
    path inward on top of the blend); ``blend_tolerance_mm`` stays the whole tolerance, what the
    stream may deviate by."""
    motions = np.asarray(motions)
    if motions.dtype != canon.MOTION_DTYPE:
        raise TypeError("motions must be a canon.MOTION_DTYPE array")
    files = list(getattr(program, "files", []) or [])
    fname = lambda i: files[i] if 0 <= i < len(files) else None  # noqa: E731
    is_move = np.isin(motions["kind"], canon.MOTION_KINDS)
    moves = np.flatnonzero(is_move)
    if len(moves) == 0:
        raise OrthoglideError("the program has no motion", file=fname(0))
    _check_feeds(motions, moves, fname)
    mv = _machine_moves(motions, moves, machine, fname)
    jn = _joins(mv, motions, machine, stop_above_rad, blend_share)
    tab = _segment_table(mv, jn)
    _put_connectors(tab, mv, jn)
    _put_moves(tab, mv, jn, motions)
    _put_stops(tab, mv, jn, machine)
    _put_blends(tab, mv, jn, motions)
    _put_biarcs(tab, mv, jn, motions)
    s0 = tab.s0
    ev, ev_stop, ev_duration = _events(tab, mv, motions, is_move)
    mark_s, mark_line, mark_file = _line_marks(tab, s0, mv, jn, motions, ev, ev_stop)
    tab.stop[-1] = True
    return ToolPath(kind=tab.kind, s0=s0, p0=tab.p0, e1=tab.e1, n=tab.n, r0=tab.r0, dr=tab.dr,
                    sweep=tab.sweep, rise=tab.rise, motion=tab.motion,
                    line=motions["line"][tab.motion].astype(np.int32),
                    file=motions["file"][tab.motion].astype(np.int16),
                    feed_mm_s=tab.feed, rapid=tab.rapid, blend=tab.blend,
                    stop_after=tab.stop, cap_after_mm_s=tab.cap,
                    mark_s=mark_s, mark_line=mark_line, mark_file=mark_file,
                    event_stop=ev_stop, event_motion=ev, event_duration_s=ev_duration,
                    motions=motions, blend_tolerance_mm=tab.tolerance,
                    **(dict(a0=tab.a0, da=tab.da, rotary_only=tab.rotary_only) if tab.n_angles else {}))


def angle_columns(machine) -> list:
    """The canon's start_abc / end_abc columns of the machine's angle coordinates
    (``kinematics.coordinate_names[3:]``: a, b, c are columns 0, 1, 2); none on a 3-D machine."""
    return ["abc".index(n) for n in machine.kinematics.coordinate_names[3:]]


def _check_feeds(motions, moves, fname):
    """Every feed move has a feed rate: programmed F, or a duration (inverse time)."""
    mv = _Rows(motions, moves)
    bad = (mv["kind"] != canon.RAPID) & ~(np.isfinite(mv["feed_mm_s"]) & (mv["feed_mm_s"] > 0)) \
        & ~(np.isfinite(mv["duration_s"]) & (mv["duration_s"] > 0))
    if np.any(bad):
        b = mv[np.flatnonzero(bad)[0]]
        raise OrthoglideError("feed move without a feed rate (F is zero or unset)",
                              file=fname(int(b["file"])), line=int(b["line"]))


def _machine_moves(motions, moves, machine, fname) -> _Moves:
    """The moves (G64 Q runs merged where Q is set) in the machine frame: the tool tip is the
    canonical position minus the tool length offset (G43), the controlled point the tip plus the
    tool's gauge length along the tool axis (``frames``); arcs from ``arcs.geometry``; feeds;
    zero-length moves dropped."""
    n_events_before = np.cumsum(~np.isin(motions["kind"], canon.MOTION_KINDS))
    mv = _Rows(motions, moves)
    absorbed = None
    ends_prog = mv["end"].copy()
    if np.any(np.isfinite(mv["naive_tol_mm"]) & (mv["kind"] == canon.FEED)):
        moves, ends_prog, absorbed = _merge_collinear(motions, moves)
        mv = _Rows(motions, moves)
    offset = mv["tool_offset"]
    starts_prog = mv["start"] - offset
    ends_prog = ends_prog - offset
    centres_prog = mv["center"] - offset

    gauge = frames.gauge_lengths(mv["tool"], machine.gauge_length)
    R = machine.rotation
    A = machine.to_machine(starts_prog, gauge)
    B = machine.to_machine(ends_prog, gauge)
    is_arc = mv["kind"] == canon.ARC
    nm = len(mv)

    kind = np.where(is_arc, ARC, LINE).astype(np.int8)
    p0 = A.copy()
    chord = B - A
    Lc = np.linalg.norm(chord, axis=1)
    e1 = chord / np.where(Lc > 0, Lc, 1.0)[:, None]
    e2 = np.zeros((nm, 3))
    nrm = np.zeros((nm, 3))
    r0 = np.zeros(nm)
    dr = np.zeros(nm)
    sweep = np.zeros(nm)
    rise = np.zeros(nm)
    length = Lc
    if np.any(is_arc):
        ai = np.flatnonzero(is_arc)
        g = arcs.geometry({"start": starts_prog[ai], "end": ends_prog[ai], "center": centres_prog[ai],
                           "plane": mv["plane"][ai], "turns": mv["turns"][ai]})
        ok = g.r0 > ZERO_LENGTH_MM
        ai_ok = ai[ok]
        p0[ai_ok] = machine.to_machine(g.centre[ok], gauge[ai_ok])
        e1[ai_ok], e2[ai_ok], nrm[ai_ok] = g.e1[ok] @ R.T, g.e2[ok] @ R.T, g.axis[ok] @ R.T
        r0[ai_ok], dr[ai_ok] = g.r0[ok], (g.r1 - g.r0)[ok]
        sweep[ai_ok], rise[ai_ok], length[ai_ok] = g.turn_angle[ok], g.rise[ok], g.length_mm[ok]
        kind[ai[~ok]] = LINE                       # degenerate radius: a straight (helix axis) move
    cols = angle_columns(machine)
    a_start, a_end = mv["start_abc"][:, cols], mv["end_abc"][:, cols]
    rotary_only = np.zeros(nm, bool)
    if len(cols):
        # a move of the angles alone (no x, y, z motion) is parametrised by its angle length
        angle_length = np.linalg.norm(a_end - a_start, axis=1)
        rotary_only = (length < ZERO_LENGTH_MM) & (angle_length >= ZERO_LENGTH_MM)
        length = np.where(rotary_only, angle_length, length)
        e1[rotary_only] = 0.0
        kind[rotary_only] = LINE
    feed = np.where(mv["kind"] == canon.RAPID, np.inf, mv["feed_mm_s"])
    inv = np.isfinite(mv["duration_s"]) & (mv["kind"] != canon.RAPID)
    feed = np.where(inv, length / np.where(inv, mv["duration_s"], 1.0), feed)

    idx = np.flatnonzero(length >= ZERO_LENGTH_MM)
    if len(idx) == 0:
        raise OrthoglideError("the program has no motion of non-zero length", file=fname(0))
    # the program-frame copies and chords die with this frame (peak memory)
    return _Moves(motion=moves[idx], kind=kind[idx], p0=p0[idx], e1=e1[idx], e2=e2[idx],
                  n=nrm[idx], r0=r0[idx], dr=dr[idx], sweep=sweep[idx], rise=rise[idx],
                  length=length[idx], feed=feed[idx], A=A[idx], B=B[idx],
                  events_before=n_events_before[moves][idx], absorbed=absorbed,
                  a_start=a_start[idx], a_end=a_end[idx], rotary_only=rotary_only[idx])


def _joins(mv: _Moves, motions, machine, stop_above_rad: float = REVERSAL_RAD, blend_share: float = 1.0) -> _Joins:
    """Each join's fate: a stop (G61/G61.1, an event, a gap, a reversal, a corner too tight to
    blend), smooth, a kink with a speed cap, a blend between lines, or a biarc at an arc corner;
    and the tangent distance each blend trims from both moves."""
    mvk = _Rows(motions, mv.motion)
    kind, length, r0, dr = mv.kind, mv.length, mv.r0, mv.dr
    ev_k = mv.events_before
    # gaps (tool change with a new gauge length, or a stream that jumps): a connecting rapid
    gap = np.zeros(len(mv), bool)
    gap[1:] = np.linalg.norm(mv.A[1:] - mv.B[:-1], axis=1) > ZERO_LENGTH_MM
    turning = mv.turning
    if mv.a_start.shape[1]:
        gap[1:] |= np.linalg.norm(mv.a_start[1:] - mv.a_end[:-1], axis=1) > ZERO_LENGTH_MM
    t_start, t_end = mv.tangents(at_end=False), mv.tangents(at_end=True)

    ptol = mvk["blend_tol_mm"]
    tol = np.where(np.isfinite(ptol) & (ptol > 0), ptol, machine.blend_tolerance_mm)
    tol_b = tol * blend_share            # what the blends and biarcs may take of it
    cosphi = np.clip((t_end[:-1] * t_start[1:]).sum(1), -1.0, 1.0)
    phi = np.arccos(cosphi)
    event_between = ev_k[1:] > ev_k[:-1]
    mode_stop = mvk["path_mode"][:-1] != canon.BLEND
    both_lines = (kind[:-1] == LINE) & (kind[1:] == LINE)
    # a probe move is its own motion in LinuxCNC (the queue is flushed before it, and after it
    # the machine stands where the probe stopped it): stops at both ends, never blended
    probe = mvk["kind"] == canon.PROBE
    # where an angle changes on either side the machine stops: no 5-D blending (docs/machine.md "5-axis planning")
    forced_stop = event_between | mode_stop | gap[1:] | probe[:-1] | probe[1:] | turning[:-1] | turning[1:]
    smooth = phi <= TANGENT_RAD
    # a corner sharper than stop_above_rad between moves long beside the blend the tolerance
    # allows there stops (the moves' own length would not cut that blend short)
    with np.errstate(divide="ignore", invalid="ignore"):
        trim_tol = tol_b[:-1] / (1.0 / np.cos(0.5 * phi) - 1.0) * np.tan(0.5 * phi)
    sharp = (phi > stop_above_rad) & (np.minimum(length[:-1], length[1:]) >= SHARP_STOP_MOVES * trim_tol)
    blendable = both_lines & ~smooth & (phi < REVERSAL_RAD) & ~forced_stop & ~sharp
    kink = ~both_lines & ~smooth & (phi <= ARC_KINK_RAD) & ~forced_stop
    arc_blend = ~both_lines & ~smooth & ~kink & (phi < REVERSAL_RAD) & ~forced_stop & ~sharp
    # blend sizes: tangent distance d from the corner, at most half of either move (and a quarter
    # of an arc's radius, so the arc is nearly straight over it)
    half = np.tan(0.5 * phi)
    radius = np.where(kind == ARC, np.minimum(r0, r0 + dr), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        R_tol = tol_b[:-1] / (1.0 / np.cos(0.5 * phi) - 1.0)
        d_all = np.minimum.reduce([R_tol * half, 0.5 * length[:-1], 0.5 * length[1:],
                                   0.25 * radius[:-1], 0.25 * radius[1:]])
        d = np.where(blendable | arc_blend, d_all, 0.0)
        Rb = np.where(blendable, d / np.where(half > 0, half, 1.0), 0.0)
    too_small = blendable & (Rb * phi < 1e-9)        # a tolerance too tight to blend: stop instead
    blendable &= ~too_small
    arc_blend &= d > 1e-6
    d = np.where(blendable | arc_blend, d, 0.0)
    d = _no_sliver_remainders(d, length)
    with np.errstate(divide="ignore", invalid="ignore"):
        Rb = np.where(blendable, d / np.where(half > 0, half, 1.0), 0.0)
    jn = _Joins(tolerance=tol, blend_tolerance=tol_b, gap=gap, t_start=t_start, t_end=t_end, phi=phi, stop=forced_stop,
                kink=kink, blend=blendable, blend_radius=Rb, trim=d, biarc=arc_blend)
    _fit_biarcs(jn, mv)
    jn.stop = forced_stop | (~smooth & ~blendable & ~kink & ~jn.biarc)
    return jn


def _fit_biarcs(jn: _Joins, mv: _Moves):
    """Arc corners: a biarc between the trimmed ends, the trim halved (up to 8 times) until the
    biarc stays within the tolerance of the corner; corners it cannot fit become stops."""
    ab = np.flatnonzero(jn.biarc)
    if not len(ab):
        jn.biarc_at = ab
        return
    d, tol, B = jn.trim, jn.blend_tolerance, mv.B
    for _ in range(8):
        PA, tA = _move_point(*mv.rows(ab), mv.length[ab] - d[ab])
        PB, tB = _move_point(*mv.rows(ab + 1), d[ab])
        J, arc1, arc2 = _biarc(PA, tA, PB, tB)
        samp = []
        for (isl, cen, a1, a2, _n, r, sw, _L), P0 in ((arc1, PA), (arc2, J)):
            th = np.linspace(0, 1, 17)[None, :] * sw[:, None]
            pts = cen[:, None, :] + r[:, None, None] * (np.cos(th)[..., None] * a1[:, None, :]
                                                        + np.sin(th)[..., None] * a2[:, None, :])
            samp.append(np.where(isl[:, None, None], P0[:, None, :], pts))
        dev = np.min(np.linalg.norm(np.concatenate(samp, 1) - B[ab][:, None, :], axis=2), axis=1)
        ok = (dev <= tol[ab] * (1 + 1e-9)) & (arc1[6] < np.pi) & (arc2[6] < np.pi) \
            & np.isfinite(arc1[5]) & np.isfinite(arc2[5])
        if ok.all():
            break
        d[ab[~ok]] *= 0.5
    bad = ab[~ok]
    jn.biarc[bad] = False
    d[bad] = 0.0
    jn.biarc_at = ab[ok]
    jn.biarc_start, jn.biarc_joint, jn.biarc_end = PA[ok], J[ok], PB[ok]
    jn.biarc_arcs = (tuple(x[ok] for x in arc1), tuple(x[ok] for x in arc2))


def _segment_table(mv: _Moves, jn: _Joins) -> _SegmentTable:
    """Which of each move's four slots exist: a connector after a gap, the move unless its
    blends use it up, a line blend, a biarc's arcs of non-zero length."""
    present = np.zeros((len(mv), _SegmentTable.SLOTS), bool)
    present[np.flatnonzero(jn.gap), 0] = True
    present[:, 1] = mv.length - jn.trim_in - jn.trim_out > 1e-9
    present[np.flatnonzero(jn.blend), 2] = True
    ab = jn.biarc_at
    if len(ab):
        arc1, arc2 = jn.biarc_arcs
        present[ab, 2] = arc1[7] > 0
        present[ab, 3] = arc2[7] > 0
    return _SegmentTable(present, mv.a_start.shape[1])


def _put_connectors(tab: _SegmentTable, mv: _Moves, jn: _Joins):
    """A rapid from where the last move ended to where the next starts, stopping at both ends."""
    cj = np.flatnonzero(jn.gap)
    A, B = mv.A, mv.B
    ci = 4 * cj
    tab.put("p0", ci, B[cj - 1])
    cl = np.linalg.norm(A[cj] - B[cj - 1], axis=1)
    if tab.n_angles:
        # the angles jump too: the connector turns them in step with x, y, z; a connector of
        # the angles alone is parametrised by its angle length
        dA = mv.a_start[cj] - mv.a_end[cj - 1]
        rot = cl < ZERO_LENGTH_MM
        cl = np.where(rot, np.linalg.norm(dA, axis=1), cl)
        tab.put("a0", ci, mv.a_end[cj - 1])
        tab.put("da", ci, dA / cl[:, None])
        tab.put("rotary_only", ci, rot)
    tab.put("e1", ci, (A[cj] - B[cj - 1]) / cl[:, None] if not tab.n_angles
            else np.where(rot[:, None], 0.0, (A[cj] - B[cj - 1]) / cl[:, None]))
    tab.put("length", ci, cl)
    tab.put("motion", ci, mv.motion[cj])
    tab.put("feed", ci, np.inf)
    tab.put("rapid", ci, True)
    tab.put("stop", ci, True)


def _put_moves(tab: _SegmentTable, mv: _Moves, jn: _Joins, motions):
    """Each move: lines start later by their incoming trim; arcs trimmed at either end (arc
    corners) start later on the circle and end earlier. Releases the moves' geometry after."""
    j = np.arange(len(mv))
    d_in, d_out = jn.trim_in, jn.trim_out
    kind, p0, e1, e2, nrm = mv.kind, mv.p0, mv.e1, mv.e2, mv.n
    r0, dr, sweep, rise, length = mv.r0, mv.dr, mv.sweep, mv.rise, mv.length
    is_line = kind == LINE
    rem = length - d_in - d_out
    mi = 4 * j + 1
    tab.put("kind", mi, kind)
    tab.put("p0", mi, np.where(is_line[:, None], mv.A + d_in[:, None] * e1, p0))
    tab.put("e1", mi, e1)
    tab.put("n", mi, nrm)
    tab.put("r0", mi, r0); tab.put("dr", mi, dr); tab.put("sweep", mi, sweep); tab.put("rise", mi, rise)
    tab.put("length", mi, np.where(is_line, np.maximum(rem, 0.0), length))
    tr = np.flatnonzero(~is_line & ((d_in > 0) | (d_out > 0)))
    if len(tr):
        th_in = d_in[tr] * sweep[tr] / length[tr]
        th_out = d_out[tr] * sweep[tr] / length[tr]
        drr = dr[tr] / sweep[tr]
        hr = rise[tr] / sweep[tr]
        cs, sn_ = np.cos(th_in)[:, None], np.sin(th_in)[:, None]
        k = mi[tr]
        tab.put("p0", k, p0[tr] + (hr * th_in)[:, None] * nrm[tr])
        tab.put("e1", k, cs * e1[tr] + sn_ * e2[tr])
        new_sw = sweep[tr] - th_in - th_out
        tab.put("r0", k, r0[tr] + drr * th_in)
        tab.put("dr", k, drr * new_sw)
        tab.put("sweep", k, new_sw)
        tab.put("rise", k, hr * new_sw)
        tab.put("length", k, length[tr] * new_sw / sweep[tr])
    if tab.n_angles:
        # moves along which an angle turns stop at both ends (no trims); the others hold theirs
        rate = (mv.a_end - mv.a_start) / length[:, None]
        tab.put("a0", mi, mv.a_start + d_in[:, None] * rate)
        tab.put("da", mi, rate)
        tab.put("rotary_only", mi, mv.rotary_only)
    tab.put("motion", mi, mv.motion)
    tab.put("feed", mi, mv.feed)
    tab.put("rapid", mi, motions["kind"][mv.motion] == canon.RAPID)
    tab.put("tolerance", mi, jn.tolerance)
    # written: the moves' arc geometry is not needed past here (peak memory)
    mv.p0 = mv.e2 = mv.n = mv.r0 = mv.dr = mv.sweep = mv.rise = None


def _put_stops(tab: _SegmentTable, mv: _Moves, jn: _Joins, machine):
    """Stops after moves (the joins', the last move's, before a connector) and kink speed caps:
    the joint velocity jump over one servo period stays within KINK_ACCEL_SHARE of a_max."""
    nk = len(mv)
    tab.put("stop", 4 * np.arange(nk - 1) + 1, jn.stop)
    tab.put("stop", np.array([4 * (nk - 1) + 1]), True)
    if np.any(jn.kink):
        kj = np.flatnonzero(jn.kink)
        P = mv.B[kj]
        dt = jn.t_start[kj + 1] - jn.t_end[kj]
        if mv.a_end.shape[1]:                     # at fixed angles: the kink is in x, y, z only
            P = np.concatenate([P, mv.a_end[kj]], axis=1)
            dt = np.concatenate([dt, np.zeros_like(mv.a_end[kj])], axis=1)
        with np.errstate(invalid="ignore"):       # unreachable points: the planner reports them
            dv = np.abs(machine.inverse_jacobian(P) @ dt[..., None])[..., 0]
        amin = float(np.min(machine.joint_acceleration_mm_s2))
        cap = KINK_ACCEL_SHARE * amin / (machine.servo_rate_hz * np.max(dv, axis=1))
        tab.put("cap", 4 * kj + 1, cap)
    cj = np.flatnonzero(jn.gap)
    if len(cj):
        tab.put("stop", 4 * (cj - 1) + 1, True)


def _put_blends(tab: _SegmentTable, mv: _Moves, jn: _Joins, motions):
    """Line corners: the circular arc tangent to both lines at the trim distance from the corner."""
    bj = np.flatnonzero(jn.blend)
    e1, B, feed = mv.e1, mv.B, mv.feed
    rapid = motions["kind"][mv.motion] == canon.RAPID
    bi = 4 * bj + 2
    tab.put("kind", bi, ARC)
    u1 = e1[bj]
    Ta = B[bj] - jn.trim[bj][:, None] * u1            # tangent point on the incoming line
    inward = e1[bj + 1] - u1
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    # centre: from Ta perpendicular to u1 towards the inside of the corner
    perp = inward - (inward * u1).sum(1, keepdims=True) * u1
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    Rbj = jn.blend_radius[bj]
    tab.put("p0", bi, Ta + Rbj[:, None] * perp)
    tab.put("e1", bi, -perp)
    tab.put("n", bi, np.cross(-perp, u1))
    tab.put("r0", bi, Rbj)
    tab.put("sweep", bi, jn.phi[bj])
    tab.put("length", bi, Rbj * jn.phi[bj])
    if tab.n_angles:
        tab.put("a0", bi, mv.a_end[bj])           # at fixed angles (turning moves stop)
    tab.put("motion", bi, mv.motion[bj + 1])
    tab.put("feed", bi, np.minimum(feed[bj], feed[bj + 1]))
    tab.put("rapid", bi, rapid[bj] & rapid[bj + 1])
    tab.put("tolerance", bi, jn.tolerance[bj])
    tab.put("blend", bi, True)


def _put_biarcs(tab: _SegmentTable, mv: _Moves, jn: _Joins, motions):
    """Arc corners: the biarc's two arcs (each a line when nearly straight) in slots 2 and 3."""
    ab = jn.biarc_at
    if not len(ab):
        return
    feed = mv.feed
    rapid = motions["kind"][mv.motion] == canon.RAPID
    J, PB = jn.biarc_joint, jn.biarc_end
    for slot, (isl, cen, a1, a2, nn, r, sw, L_), start in ((2, jn.biarc_arcs[0], jn.biarc_start),
                                                           (3, jn.biarc_arcs[1], J)):
        k = 4 * ab + slot
        tab.put("kind", k, np.where(isl, LINE, ARC))
        tab.put("p0", k, np.where(isl[:, None], start, cen))
        chord = np.where(isl[:, None], (J if slot == 2 else PB) - start, 0.0)
        cn = np.linalg.norm(chord, axis=1, keepdims=True)
        tab.put("e1", k, np.where(isl[:, None], chord / np.where(cn > 0, cn, 1.0), a1))
        tab.put("n", k, np.where(isl[:, None], 0.0, nn))
        tab.put("r0", k, np.where(isl, 0.0, r))
        tab.put("sweep", k, np.where(isl, 0.0, sw))
        tab.put("length", k, L_)
        if tab.n_angles:
            tab.put("a0", k, mv.a_end[ab])
        tab.put("motion", k, mv.motion[ab + 1])
        tab.put("feed", k, np.minimum(feed[ab], feed[ab + 1]))
        tab.put("rapid", k, rapid[ab] & rapid[ab + 1])
        tab.put("tolerance", k, jn.tolerance[ab])
        tab.put("blend", k, True)


def _events(tab: _SegmentTable, mv: _Moves, motions, is_move):
    """Each event (dwell, pause, end, tool or spindle change) at the stop before the next kept
    move, or at the end: (event motions, index into s0 of their stop, dwell time)."""
    ev = np.flatnonzero(~is_move)
    ev_stop = np.empty(len(ev), np.intp)
    ev_dur = np.zeros(len(ev))
    if len(ev):
        nk = len(mv)
        order = tab.order
        next_kept = np.searchsorted(mv.motion, ev)       # first kept move after the event
        # the first segment of kept move j or its connector; blends after move j-1 carry slot
        # j-1 but execute move j: the stop is before any blend
        seg_start_of = np.full(nk + 1, len(order), np.intp)
        first_slot = np.full(nk, len(order), np.intp)
        np.minimum.at(first_slot, order // 4, np.arange(len(order)))
        seg_start_of[:nk] = first_slot
        ev_stop = seg_start_of[next_kept]
        d_ = motions["duration_s"][ev]
        ev_dur = np.where((motions["kind"][ev] == canon.DWELL) & np.isfinite(d_), np.maximum(d_, 0), 0.0)
    return ev, ev_stop, ev_dur


def _line_marks(tab: _SegmentTable, s0, mv: _Moves, jn: _Joins, motions, ev, ev_stop):
    """Where every source line starts along s, sorted: events at their stop (first: at a stop
    the move that follows the event owns the samples after it), each kept move at its first
    segment, and the lines a G64 Q run absorbed projected onto the merged line."""
    mot = mv.motion
    uniq, first_idx = np.unique(tab.motion, return_index=True)   # first segment of each move
    pos = np.clip(np.searchsorted(uniq, mot), 0, len(uniq) - 1)
    first_seg_of_kept = np.where(uniq[pos] == mot, first_idx[pos], -1)
    have = first_seg_of_kept >= 0
    mark_s = [s0[first_seg_of_kept[have]]]
    mark_line = [motions["line"][mot[have]]]
    mark_file = [motions["file"][mot[have]]]
    if mv.absorbed is not None:
        d_in, d_out = jn.trim_in, jn.trim_out
        g_first, g_last = mv.absorbed
        # runs of more than one move whose first is kept (not dropped as zero length): the kept
        # move's position i, its absorbed motions g in order
        at = np.clip(np.searchsorted(mot, g_first), 0, len(mot) - 1)
        use = (g_last > g_first) & (mot[at] == g_first)
        counts = (g_last - g_first)[use]
        i = np.repeat(at[use], counts)
        g0 = np.repeat(g_first[use], counts)
        g = g0 + 1 + (np.arange(len(g0)) - np.repeat(np.cumsum(counts) - counts, counts))
        base = s0[first_seg_of_kept[i]] + d_in[i]
        off = np.linalg.norm(motions["start"][g] - motions["start"][g0], axis=1)
        mark_s.append(base + np.minimum(off, mv.length[i] - d_in[i] - d_out[i]))
        mark_line.append(motions["line"][g].astype(np.int64))
        mark_file.append(motions["file"][g].astype(np.int64))
    if len(ev):
        mark_s.insert(0, s0[ev_stop]); mark_line.insert(0, motions["line"][ev])
        mark_file.insert(0, motions["file"][ev])
    ms = np.concatenate(mark_s)
    ml = np.concatenate(mark_line).astype(np.int64)
    mf = np.concatenate(mark_file).astype(np.int64)
    o = np.argsort(ms, kind="stable")
    return ms[o], ml[o], mf[o]
