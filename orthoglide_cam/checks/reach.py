"""The one reach check: does the controlled point stay in the workspace cube, every joint in its
stroke and the velocity factors in their bounds, along the whole programmed path?

One pass over the programmed motions, at one discretisation, gives both the findings
(``OUT_OF_WORKSPACE`` with the line, the point and the reason) and the figures (inside, the
closest approach to the cube's faces, psi and kappa met, and where each was met). The job carries
the result (``JobResult.reach``); the job's decision to retime, the planner's domain guard, the
terminal summary, the JSON, the HTML report and its drawing of the path in the cube all read it,
and none of them samples the path again. ``advise_placement`` says, for a program that does not
fit where it was placed, whether and where it would (``PLACEMENT_ADVICE``).

Discretisation (``STEP_MM``, ``ARC_SAGITTA_MM``): every motion's end points, and points at most
0.5 mm apart along lines and arcs, arcs cut into chords of at most 0.01 mm sagitta; so a line or
an arc that bulges out between its end points is caught. The controlled point is the tool tip
(canonical position - tool_offset, G43) plus the tool's gauge length along the tool axis, in the
machine frame (``Machine.to_machine``). This is the programmed path, not the retimed one: G64
corner blends stay within their tolerance of it, inside its corners.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import canon
from ..path import frames
from .. import kinematics as kin
from .findings import ERROR, INFO, Finding

STEP_MM = 0.5              # sample points at most this far apart along lines and arcs
ARC_SAGITTA_MM = 0.01      # arcs as chords with at most this sagitta
CHUNK_MOTIONS = 65536      # motions per pass chunk: a million-motion program never holds all its points
MAX_FINDINGS = 50          # OUT_OF_WORKSPACE findings named one by one; one more says how many more


@dataclass(frozen=True)
class Where:
    """A sample point of the pass: its source line, the tool tip in the program frame and the
    controlled point in the machine frame (mm)."""
    line: int
    file: str | None
    program_mm: tuple
    machine_mm: tuple
    angles_deg: tuple = ()     # a table machine's angles there (``kinematics.coordinate_names[3:]``)

    def to_dict(self) -> dict:
        """For the JSON (which names lines, as its findings do, not files)."""
        d = {"line": self.line, "program_mm": list(self.program_mm), "machine_mm": list(self.machine_mm)}
        if self.angles_deg:
            d["angles_deg"] = list(self.angles_deg)
        return d


@dataclass
class Reach:
    """What the pass found. Figures are None when no point of the path was in the IK domain
    (psi, kappa) or the program has no motion."""
    inside: bool = True                  # every point: flags 0 (cube, strokes, IK domain, psi bounds)
    findings: list = field(default_factory=list)   # OUT_OF_WORKSPACE, ERROR
    motions_outside: int = 0             # motions with at least one point outside
    flags_met: int = 0                   # OR of kinematics.OUTSIDE_* over every point
    first_by_flag: dict = field(default_factory=dict)   # flag -> Where, first in program order
    min_margin_mm: float | None = None   # closest approach to a cube face, < 0 outside
    psi_min: float | None = None
    psi_max: float | None = None
    kappa_max: float | None = None
    where: dict = field(default_factory=dict)      # figure name -> Where it was met
    points: int = 0                      # sample points evaluated
    extent_mm: tuple | None = None       # (lo, hi) of the controlled point - program zero, machine axes
    # the path for drawings (machine frame, float32): pieces (M, 2, 3) - a straight motion is one
    # piece, an arc its chords - with the motion kind and whether that motion leaves the reach
    pieces_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3), np.float32), repr=False)
    piece_kind: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8), repr=False)
    piece_outside: np.ndarray = field(default_factory=lambda: np.zeros(0, bool), repr=False)
    outside_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)  # named first bad points

    first_outside: Where | None = None   # the first point with any flag, program order

    def first_with(self, flag: int) -> Where | None:
        """The first point (program order) that has ``flag``."""
        return self.first_by_flag.get(flag)

    def to_json(self) -> dict:
        """The JSON report's ``workspace`` (keys in docs/reference.md)."""
        return {"inside": self.inside, "min_margin_mm": self.min_margin_mm, "psi_min": self.psi_min,
                "psi_max": self.psi_max, "kappa_max": self.kappa_max,
                "motions_outside": self.motions_outside,
                "first_outside": self.first_outside.to_dict() if self.first_outside else None,
                "where": {k: w.to_dict() for k, w in self.where.items()}}


def reasons(flags: int, overhang_mm: float) -> str:
    """Why a point is out of reach, in words (``kinematics.REASON_TEXT``), the cube first. A
    velocity factor out of bounds is named only alone: past the cube or a stroke it follows."""
    why = []
    for flag, text in sorted(kin.REASON_TEXT.items(), key=lambda kv: kv[0] != kin.OUTSIDE_CUBE):
        if not flags & flag or (flag == kin.PSI_OUT_OF_BOUNDS and flags & ~kin.PSI_OUT_OF_BOUNDS):
            continue
        why.append(f"{text} by {overhang_mm:.3f} mm" if flag == kin.OUTSIDE_CUBE else text)
    return ", ".join(why)


@dataclass
class _TableSegments:
    """``sim.segments.Segments`` of a table machine's motions with the angles (N, k) at both ends: every
    motion cut as the 3-D pass cuts it, and finer where the angles turn, so that the arc a
    rotation sweeps the machine-frame tool point along is checked too (chords within
    ARC_SAGITTA_MM of it and at most ``step_mm`` long)."""
    start: np.ndarray
    end: np.ndarray
    start_angles: np.ndarray
    end_angles: np.ndarray
    motion: np.ndarray
    kind: np.ndarray
    line: np.ndarray
    file: np.ndarray
    tool: np.ndarray

    def __len__(self):
        return len(self.motion)


def table_segments(motions, machine, arc_tolerance_mm: float = ARC_SAGITTA_MM,
                   max_length_mm: float = STEP_MM) -> _TableSegments:
    """The motions of a table machine as straight pieces of the tool tip (part frame) with the
    angles linear along each motion (as the tool path moves them)."""
    from ..path import arcs
    from ..path.arcs import arc_chord_counts
    from ..path.toolpath import angle_columns
    cols = angle_columns(machine)
    mv_idx = np.flatnonzero(np.isin(motions["kind"], canon.MOTION_KINDS))
    mv = motions[mv_idx]
    arc = mv["kind"] == canon.ARC
    counts = np.ones(len(mv), dtype=np.int64)
    length = np.linalg.norm(mv["end"] - mv["start"], axis=1)
    geo = None
    if np.any(arc):
        geo = arcs.geometry(mv[arc])
        counts[arc] = arc_chord_counts(geo, arc_tolerance_mm)
        length[arc] = np.maximum(geo.r0, geo.r1) * geo.turn_angle + np.abs(geo.axial)
    counts = np.maximum(counts, np.ceil(length / max_length_mm).astype(np.int64))
    sa, ea = mv["start_abc"][:, cols], mv["end_abc"][:, cols]
    # a rotation by theta rad moves the tool point along an arc of radius at most R about an axis:
    # chords of angle 2 acos(1 - sag / R) keep within the sagitta, R theta / n keeps them short
    theta = np.sum(np.abs(ea - sa), axis=1) * (np.pi / 180.0)
    off = mv["tool_offset"]
    X0 = np.concatenate([mv["start"] - off, sa], axis=1)
    X1 = np.concatenate([mv["end"] - off, ea], axis=1)
    R = np.maximum(machine.kinematics.sweep_radius_mm(X0), machine.kinematics.sweep_radius_mm(X1)) + length
    R = np.maximum(R, 1e-9)
    step = np.minimum(2.0 * np.arccos(np.clip(1.0 - arc_tolerance_mm / R, -1.0, 1.0)), max_length_mm / R)
    counts = np.maximum(counts, np.ceil(theta / np.maximum(step, 1e-9)).astype(np.int64))
    owner, j, t0, t1, s_, e_ = arcs.split_motions(mv, counts, geo)
    da = (ea - sa)[owner]
    o = off[owner]
    return _TableSegments(start=s_ - o, end=e_ - o, start_angles=sa[owner] + t0[:, None] * da,
                          end_angles=np.where((j == counts[owner] - 1)[:, None], ea[owner], sa[owner] + t1[:, None] * da),
                          motion=mv_idx[owner], kind=mv["kind"][owner], line=mv["line"][owner],
                          file=mv["file"][owner], tool=mv["tool"][owner])


def check(motions, machine, *, files=None, gauge_lengths=None, step_mm: float = STEP_MM,
          chunk_motions: int = CHUNK_MOTIONS, progress=None) -> Reach:
    """The reach of ``motions`` (canonical stream) on ``machine``, in one pass. ``gauge_lengths``
    maps tool number -> mm (default: the machine's tool table). On a table machine the points
    are the controlled coordinates (part-frame tip and angles; ``table_segments``) and the cube
    test applies to the machine-frame tool point (``kinematics.tool_point``). ``progress(done,
    total)``: the motions checked so far, after each chunk."""
    from ..sim.segments import motion_segments
    # controlled angles beyond x, y, z (a rotary table): the pieces carry them, and each tool's
    # gauge length is the kinematics' own tool offset
    table = machine.kinematics.n_coordinates > 3
    gl = {} if gauge_lengths is None else dict(gauge_lengths)
    out = Reach()
    bad_rows = []       # named findings: (flags, machine point, program point, kind, line, file)
    pieces, piece_kind, piece_out = [], [], []
    lo_ext, hi_ext = np.full(3, np.inf), np.full(3, -np.inf)
    best = {}           # figure -> (value, Where), strictly better values replace earlier ones
    origin = machine.program_origin
    for c0 in range(0, len(motions), chunk_motions):
        if progress:
            progress(c0, len(motions))
        if table:
            seg = table_segments(motions[c0:c0 + chunk_motions], machine, ARC_SAGITTA_MM, step_mm)
        else:
            seg = motion_segments(motions[c0:c0 + chunk_motions], arc_tolerance_mm=ARC_SAGITTA_MM,
                                  max_length_mm=step_mm)
        K = len(seg)
        if not K:
            continue
        g = frames.gauge_lengths(seg.tool, lambda t: gl.get(t, machine.gauge_length(t)))
        # the points in path order, each once: every segment's end, and its start where that is
        # not the previous segment's end (the first one, jumps, a new gauge length)
        own_start = np.ones(K, bool)
        own_start[1:] = ~(np.all(seg.start[1:] == seg.end[:-1], axis=1) & (g[1:] == g[:-1]))
        if table:
            own_start[1:] |= ~np.all(seg.start_angles[1:] == seg.end_angles[:-1], axis=1)
        end_pos = np.arange(K) + np.cumsum(own_start)
        start_pos = end_pos - 1
        N = int(end_pos[-1]) + 1
        pts = np.empty((N, 3))
        gp = np.empty(N)
        owner = np.empty(N, np.intp)        # the segment a point belongs to (ends: the one ending there)
        pts[end_pos], gp[end_pos], owner[end_pos] = seg.end, g, np.arange(K)
        s_own = start_pos[own_start]
        pts[s_own], gp[s_own], owner[s_own] = seg.start[own_start], g[own_start], np.flatnonzero(own_start)
        P = machine.to_machine(pts, gp)
        angles = None
        if table:
            angles = np.empty((N, seg.start_angles.shape[1]))
            angles[end_pos] = seg.end_angles
            angles[s_own] = seg.start_angles[own_start]
            P = np.concatenate([P, angles], axis=1)     # the controlled coordinates
        if table:
            # each tool's gauge length is the kinematics' tool offset (``Machine.for_tool_length``)
            X, P = P, np.empty((N, 3))                  # P: the Orthoglide's controlled point
            flags, margin = np.empty(N, np.int64), np.empty(N)
            by_gauge = [(np.flatnonzero(gp == gv), machine.for_tool_length(gv)) for gv in np.unique(gp)]
            for rows, mg in by_gauge:
                flags[rows] = mg.reachability(X[rows])
                margin[rows] = mg.cube_margin(X[rows])
                P[rows] = mg.kinematics.tool_point(X[rows])
        else:
            # the velocity factors once: the flags (psi's bounds) and the report's extremes read them
            in_dom = machine.kinematics.in_domain(P)
            psi_dom = machine.velocity_factors(P[in_dom])
            flags = machine.reachability(P, psi=psi_dom).astype(np.int64)
            margin = machine.cube_margin(P)
        dom = (flags & kin.OUTSIDE_IK_DOMAIN) == 0
        out.points += N
        Q = P - origin
        lo_ext, hi_ext = np.minimum(lo_ext, Q.min(0)), np.maximum(hi_ext, Q.max(0))

        def where(i):
            k = owner[i]
            return Where(int(seg.line[k]), _file_name(files, seg.file[k]),
                         tuple(float(v) for v in pts[i]), tuple(float(v) for v in P[i]),
                         () if angles is None else tuple(float(v) for v in angles[i]))

        def offer(name, values, idx, smaller):
            j = int(np.argmin(values) if smaller else np.argmax(values))
            v = float(values[j])
            if name not in best or (v < best[name][0] if smaller else v > best[name][0]):
                best[name] = (v, where(int(idx[j])))

        offer("min_margin_mm", margin, np.arange(N), True)
        if np.any(dom):
            di = np.flatnonzero(dom)
            if table:
                psi = np.empty((len(di), 3))
                for rows, mg in by_gauge:
                    sel = np.flatnonzero(np.isin(di, rows))
                    psi[sel] = mg.velocity_factors(X[di[sel]])
            else:
                psi = psi_dom                      # dom is in_dom: the flags' OUTSIDE_IK_DOMAIN
            offer("psi_min", psi[:, 2], di, True)
            offer("psi_max", psi[:, 0], di, False)
            offer("kappa_max", psi[:, 0] / psi[:, 2], di, False)

        met = int(np.bitwise_or.reduce(flags))
        out.flags_met |= met
        for bit in kin.REASON_TEXT:
            if met & bit and bit not in out.first_by_flag:
                out.first_by_flag[bit] = where(int(np.flatnonzero(flags & bit)[0]))
        bad_motion = np.zeros(0, np.intp)
        if met:
            if out.first_outside is None:
                out.first_outside = where(int(np.flatnonzero(flags)[0]))
            # each segment's start then its end, in program order: the first bad point per motion
            f2 = np.stack([flags[start_pos], flags[end_pos]], 1).ravel()
            motion2 = np.repeat(seg.motion, 2)
            bad = np.flatnonzero(f2)
            bad_motion, first = np.unique(motion2[bad], return_index=True)
            out.motions_outside += len(first)
            for b in bad[first][:max(0, MAX_FINDINGS - len(bad_rows))]:
                k, i = b // 2, (start_pos if b % 2 == 0 else end_pos)[b // 2]
                bad_rows.append((int(flags[i]), P[i], pts[i], int(seg.kind[k]), int(seg.line[k]),
                                 _file_name(files, seg.file[k]), None if angles is None else angles[i]))

        # drawing pieces: a straight motion from its first point to its last, an arc by its chords
        arc = seg.kind == canon.ARC
        first_of_motion = np.ones(K, bool)
        first_of_motion[1:] = seg.motion[1:] != seg.motion[:-1]
        last_k = np.searchsorted(seg.motion, seg.motion, side="right") - 1
        sel = np.flatnonzero(arc | first_of_motion)
        a = start_pos[sel]
        b = np.where(arc[sel], end_pos[sel], end_pos[last_k[sel]])
        pieces.append(np.stack([P[a], P[b]], 1).astype(np.float32))
        piece_kind.append(seg.kind[sel].astype(np.int8))
        piece_out.append(np.isin(seg.motion[sel], bad_motion))

    if progress:
        progress(len(motions), len(motions))
    out.inside = out.flags_met == 0
    for name, (v, w) in best.items():
        setattr(out, name, v)
        out.where[name] = w
    if out.points:
        out.extent_mm = (lo_ext, hi_ext)
        out.pieces_mm = np.concatenate(pieces)
        out.piece_kind = np.concatenate(piece_kind)
        out.piece_outside = np.concatenate(piece_out)
    out.outside_mm = np.array([row[1] for row in bad_rows]).reshape(-1, 3)
    names = [n.upper() for n in machine.kinematics.coordinate_names[3:]]
    # the angle joints are the angles: their travel (deg) is the strokes past the three rho
    travel_lo, travel_hi = machine.kinematics.joint_min_mm[3:], machine.kinematics.joint_max_mm[3:]
    # the frame of a table program's x, y, z (identity mode: the machine frame, from program zero)
    frame = machine.kinematics.program_frame_text
    for f, Pm, prog, kind, line, fname, ang in bad_rows:
        over = float(np.max(np.maximum(machine.cube_min - Pm, 0) + np.maximum(Pm - machine.cube_max, 0)))
        at = "" if ang is None else "".join(f" {n}{v:.3f}" for n, v in zip(names, ang))
        past = [] if ang is None else [
            f"{n} {v:.3f} deg is past its travel {lo:g} .. {hi:g} deg"
            for n, v, lo, hi in zip(names, ang, travel_lo, travel_hi) if v < lo - 1e-6 or v > hi + 1e-6]
        out.findings.append(Finding(
            ERROR, "OUT_OF_WORKSPACE", line,
            f"{canon.KIND_NAMES.get(kind, 'move')} reaches program point X{prog[0]:.3f} Y{prog[1]:.3f} "
            f"Z{prog[2]:.3f}{at}{frame if ang is not None else ''} (machine "
            f"{np.array2string(Pm, precision=3)} mm): {reasons(f, over)}"
            + (f" ({'; '.join(past)})" if past else ""),
            file=fname))
    if out.motions_outside > MAX_FINDINGS:
        out.findings.append(Finding(ERROR, "OUT_OF_WORKSPACE", None,
                                    f"{out.motions_outside - MAX_FINDINGS} more motions leave the workspace"))
    return out


# ------------------------------------------------------------------------------------ placement
@dataclass
class Placement:
    """Where program zero could go instead (``find_placement``): the machine with that origin and
    the reach check there, or only why none fits (``machine`` None)."""
    machine: object = None
    reach: "Reach | None" = None
    how: str = ""          # "auto" (--origin auto's) or "middle" (the middle of the fitting origins)
    why_not: str = ""      # no placement: the reason, in the machinist's words
    auto_tried: bool = False   # --origin auto's placement was tried (and, unless how is "auto", failed)
    with_stock: bool = False   # the stock was to fit too (else the path alone)


def origin_range(reach: Reach, machine, stock=None):
    """(o_lo, o_hi, lo, hi): the program origins (machine frame) that keep the extent of the
    checked points (``reach.extent_mm``, relative to program zero; none: a point at it), the
    stock's and the machine file's fixture's inside the cube, from that extent (lo, hi). An axis
    with o_lo > o_hi fits none."""
    from ..sim.fit import fit_points
    lo, hi = (np.asarray(v, float) for v in reach.extent_mm) if reach.extent_mm is not None \
        else (np.zeros(3), np.zeros(3))
    solids = [fit_points(stock)] if stock is not None else []
    if machine.fixture_box_mm is not None:
        solids.append(fit_points(np.asarray(machine.fixture_box_mm, float)))
    for pts in solids:
        S = machine.to_machine(pts, 0.0) - machine.program_origin
        lo, hi = np.minimum(lo, S.min(0)), np.maximum(hi, S.max(0))
    return machine.cube_min - lo, machine.cube_max - hi, lo, hi


def find_placement(motions, reach: Reach, machine, stock=None, auto_machine=None, *,
                   files=None) -> Placement:
    """A placement of program zero where the path and the stock fit the cube and every joint
    stays in its stroke (this reach check and the stock fit find nothing there). Tried:
    ``auto_machine`` (``--origin auto``, which centres the path's extent), then the middle of the
    origins that keep the extents of the checked points (``reach.extent_mm``) and of the stock
    inside the cube. When those extents are wider than the cube along an axis, none fits."""
    from ..sim.simulation import check_fit
    path_lo, path_hi = (np.asarray(v, float) for v in reach.extent_mm) if reach.extent_mm is not None \
        else (np.zeros(3), np.zeros(3))
    what = "the path and the stock" if stock is not None else "the path"
    o_lo, o_hi, lo, hi = origin_range(reach, machine, stock)      # origins keeping both inside
    side = machine.cube_max - machine.cube_min
    wide = np.flatnonzero(o_lo > o_hi + 1e-9)
    if len(wide):
        spans = "; ".join(f"along machine {'XYZ'[i]} {what} span {hi[i] - lo[i]:.3f} mm"
                          + (f" (the path alone {path_hi[i] - path_lo[i]:.3f} mm)" if stock is not None else "")
                          + f", the cube {side[i]:.3f} mm" for i in wide)
        return Placement(why_not=f"no placement of program zero fits: {spans}; re-program the part or "
                                 "fixture a smaller stock", with_stock=stock is not None)

    def trial(m):
        """The reach check at that placement (None if the stock does not fit there)."""
        if stock is not None and check_fit(stock, m):
            return None
        return check(motions, m, files=files)

    auto_tried = auto_machine is not None and not np.allclose(auto_machine.program_origin,
                                                              machine.program_origin)
    if auto_tried:
        r = trial(auto_machine)
        if r is not None and r.inside:
            return Placement(auto_machine, r, "auto", auto_tried=True, with_stock=stock is not None)
    o = np.round(0.5 * (o_lo + o_hi), 3)
    m = machine.with_origin(o)
    r = trial(m)
    if r is not None and r.inside:
        return Placement(m, r, "middle", auto_tried=auto_tried, with_stock=stock is not None)
    why = r.findings[0].message if r is not None and r.findings else "the stock does not fit there"
    return Placement(why_not=f"no placement found: {what} lie inside the cube's extent with program zero "
                             f"at {frames.at_machine(o)}, but there {why}; re-program the part or re-fixture",
                     auto_tried=auto_tried, with_stock=stock is not None)


def advise_placement(p: Placement) -> Finding:
    """``PLACEMENT_ADVICE`` (info) for a program that does not fit where it was placed
    (``OUT_OF_WORKSPACE`` or ``STOCK_OUTSIDE_CUBE``): whether some placement of program zero fits
    (``find_placement``'s) and which; when none does: re-program or re-fixture."""
    if p.machine is None:
        return Finding(INFO, "PLACEMENT_ADVICE", None, p.why_not)
    fits = ("the path and the stock fit" if p.with_stock else "the path fits") + \
        " the cube and every joint stays in its stroke"
    o = p.machine.program_origin
    if p.how == "auto":
        return Finding(INFO, "PLACEMENT_ADVICE", None,
                       f"with --origin auto (program zero at {frames.at_machine(o)}) {fits}")
    return Finding(INFO, "PLACEMENT_ADVICE", None,
                   f"with --origin {','.join(f'{v:.3f}' for v in o)} (program zero at {frames.at_machine(o)}) {fits}"
                   + ("; --origin auto, which centres the path, does not" if p.auto_tried else ""))


def _file_name(files, index):
    if files and 0 <= int(index) < len(files):
        return files[int(index)]
    return None


__all__ = ["Placement", "Reach", "Where", "advise_placement", "check", "find_placement", "origin_range", "reasons", "STEP_MM", "ARC_SAGITTA_MM"]
