"""Stock removal on a table machine (``kinematics/table.py``), in the part frame.

On the Orthoglide with a rotary table the tool keeps machine +Z as its axis while the table turns
the part. Everything here happens in the part frame, the frame of the program's x, y, z (tool
centre point control) and of the stock: the tool point is the programmed xyz, and the tool axis is
machine +Z carried back through the table's rotation. With the table's ``Q = r + d + R_t (R_c
(w - r) - d)`` (part point w -> machine point Q at tilt and turn angles), a machine-frame vector v
is the part-frame vector ``M v``, M = (R_t R_c)^T = R_c^T R_t^T (``OrthoglideTable.part_rotation``); the tool axis in
the part frame is ``M e_z``, LinuxCNC's R(theta)^T e_z.

A move is a path of tool poses: the programmed xyz moves along lines (arcs as chords of
``arc_tolerance_mm`` sagitta, as in ``segments.py``), the angles linearly with it (canon's
``start_abc`` -> ``end_abc``), and each pose's part-frame tip is the kinematics' own
``tool_point_in_part`` (``part_point(tool_point(X), angles)``): the programmed xyz under TCP, and
in identity mode (``table.mode``) the machine-frame point carried into the turning part, a spiral
when the angles turn while xyz moves (a circle about the axis for a pure rotary move). A move at fixed angles is one convex hull of the (rotated) tool at its
two ends: exact, as in 3-axis work (a tilted cylinder along a line). A move that turns the table
is cut into poses, and its sweep is the union of the hulls of the tool at consecutive poses.

Why that encloses the true sweep, and by how much it may exceed it (``rotation_error_mm``): let P
be the polyhedral tool (tip at the origin), Delta the sum of the angle changes over one step (rad),
rho0 = max |x| over P, c a point on the tool axis (the middle of its height) and rho_c = max |x - c|.
The rotation from one pose to the next turns by at most Delta, so ||M(s) - M(s')|| <= Delta and
|d^2/ds^2 M(s) x| <= Delta^2 |x| (two rotations at constant rates).

* Under: a point p(s) + M(s) x of the tool between two poses is within Delta^2 rho0 / 8 (the linear
  interpolation error of M(s) x) of p(s) + ((1 - s) M0 + s M1) x, which the hull holds. So the tool
  is first grown by eps = Delta^2 rho0 / 8: scaled about c by k = 1 + eps / r_in (r_in the distance
  from c to the nearest face of P), which pushes every face out by at least eps. The hulls of the
  grown tool then hold the whole swept tool.
* Over: a hull point (1 - s) a + s b (a, b the grown tool at the two poses, from points x and x')
  lies within Delta^2 |c| / 8 + Delta k rho_c / 2 of the grown tool at pose s, and the grown tool
  lies within (k - 1) rho_c of P.

In identity mode the tip p(s) = M(s) (Q(s) - q0) + R_c(s)^T d - part offset, with Q(s) the
machine-frame tool point (linear in s), q0 = r + d, is not linear: |p''| <= Delta^2 R + 2 Delta
|Delta Q| per step, R = max |Q - q0| + |d| over the move (at its ends: |Q - q0| is convex along a
line). Per step that is Delta^2 S with S = R + 2 |Q1 - Q0| / (total turn) (``tip_spiral_mm``), so
the tips' chords stand within Delta^2 S / 8 of the tip: the growth eps and the over bound each
take that too (eps = Delta^2 (rho0 + S) / 8, and Delta^2 (|c| + S) / 8 in the excess below), with S
rounded up to whole mm. Under TCP S = 0: the bound and the poses are unchanged.

The step is the largest Delta whose excess Delta k rho_c / 2 + Delta^2 (|c| + S) / 8 + (k - 1) rho_c is
at most half the tool tolerance; the polygonal tool takes the other half (``tool_solid``), so the
simulated sweep encloses the real one and exceeds it by at most ``tool_tolerance_mm``. The pose
count of a move is ceil(total angle change / step). A 6 mm flat end mill with 8 mm flutes at a
0.05 mm tolerance: about 0.6 deg per pose.

For the removal the cutter is first cut off across its axis above the highest the stock can reach
along it over the move (``_CutterTrim``): nothing above removes material, and the shorter tool
takes longer steps (the turning test: 1772 pose hulls instead of 2480).

The moment checks (RAPID_INTO_STOCK, SPINDLE_OFF_CUT, HOLDER_COLLISION, PLUNGE_FLAT) ask what they
ask in ``moments.py``, of these sweeps in the part frame: the material still there is the stock
minus the cuts made before (the latest first, cleared at the contact threshold, ``timeline.py``). The
stock's convex hull screens the sweeps: a sweep beyond one of its face planes meets no material.
The material-top screen and the run merging of ``removal.py`` assume a vertical tool and are not used.

The fit (``check_fit``): at every table orientation the program visits, sampled along the moves
that turn the table (``FIT_SAMPLE_MM``), the stock and the machine file's fixture box, carried
into the machine frame by the table (``machine_point``: its geometry, the same in both modes),
must lie inside the workspace cube.
"""
from __future__ import annotations

import math
import time

import numpy as np

from .. import canon
from ..checks.findings import ERROR, WARNING, Finding
from ..kinematics.table import DEG, OrthoglideTable
from ..machine import Machine
from .fit import FACE_NAMES, fit_points
from .moments import (CONTACT_MM3, TIP_AREA_MM2, TIP_CONTACT_MM, TIP_HALF_MM, TIP_POINTS, MomentFindings,
                      Plunges, descents, end_face_points, plunge_depth, ramp_depth_mm, tip_decides)
from .removal import SimResult
from .segments import ARC_TOLERANCE_MM, file_name, motion_segments, tool_for, with_a_tool
from .solids import cut_off, revolution_count, revolve_profile, tool_solid
from .stock import Stock, tool_tolerance_for
from .timeline import Timeline
from .workers import subtract_unions, union_hulls

FIT_SAMPLE_MM = 0.01   # the fit's orientations sampled so the stock's path between them bulges no more
ROTATION_SHARE = 0.5   # of the tool tolerance, for the pose steps; the polygonal tool takes the rest
ABC = {"a": 0, "b": 1, "c": 2}


# ----------------------------------------------------------------------------- frames and poses
def tool_axis_in_part(table: OrthoglideTable, angles_deg) -> np.ndarray:
    """The tool's axis (machine +Z) in the part frame at table angles (N, k) deg, unit (N, 3)."""
    return table.part_rotation(angles_deg)[:, :, 2]


def table_angles(table: OrthoglideTable, abc: np.ndarray) -> np.ndarray:
    """The table's own angle columns (N, k) of canon A, B, C values (N, 3)."""
    return np.asarray(abc, float)[:, [ABC[n] for n in table.angle_names]]


def face_planes(points: np.ndarray):
    """Outward unit normals n (F, 3) and offsets d (F,) of the convex hull's facets, n x <= d
    inside (qhull's, which merges coplanar facets: a sliver triangle's normal would be noise)."""
    from scipy.spatial import ConvexHull
    eq = ConvexHull(points).equations
    return eq[:, :3], -eq[:, 3]


class PoseBound:
    """The geometry of a polyhedral tool part (points, tip at the origin, axis +z) that the pose
    step rests on (module docstring): rho0, the axis centre c, rho_c and the inradius about c."""

    def __init__(self, points: np.ndarray):
        z = points[:, 2]
        self.centre = np.array([0.0, 0.0, 0.5 * (z.min() + z.max())])
        self.rho0 = float(np.linalg.norm(points, axis=1).max())
        self.rho_c = float(np.linalg.norm(points - self.centre, axis=1).max())
        n, d = face_planes(points)
        self.inradius = float(np.min(d - n @ self.centre))
        self.points = points

    def growth(self, step_rad: float, spiral_mm: float = 0.0) -> float:
        """k - 1: the scale about c that grows the tool by eps = step^2 (rho0 + S) / 8 on every
        face (S the tip's spiral term, module docstring; 0 under TCP)."""
        return step_rad ** 2 * (self.rho0 + spiral_mm) / 8.0 / self.inradius

    def rotation_error_mm(self, step_rad: float, spiral_mm: float = 0.0) -> float:
        """How far the hulls of consecutive poses, one step apart, may stand outside the swept tool."""
        k1 = self.growth(step_rad, spiral_mm)
        return (step_rad * (1 + k1) * self.rho_c / 2
                + step_rad ** 2 * (np.linalg.norm(self.centre) + spiral_mm) / 8 + k1 * self.rho_c)

    def max_step_rad(self, error_mm: float, spiral_mm: float = 0.0) -> float:
        """The largest step whose rotation error is at most ``error_mm`` (bisection: it grows
        with the step)."""
        lo, hi = 0.0, 2 * error_mm / self.rho_c + 1e-12
        while self.rotation_error_mm(hi, spiral_mm) < error_mm and hi < math.pi:
            lo, hi = hi, 2 * hi
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.rotation_error_mm(mid, spiral_mm) <= error_mm else (lo, mid)
        return min(lo, math.pi / 4)

    def spiral_step_rad(self, error_mm: float, spiral_mm: float) -> tuple[float, float]:
        """(step, S') for a tip spiral term S: S rounded up to whole mm (a larger S only shortens
        the step), so one bisection serves every move of about that radius."""
        key = (error_mm, math.ceil(spiral_mm))
        cache = self.__dict__.setdefault("_spiral_steps", {})
        if key not in cache:
            cache[key] = self.max_step_rad(error_mm, float(key[1]))
        return cache[key], float(key[1])

    def grown(self, step_rad: float, spiral_mm: float = 0.0) -> np.ndarray:
        return self.centre + (1.0 + self.growth(step_rad, spiral_mm)) * (self.points - self.centre)


# ------------------------------------------------------------------------------------ segments
def table_segments(motions, table: OrthoglideTable, tools: dict, arc_tolerance_mm: float):
    """``segments.motion_segments`` (tips in the part frame) with the table angles at both ends of
    each segment (N, k) deg: lines and arcs move the angles linearly with their parameter."""
    seg = with_a_tool(motion_segments(motions, arc_tolerance_mm), tools)
    m = seg.motion
    n = len(m)
    first = np.flatnonzero(np.r_[True, m[1:] != m[:-1]]) if n else np.zeros(0, int)
    count = np.diff(np.r_[first, n])
    j = np.arange(n) - np.repeat(first, count)
    per = np.repeat(count, count)
    a0 = table_angles(table, motions["start_abc"][m])
    a1 = table_angles(table, motions["end_abc"][m])
    t0, t1 = (j / per)[:, None], ((j + 1) / per)[:, None]
    return seg, a0 + t0 * (a1 - a0), a0 + t1 * (a1 - a0)


def tip_spiral_mm(table: OrthoglideTable, seg, ang0, ang1) -> tuple[np.ndarray, np.ndarray]:
    """Per segment (N,) each: R, a bound on the part-frame tip's distance from the rotation point
    r along it, and S, its spiral term (module docstring); both 0 under TCP, where the tip is the
    programmed point and moves on the segment's line, and on segments that do not turn."""
    n = len(seg)
    if table.mode == "tcp" or not n:
        return np.zeros(n), np.zeros(n)
    Q0 = table.tool_point(np.column_stack([seg.start, ang0]))
    Q1 = table.tool_point(np.column_stack([seg.end, ang1]))
    q0 = table.tilt_centre_mm
    R = (np.maximum(np.linalg.norm(Q0 - q0, axis=1), np.linalg.norm(Q1 - q0, axis=1))
         + float(np.linalg.norm(table.offset_mm)))
    turn = np.sum(np.abs(ang1 - ang0), axis=1) * DEG
    turns = turn > 0
    S = np.where(turns, R + 2 * np.linalg.norm(Q1 - Q0, axis=1) / np.where(turns, turn, 1.0), 0.0)
    return np.where(turns, R, 0.0), S


class Sweeps:
    """The sweep pieces of one tool part (cutter, shank or holder) over the segments, in order:
    each piece the hull of ``points[offsets[g]:offsets[g + 1]]`` (two poses of the tool), with its
    box and segment. Built only for the segments asked for. ``spiral`` (N,): each segment's tip
    spiral term S (``tip_spiral_mm``), whose poses are then stepped for ``error_mm``."""

    def __init__(self, seg, ang0, ang1, table, parts: dict, steps: dict, which: np.ndarray, trim=None,
                 spiral=None, error_mm: float = 0.0):
        pts, offs, owner = [], [0], []
        for k in which.tolist():
            t = int(seg.tool[k])
            P, bound = parts.get(t, (None, None))
            if P is None:
                continue
            turn = float(np.sum(np.abs(ang1[k] - ang0[k]))) * DEG
            S = float(spiral[k]) if spiral is not None else 0.0

            def posed(P, bound, step):
                s_mm = 0.0
                if S > 0 and turn > 0:
                    step, s_mm = bound.spiral_step_rad(error_mm, S)
                n = max(1, math.ceil(turn / step - 1e-9)) if turn > 0 else 1
                u = np.linspace(0.0, 1.0, n + 1)[:, None]
                ang = ang0[k] + u * (ang1[k] - ang0[k])
                # the tip in the part frame: the programmed point under TCP, a spiral in identity mode
                tips = table.tool_point_in_part(np.column_stack([seg.start[k] + u * (seg.end[k] - seg.start[k]), ang]))
                M = table.part_rotation(ang)
                return n, tips, M, (bound.grown(turn / n, s_mm) if turn > 0 else P), s_mm
            n, tips, M, P_k, s_mm = posed(P, bound, steps[t])
            if trim is not None:
                # the cutter cut off where it provably meets no stock: fewer poses, smaller hulls
                cut = trim.variant(t, trim.height(tips, M[:, :, 2], turn / n, s_mm))
                if cut is not None:
                    cand = posed(*cut[1:])
                    if trim.height(cand[1], cand[2][:, :, 2], turn / cand[0], cand[4]) <= cut[0]:
                        n, tips, M, P_k, s_mm = cand
            poses = tips[:, None, :] + np.einsum("nij,pj->npi", M, P_k)       # (n + 1, |P|, 3)
            for i in range(n):
                pts.append(poses[i:i + 2].reshape(-1, 3))
                offs.append(offs[-1] + 2 * len(P_k))
                owner.append(k)
        self.points = np.vstack(pts) if pts else np.zeros((0, 3))
        self.offsets = np.asarray(offs, dtype=np.int64)
        self.segment = np.asarray(owner, dtype=np.int64)
        G = len(self.segment)
        if G:
            self.lo = np.minimum.reduceat(self.points, self.offsets[:-1], axis=0)
            self.hi = np.maximum.reduceat(self.points, self.offsets[:-1], axis=0)
        else:
            self.lo = self.hi = np.zeros((0, 3))

    def __len__(self):
        return len(self.segment)

    def piece(self, g: int) -> np.ndarray:
        return self.points[self.offsets[g]:self.offsets[g + 1]]

    def subset(self, keep: np.ndarray) -> "Sweeps":
        out = Sweeps.__new__(Sweeps)
        idx = np.flatnonzero(keep)
        n_pts = np.diff(self.offsets)[idx]
        rows = np.repeat(self.offsets[idx] - np.r_[0, np.cumsum(n_pts)[:-1]], n_pts) + np.arange(n_pts.sum())
        out.points, out.offsets = self.points[rows], np.r_[0, np.cumsum(n_pts)].astype(np.int64)
        out.segment, out.lo, out.hi = self.segment[idx], self.lo[idx], self.hi[idx]
        return out


class _CutterTrim:
    """The cutter cut off by a plane across its axis where it provably meets no stock. A tool
    point x at pose s lies (x_z) along the axis a(s) from the tip p(s), and the stock lies within
    need(s) = max over its hull's vertices w of (w - p(s)) . a(s): a point above that is outside
    the stock, so only the cutter below removes anything. Along a piece, with p linear and a
    turning by Delta, f_w(s) = (w - p(s)) . a(s) has |f''| <= 2 |dp| Delta + D Delta^2 (D the
    largest |w - p|), so need(s) stays within that / 8 of its largest value at the poses. The cut
    height is that bound rounded up to ``STEP_MM`` (one solid per height and tool); the poses are
    then recounted for the shorter tool and the bound checked again on them."""

    STEP_MM = 0.5

    def __init__(self, stock: Stock, parts: dict, error_mm: float):
        from scipy.spatial import ConvexHull
        V = np.asarray(stock.solid.to_mesh64().vert_properties)[:, :3]
        self.V = V[ConvexHull(V).vertices]
        self.parts, self.error_mm, self.cache = parts, error_mm, {}

    def height(self, tips, axes, step_rad: float, spiral_mm: float = 0.0) -> float:
        """The highest the stock reaches along the tool axis above the tip over the poses (a
        spiralling tip: |p'| <= max(chord, step S), |p''| <= step^2 S per pose step)."""
        f = self.V @ axes.T - np.einsum("ij,ij->i", tips, axes)[None, :]          # (vertices, poses)
        D = float(np.max(np.linalg.norm(self.V[:, None, :] - tips[None, :, :], axis=2)))
        dp = float(np.linalg.norm(tips[1] - tips[0])) if len(tips) > 1 else 0.0
        dp = max(dp, step_rad * spiral_mm)
        return float(f.max()) + (2 * dp * step_rad + D * step_rad ** 2 + spiral_mm * step_rad ** 2) / 8

    def variant(self, tool: int, height: float):
        """(cut height, points, bound, step) of the cutter cut off at ``height`` rounded up, None
        when that leaves it whole."""
        P, bound = self.parts[tool]
        k = max(1, math.ceil(height / self.STEP_MM - 1e-9))
        if k * self.STEP_MM >= P[:, 2].max() - 1e-9:
            return None
        key = (tool, k)
        if key not in self.cache:
            Pk = cut_off(P, k * self.STEP_MM)
            b = PoseBound(Pk)
            self.cache[key] = (k * self.STEP_MM, Pk, b, b.max_step_rad(self.error_mm))
        return self.cache[key]


class _ConvexScreen:
    """The stock's convex hull as face planes: a point set wholly beyond one plane meets no stock."""

    def __init__(self, stock: Stock):
        V = np.asarray(stock.solid.to_mesh64().vert_properties)[:, :3]
        self.n, self.d = face_planes(V)
        self.box = stock.box_mm

    def apart(self, sw: Sweeps, eps: float = 1e-7) -> np.ndarray:
        """Per piece: it provably meets no stock (box apart, or beyond a face plane)."""
        out = np.any(sw.hi <= self.box[:3] + eps, axis=1) | np.any(sw.lo >= self.box[3:] - eps, axis=1)
        todo = np.flatnonzero(~out)
        for a in range(0, len(todo), 512):
            g = todo[a:a + 512]
            n_pts = np.diff(sw.offsets)[g]
            rows = np.repeat(sw.offsets[g] - np.r_[0, np.cumsum(n_pts)[:-1]], n_pts) + np.arange(n_pts.sum())
            h = sw.points[rows] @ self.n.T                                     # (points, planes)
            lowest = np.minimum.reduceat(h, np.r_[0, np.cumsum(n_pts)[:-1]], axis=0)
            out[g] = np.any(lowest >= self.d + eps, axis=1)
        return out


class _PartTimeline(Timeline):
    """``timeline.Timeline``'s material-at-this-moment question over the part-frame cutter pieces
    (no material-top screen: it assumes a vertical tool)."""

    def __init__(self, stock: Stock, cuts: Sweeps):
        self.stock, self.cuts, self._hulls = stock, cuts, {}
        self.lo, self.hi = cuts.lo, cuts.hi

    def clear(self, lo, hi, before_group: int) -> bool:
        return False

    def hull(self, g):
        h = self._hulls.get(g)
        if h is None:
            import manifold3d as mf
            h = self._hulls[g] = mf.Manifold.hull_points(self.cuts.piece(g))
        return h


# ------------------------------------------------------------------------------------- simulate
def simulate(motions, tools: dict, stock: Stock, machine: Machine, *, progress=None, workers: int = 2,
             tool_tolerance_mm: float | None = None, arc_tolerance_mm: float = ARC_TOLERANCE_MM,
             files=None, chunk_sweeps: int = 256, tool_sources: dict | None = None) -> SimResult:
    """``removal.simulate`` for a table machine: the removal and the moment checks in the part
    frame (module docstring). Probe moves are not cut (nor ended where they trip: not done on a
    table machine). The default tool tolerance is ``stock.tool_tolerance_for``'s, from the cut
    depth below the stock top along the part's Z, as in 3-axis work."""
    t_start = time.perf_counter()
    if isinstance(motions, canon.Program):
        files = files or motions.files
        motions = motions.motions
    table = machine.kinematics
    seg, ang0, ang1 = table_segments(motions, table, tools, arc_tolerance_mm)
    if tool_tolerance_mm is None:
        tool_tolerance_mm = tool_tolerance_for(seg, stock.box_mm, tools)
    turns = len(seg) and bool(np.any(np.abs(ang1 - ang0) > 0))
    poly_tol = tool_tolerance_mm * (1 - ROTATION_SHARE) if turns else tool_tolerance_mm
    used = sorted({int(t) for t in np.unique(seg.tool)}) if len(seg) else []
    solids = {t: tool_solid(tool_for(tools, t), poly_tol) for t in used}
    parts = {}
    for name in ("cutter", "shank", "holder"):
        parts[name] = {t: (getattr(s, f"{name}_points"), PoseBound(getattr(s, f"{name}_points")))
                       for t, s in solids.items() if getattr(s, f"{name}_points") is not None}
    # what holds the tool, above its modelled top, as far as the stock reaches: it goes in where
    # the whole tool sinks into the material (moments.moment_checks' "spindle side")
    span = float(np.linalg.norm(stock.box_mm[3:] - stock.box_mm[:3])) + 1.0
    parts["spindle"] = {}
    for t, s in solids.items():
        P = revolve_profile([(s.top_radius_mm, s.top_mm), (s.top_radius_mm, s.top_mm + span)],
                            revolution_count(s.top_radius_mm, s.tolerance_mm))
        parts["spindle"][t] = (P, PoseBound(P))
    # the tip alone (whatever the tool's shape) and a flat end mill's end face: what the rapid,
    # spindle-off and plunge checks judge by (moments.TIP_POINTS, moments.plunge_depth)
    parts["tip"] = {t: (TIP_POINTS, PoseBound(TIP_POINTS)) for t in solids}
    parts["face"] = {t: (end_face_points(s), PoseBound(end_face_points(s))) for t, s in solids.items()
                     if s.tool.shape == "flat"}
    steps = {name: {t: b.max_step_rad(tool_tolerance_mm * ROTATION_SHARE) for t, (_, b) in p.items()}
             for name, p in parts.items()}
    screen = _ConvexScreen(stock)
    moving = np.any(np.abs(seg.end - seg.start) > 1e-12, axis=1) | np.any(np.abs(ang1 - ang0) > 1e-12, axis=1)
    # a sweep's box: the tips' box widened by the tool's reach from its tip, whatever its axis
    rho0 = {t: max(p[t][1].rho0 for p in parts.values() if t in p) for t in used}
    reach = np.array([rho0[int(t)] for t in seg.tool]) if len(seg) else np.zeros(0)
    # the tips' part-frame ends (the programmed points under TCP); a spiralling tip (identity
    # mode, a turning segment) stays within R of the rotation point: |p + part offset| <= R
    radius, spiral = tip_spiral_mm(table, seg, ang0, ang1)
    p0 = table.tool_point_in_part(np.column_stack([seg.start, ang0])) if len(seg) else seg.start
    p1 = table.tool_point_in_part(np.column_stack([seg.end, ang1])) if len(seg) else seg.end
    ball = (radius > 0)[:, None]
    lo = np.where(ball, -table.part_offset_mm - radius[:, None], np.minimum(p0, p1)) - reach[:, None]
    hi = np.where(ball, -table.part_offset_mm + radius[:, None], np.maximum(p0, p1)) + reach[:, None]
    near = np.all(lo < stock.box_mm[3:], axis=1) & np.all(hi > stock.box_mm[:3], axis=1)
    keep = near & moving & (seg.kind != canon.PROBE)
    trim = _CutterTrim(stock, parts["cutter"], tool_tolerance_mm * ROTATION_SHARE)
    cut_all = Sweeps(seg, ang0, ang1, table, parts["cutter"], steps["cutter"], np.flatnonzero(keep), trim,
                     spiral, tool_tolerance_mm * ROTATION_SHARE)
    cuts = cut_all.subset(~screen.apart(cut_all))
    # ---- removal: the union of the cutter pieces, in chronological chunks, off the stock
    clip_lo, clip_hi = stock.box_mm[:3] - 0.5, stock.box_mm[3:] + 0.5
    jobs = [(cuts.points[cuts.offsets[a]:cuts.offsets[min(a + chunk_sweeps, len(cuts))]],
             cuts.offsets[a:min(a + chunk_sweeps, len(cuts)) + 1] - cuts.offsets[a], clip_lo, clip_hi)
            for a in range(0, len(cuts), chunk_sweeps)]
    part, worker_peak_mb = subtract_unions(stock.solid, union_hulls, jobs, workers, progress)
    if progress:
        progress(len(jobs) + 1, len(jobs) + 1)
    findings = _moment_checks(seg, ang0, ang1, keep, table, parts, steps, solids, cuts, screen, stock,
                              machine.max_ramp_angle_deg, files, tool_sources or {}, spiral,
                              tool_tolerance_mm * ROTATION_SHARE, p1 - p0)
    stock_volume, part_volume = stock.volume_mm3, float(part.volume())
    bb = np.asarray(part.bounding_box(), float) if not part.is_empty() else np.full(6, np.nan)
    return SimResult(part=part, stock=stock, stock_volume_mm3=stock_volume, part_volume_mm3=part_volume,
                     removed_volume_mm3=stock_volume - part_volume, part_bbox_mm=bb, findings=findings,
                     segments=len(seg), cutting_segments=int(keep.sum()), sweeps=len(cuts),
                     tool_tolerance_mm=tool_tolerance_mm, arc_tolerance_mm=arc_tolerance_mm,
                     elapsed_s=time.perf_counter() - t_start, worker_peak_mb=worker_peak_mb)


def _moment_checks(seg, ang0, ang1, keep, table, parts, steps, solids, cuts: Sweeps, screen, stock,
                   max_ramp_deg, files, tool_sources, spiral, error_mm, chord):
    """RAPID_INTO_STOCK, SPINDLE_OFF_CUT, HOLDER_COLLISION and PLUNGE_FLAT in the part frame, as
    ``moments.moment_checks`` words them; a segment is judged against the cuts of the segments
    strictly before it. A finding's volume is the material met by the first piece of the sweep
    (two consecutive poses) that meets any: at least that much is met."""
    import manifold3d as mf
    timeline = _PartTimeline(stock, cuts)
    before = np.searchsorted(cuts.segment, np.arange(len(seg)), side="left")   # cut pieces before each
    found = MomentFindings(seg, stock, files, tool_sources)
    add = found.add

    def met(part, k, thr=CONTACT_MM3):
        """Material (mm^3) still there that the ``part`` of the tool meets along segment k: that
        in the first sweep piece (two poses) that meets more than the threshold ``thr``, piece by
        piece (one union of a turning move's pieces costs more than the pieces one by one)."""
        if int(seg.tool[k]) not in parts[part]:
            return 0.0
        sw = Sweeps(seg, ang0, ang1, table, parts[part], steps[part], np.array([k]), spiral=spiral,
                    error_mm=error_mm)
        for g in np.flatnonzero(~screen.apart(sw)).tolist():
            v = timeline.material_met(mf.Manifold.hull_points(sw.piece(g)), sw.lo[g], sw.hi[g], int(before[k]), thr)
            if v > thr:
                return v
        return 0.0

    def tip_through(k) -> float:
        """How far (mm, at least) the tip runs through material along segment k, where that
        decides (``moments.tip_decides``), else 0."""
        if not tip_decides(seg.tool[k], solids, tool_sources, stock):
            return 0.0
        return met("tip", k, TIP_AREA_MM2 * TIP_CONTACT_MM) / TIP_AREA_MM2

    def where(k):
        a = ", ".join(f"{n.upper()}{v:.3f}" for n, v in zip(table.angle_names, ang0[k]))
        return (f"X{seg.start[k][0]:.3f} Y{seg.start[k][1]:.3f} Z{seg.start[k][2]:.3f} ({a}) to "
                f"X{seg.end[k][0]:.3f} Y{seg.end[k][1]:.3f} Z{seg.end[k][2]:.3f}")

    # shank and holder first: where they meet material under an assumed flute length, the
    # material the simulation leaves above the flutes may not be there, and what later meets it
    # rests on that assumption (as in moments.moment_checks)
    fed = keep & (seg.kind != canon.RAPID) & (seg.kind != canon.PROBE)
    hitting = False
    for k in np.flatnonzero(fed).tolist():
        hit = None
        for part in ("shank", "holder", "spindle"):
            v = met(part, k)
            if v:
                hit = (part, v)
                break
        if hit and not hitting:
            sol = solids[int(seg.tool[k])]
            name = hit[0] if hit[0] != "spindle" else f"spindle side (above the tool's modelled {sol.top_mm:g} mm)"
            add("HOLDER_COLLISION", ERROR, k, f"the {name} of T{sol.tool.number} meets at least {hit[1]:.3f} mm^3 of "
                                              f"material along the feed from {where(k)} (flute length "
                                              f"{sol.reach_mm:.3f} mm; part frame)", name)
        hitting = hit is not None
        if hit and found.deep_assumed is None and "flute length" in getattr(
                tool_sources.get(int(seg.tool[k])), "assumed", ("flute length",)):
            found.deep_assumed = k
    reported = set()
    for k in np.flatnonzero(keep & (seg.kind == canon.RAPID)).tolist():
        if int(seg.motion[k]) in reported:
            continue
        for part in ("cutter", "shank", "holder"):
            v = met(part, k)
            if v:
                reported.add(int(seg.motion[k]))
                tip = tip_through(k) if part == "cutter" else 0.0
                add("RAPID_INTO_STOCK", ERROR, k, f"rapid from {where(k)} meets at least {v:.3f} mm^3 of material "
                                                  f"still there (the {part} of T{int(seg.tool[k])}; part frame)"
                    + (f"; its tip runs at least {tip:.3f} mm through it, whatever the tool's shape" if tip else ""),
                    part, known=("shape",) if tip else ())
                break
    stopped = seg.spindle_rpm == 0
    stretch = np.cumsum(np.r_[True, stopped[1:] != stopped[:-1]]) if len(seg) else np.zeros(0, int)
    done = set()
    for k in np.flatnonzero(fed & stopped).tolist():
        if int(stretch[k]) in done:
            continue
        v = met("cutter", k)
        if v:
            done.add(int(stretch[k]))
            last = int(seg.line[np.flatnonzero(stretch == stretch[k])[-1]])
            tip = tip_through(k)
            add("SPINDLE_OFF_CUT", ERROR, k, f"feed removes at least {v:.3f} mm^3 of material with the spindle "
                                             f"stopped (it stays stopped through line {last})"
                + (f"; its tip runs at least {tip:.3f} mm through it, whatever the tool's shape" if tip else ""),
                known=("shape",) if tip else ())
    # flat end mills going down their own axis steeper than the machine allows, judged by the new
    # material under the end face along each descent (moments.plunge_depth)
    flat = np.isin(seg.tool, [t for t, s in solids.items() if s.tool.shape == "flat"])
    axis = tool_axis_in_part(table, 0.5 * (ang0 + ang1)) if len(seg) else np.zeros((0, 3))
    d = chord                               # the tip's part-frame displacement
    down = -np.einsum("ij,ij->i", d, axis)
    across = np.linalg.norm(d + down[:, None] * axis, axis=1)
    angle = np.degrees(np.arctan2(down, across))
    plunges = Plunges(max_ramp_deg, files)
    for run in descents(seg, fed & flat & (down > 1e-9) & (angle > max_ramp_deg + 1e-9)):
        if plunges.full(int(seg.tool[run[0]])):
            plunges.skip(int(seg.tool[run[0]]))
            continue
        # no deeper anywhere than the descent goes down its axis (moments.moment_checks)
        if float(down[run].sum()) + 2 * TIP_HALF_MM <= ramp_depth_mm(solids[int(seg.tool[run[0]])].tool.diameter_mm,
                                                                     max_ramp_deg):
            continue
        sw = Sweeps(seg, ang0, ang1, table, parts["face"], steps["face"], np.array(run), spiral=spiral,
                    error_mm=error_mm)
        near = np.flatnonzero(~screen.apart(sw))
        if not len(near):
            continue
        pieces = [mf.Manifold.hull_points(sw.piece(g)) for g in near.tolist()]
        sol = solids[int(seg.tool[run[0]])]
        depth = plunge_depth(pieces, sol.tool.diameter_mm, max_ramp_deg, stock.solid,
                             lambda sweep, lo, hi, thr: timeline.material_met(sweep, lo, hi, int(before[run[0]]), thr),
                             axis=axis[run].mean(axis=0))
        if depth:
            plunges.add(seg, run, sol, depth, float(angle[run].max()))
    return found.findings() + plunges.findings()


# ------------------------------------------------------------------------------------------ fit
def visited_orientations(motions, table: OrthoglideTable, radius_mm: float):
    """The table orientations the program visits (deg, (O, k)) with the line of each: every
    move's ends, and along a move that turns the table samples close enough that a point
    ``radius_mm`` from the rotation point bulges at most ``FIT_SAMPLE_MM`` beyond the sampled
    positions between two of them (step^2 radius / 8, the chord sagitta of its path)."""
    mv = motions[np.isin(motions["kind"], canon.MOTION_KINDS)]
    a0 = table_angles(table, mv["start_abc"])
    a1 = table_angles(table, mv["end_abc"])
    step = math.sqrt(8.0 * FIT_SAMPLE_MM / max(radius_mm, 1e-9))
    turn = np.sum(np.abs(a1 - a0), axis=1) * DEG
    n = np.maximum(1, np.ceil(turn / step - 1e-9)).astype(np.int64)
    owner = np.repeat(np.arange(len(mv)), n + 1)
    u = (np.arange(len(owner)) - np.repeat(np.r_[0, np.cumsum(n + 1)[:-1]], n + 1)) / n[owner]
    ang = a0[owner] + u[:, None] * (a1 - a0)[owner]
    ang, first = np.unique(np.round(ang, 9), axis=0, return_index=True)
    return ang, mv["line"][owner[first]], mv["file"][owner[first]]


def check_fit(stock, machine: Machine, motions, files=None) -> list[Finding]:
    """STOCK_OUTSIDE_CUBE on a table machine: at each table orientation the program visits, the
    stock (and the machine file's ``stock.fixture_box_mm``) carried into the machine frame must
    lie inside the cube. An error on a stated stock or fixture, on a stated part placement
    (``table.part_offset_mm``); a warning on what was assumed, saying so."""
    table = machine.kinematics
    objects = []
    if stock is not None:
        objects.append(("stock", fit_points(stock), stock.assumed if isinstance(stock, Stock) else ""))
    if machine.fixture_box_mm is not None:
        objects.append(("fixture", fit_points(np.asarray(machine.fixture_box_mm, float)), ""))
    if not objects:
        return []
    pivot = table.rot_point_mm
    w = np.vstack([p for _, p, _ in objects]) + table.part_offset_mm + pivot
    radius = float(np.linalg.norm(w - pivot, axis=1).max() + np.linalg.norm(table.offset_mm))
    if motions is not None and np.any(np.isin(motions["kind"], canon.MOTION_KINDS)):
        ang, lines, fidx = visited_orientations(motions, table, radius)
    else:
        ang, lines, fidx = np.zeros((1, len(table.axes))), np.zeros(1, int), np.zeros(1, int)
    out = []
    for what, pts, assumed in objects:
        over_by, worst = np.zeros(6), None
        n_out = 0
        chunk = max(1, 200_000 // len(pts))
        for a in range(0, len(ang), chunk):
            A = ang[a:a + chunk]
            # where the table carries the part (its geometry, in either mode), not a tool point
            Q = table.machine_point(np.repeat(pts[None], len(A), 0).reshape(-1, 3),
                                    np.repeat(A[:, None, :], len(pts), 1).reshape(-1, len(table.axes))
                                    ).reshape(len(A), len(pts), 3)
            over = np.concatenate([np.maximum(table.cube_min - Q.min(1), 0.0),
                                   np.maximum(Q.max(1) - table.cube_max, 0.0)], axis=1)[:, [0, 3, 1, 4, 2, 5]]
            bad = np.any(over > 1e-6, axis=1)
            n_out += int(bad.sum())
            if bad.any():
                i = int(np.argmax(over.max(1)))
                if worst is None or over[i].max() > over_by.max():
                    worst = a + i
                over_by = np.maximum(over_by, over.max(0))
        if worst is None:
            continue
        faces = ", ".join(f"{n} {v:.3f} mm" for n, v in zip(FACE_NAMES, over_by) if v > 1e-6)
        at = ", ".join(f"{n.upper()}{v:.3f}" for n, v in zip(table.angle_names, ang[worst]))
        text = (f"the {what} on the table leaves the workspace cube at {n_out} of the {len(ang)} table "
                f"orientations the program visits (sampled within {FIT_SAMPLE_MM:g} mm); the most at "
                f"{at} (line {int(lines[worst])}); overhang past the cube's faces (machine frame): {faces}")
        why = [x for x in (assumed, "the part's place on the table (no table.part_offset_mm: program zero "
                           "taken at the rotation point)" if table.part_offset_assumed else "") if x]
        if why:
            out.append(Finding(WARNING, "STOCK_OUTSIDE_CUBE", int(lines[worst]) or None,
                               text + f"; a warning, not an error: it rests on {'; '.join(why)}",
                               file=file_name(files, fidx[worst])))
        else:
            out.append(Finding(ERROR, "STOCK_OUTSIDE_CUBE", int(lines[worst]) or None, text,
                               file=file_name(files, fidx[worst])))
    return out
