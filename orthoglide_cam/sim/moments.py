"""The moment checks: what depends on the moment a motion runs (a rapid into material, a cut with
the spindle stopped, the shank or holder rubbing, a flat plunge), each a test of the motion's
sweep against the material still there (``timeline.Timeline``). Shared with the part-frame checks
of a table machine (``table``): the contact threshold (``CONTACT_MM3``), what a finding
rests on that nobody stated (``assumptions``: then it is a warning) and the findings' rules
(``MomentFindings``); the 3-axis checks themselves are ``moment_checks``.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .. import canon
from ..checks.findings import ERROR, WARNING, Finding
from .segments import file_name
from .solids import hull_of, revolution_count, revolve_profile
from .stock import Stock

if TYPE_CHECKING:
    from .timeline import Timeline

MAX_FINDINGS_PER_CODE = 50   # beyond this, one summary finding says how many more
MOMENT_CODES = ("RAPID_INTO_STOCK", "SPINDLE_OFF_CUT", "HOLDER_COLLISION", "PLUNGE_FLAT")


# The volume (mm^3) of material a tool part must meet to touch it, the same for every tool: a
# speck a machinist calls a touch, not a cut (a 0.36 mm end mill dipping 0.1 mm; a 6 mm one
# 0.00035 mm). Absolute, never relative to the tool: tolerance x section grew with the cutter
# and let a 50 mm end mill rapid through 75 mm^3 of a rib unseen. The enclosing polygonal tools
# add nothing by themselves where a rapid grazes what the same tool cut, the stock's top or its
# axis-aligned faces (their flats face +-x, +-y, their bottoms are the tip's plane); on the
# samples and the stated-stock corpus the largest contact below the figure is 0.0075 mm^3
# (vcarve.ngc, a real one: a 53 deg vee's tip 0.25 mm into its stated stock), the smallest
# finding 0.0996 mm^3 (flower_mold.nc's 1 mm end mill plunging)
CONTACT_MM3 = 0.01

# A tool whose shape nobody gave (a .tbl's, a machine-file tool without ``shape``) but whose
# diameter is known is simulated as the flat end mill of that diameter, the largest shape that has
# it: the cuts before leave no more material than the real tool leaves. Its tip is a point of any
# shape, so where the tip itself runs through that material (a thin needle up from the tip, at
# least TIP_CONTACT_MM of its path) the finding rests on the diameter, not on the shape
TIP_HALF_MM = 0.001
TIP_POINTS = np.array([[x, y, z] for x in (-TIP_HALF_MM, TIP_HALF_MM) for y in (-TIP_HALF_MM, TIP_HALF_MM)
                       for z in (0.0, 2 * TIP_HALF_MM)])
TIP_AREA_MM2 = (2 * TIP_HALF_MM) ** 2
TIP_CONTACT_MM = 0.01


def tip_decides(tool, solids: dict, tool_sources: dict, stock: Stock) -> bool:
    """Tool ``tool``'s shape is assumed, its diameter is not, and it is simulated as the flat end
    mill of that diameter (see ``TIP_POINTS``), in a stated stock: then whether its tip went
    through material decides whether a finding rests on the shape."""
    src = tool_sources.get(int(tool))
    return (src is not None and src.source != "assumed" and "shape" in src.assumed
            and "diameter" not in src.assumed and solids[int(tool)].tool.shape == "flat" and not stock.assumed)


def assumptions(code: str, tool: int, stock: Stock, tool_sources: dict, part: str = "cutter",
                known: tuple = ()) -> str:
    """What an error finding would rest on that nobody stated ("" when only facts): the stock, the
    tool's shape and size, and, where the shank or the holder met the material, its flute length
    (where the shank starts) and its holder; not what the finding holds without (``known``: e.g.
    the shape, when the tip alone went into the material)."""
    why = [stock.assumed] if stock.assumed else []
    src = tool_sources.get(int(tool))
    if src is not None:
        rests = {"shape", "diameter"} | ({"flute length"} if part in ("shank", "holder") else set()) \
            | ({"holder"} if part == "holder" else set())
        parts = [a for a in src.assumed if a in rests and a not in known]
        if src.source == "assumed":
            why.append(f"an assumed tool T{int(tool)} (nobody described it)")
        elif parts:
            # "that T0 is T1": the tool taken for another number's
            same = "".join(f"; {a}" for a in src.assumed if a.startswith("that T"))
            why.append(f"T{int(tool)}'s assumed {' and '.join(parts)} (from {src.source}{same})")
    return "; ".join(why)

class MomentFindings:
    """The moment checks' findings by code (``MOMENT_CODES``, in that order), under one rule: an
    error that rests on something nobody stated (``assumptions``) is a warning saying so, and so is
    one after ``deep_assumed`` (a segment whose sweep went deeper than an assumed flute length: the
    material met later may be what that cut left above the flutes), but for HOLDER_COLLISION; at
    most MAX_FINDINGS_PER_CODE each, then one summary finding says how many more (``findings``).
    ``order`` (per segment): its place in time, segments of one sweep alike (3-axis: the sweep's
    group id); None: the segment's own index."""

    def __init__(self, seg, stock: Stock, files, tool_sources: dict, order=None):
        self.seg, self.stock, self.files, self.tool_sources, self.order = seg, stock, files, tool_sources, order
        self.deep_assumed = None          # a segment index, once known
        self.out = {code: [] for code in MOMENT_CODES}
        self.counts = {code: 0 for code in MOMENT_CODES}
        self.erred = {code: False for code in MOMENT_CODES}

    def _after_deep(self, k) -> bool:
        k0 = self.deep_assumed
        if k0 is None:
            return False
        return self.order[k] > self.order[k0] if self.order is not None else k > k0

    def add(self, code: str, sev: str, k: int, msg: str, part: str = "cutter", known: tuple = ()) -> None:
        """A finding of ``code`` at segment k (the ``part`` of its tool met the material; what of
        the tool it holds without: ``known``, see ``assumptions``)."""
        seg = self.seg
        if sev == ERROR:
            why = assumptions(code, int(seg.tool[k]), self.stock, self.tool_sources, part, known)
            if code != "HOLDER_COLLISION" and self._after_deep(k):
                # the material met may be what a cut deeper than an assumed flute length left
                k0 = self.deep_assumed
                why = "; ".join(w for w in (why, f"the material left above T{int(seg.tool[k0])}'s assumed "
                                                 f"flute length from line {int(seg.line[k0])}") if w)
            if why:
                sev, msg = WARNING, f"{msg}; a warning, not an error: it rests on {why}"
        self.erred[code] |= sev == ERROR
        self.counts[code] += 1
        if self.counts[code] <= MAX_FINDINGS_PER_CODE:
            self.out[code].append(Finding(sev, code, int(seg.line[k]), msg,
                                          file=file_name(self.files, seg.file[k])))

    def full(self, code: str) -> bool:
        """MAX_FINDINGS_PER_CODE of ``code`` found: the rest are only counted."""
        return self.counts[code] >= MAX_FINDINGS_PER_CODE

    def findings(self) -> list[Finding]:
        """The findings, code by code, each code's summary after its own."""
        findings = []
        for code, lst in self.out.items():
            findings += lst
            if self.counts[code] > MAX_FINDINGS_PER_CODE:
                sev = ERROR if self.erred[code] else WARNING
                findings.append(Finding(sev, code, None, f"{self.counts[code] - MAX_FINDINGS_PER_CODE} more like this"))
        return findings


def moment_checks(seg, gid, keep, solids, timeline: Timeline, stock: Stock, max_ramp_deg, files,
                  tool_sources=None) -> list[Finding]:
    """RAPID_INTO_STOCK, SPINDLE_OFF_CUT, HOLDER_COLLISION and PLUNGE_FLAT of the 3-axis
    simulation: the kept segments ``keep`` in their sweeps (``gid``) against the material still
    there before each sweep (``timeline``)."""
    sb = stock.box_mm
    G = len(timeline.offsets) - 1
    tool_sources = tool_sources or {}
    found = MomentFindings(seg, stock, files, tool_sources, order=gid)
    add = found.add

    # a kept segment is compared with the cuts of the sweeps strictly before its own
    group_starts = np.flatnonzero(keep)[np.r_[True, np.diff(gid[keep]) != 0]] if np.any(keep) else np.zeros(0, int)
    reported_motion = set()
    # sweeps deeper below the stock top than their flutes reach (the shank and holder check)
    deep = np.zeros(G, dtype=bool)
    if G:
        zmin = np.minimum.reduceat(timeline.paths[:, 2], timeline.offsets[:-1])
        reach = np.array([solids[int(t)].reach_mm for t in np.unique(timeline.group_tool)])
        deep = zmin + reach[np.searchsorted(np.unique(timeline.group_tool), timeline.group_tool)] < sb[5] - 1e-9
    first_deep_assumed = next((g for g in np.flatnonzero(deep).tolist()
                               if "flute length" in getattr(tool_sources.get(int(seg.tool[group_starts[g]])),
                                                            "assumed", ("flute length",))), None)
    if first_deep_assumed is not None:
        found.deep_assumed = int(group_starts[first_deep_assumed])

    def groups_before(s):
        return int(gid[s])

    def tip_through(path, before, earlier=None) -> float:
        """How far (mm) the tool's tip runs through material still there before group ``before``
        along ``path`` (tip points), less what the cutter took along its first ``earlier``
        pieces of it (the group's own segments before); 0 below TIP_CONTACT_MM."""
        thr = TIP_AREA_MM2 * TIP_CONTACT_MM
        for j in range(len(path) - 1):
            sweep = hull_of(TIP_POINTS, path[j:j + 2])
            for i in range(j if earlier is not None else 0):
                sweep = sweep - hull_of(earlier, path[i:i + 2])
            lo, hi = np.minimum(path[j], path[j + 1]), np.maximum(path[j], path[j + 1]) + 2 * TIP_HALF_MM
            v = timeline.material_met(sweep, lo - TIP_HALF_MM, hi, before, thr)
            if v > thr:
                return v / TIP_AREA_MM2
        return 0.0

    # rapids: the whole tool (cutter, shank, holder) against material still there; first the
    # screen for all of them at once (the boxes of the sweeps, from the points they are hulls of)
    rapids = np.flatnonzero((seg.kind == canon.RAPID) & keep)
    r_lo = np.minimum(seg.start[rapids], seg.end[rapids])
    r_hi = np.maximum(seg.start[rapids], seg.end[rapids])
    screened = {}
    for part in ("cutter", "shank", "holder"):
        p_lo, p_hi = r_lo.copy(), r_hi.copy()
        for t, sol in solids.items():
            pts = getattr(sol, f"{part}_points")
            if pts is not None:
                on = seg.tool[rapids] == t
                p_lo[on] += pts.min(0)
                p_hi[on] += pts.max(0)
        screened[part] = timeline.clear_many(p_lo, p_hi, gid[rapids])
    if not timeline.exhaustive:
        screened["cutter"] |= timeline.inside_previous[gid[rapids]]
    for i, s in enumerate(rapids.tolist()):
        sol = solids[int(seg.tool[s])]
        path = np.array([seg.start[s], seg.end[s]])
        for part, pts in (("cutter", sol.cutter_points), ("shank", sol.shank_points),
                          ("holder", sol.holder_points)):
            if pts is None or screened[part][i]:
                continue
            sweep = hull_of(pts, path)
            blo, bhi = np.asarray(sweep.bounding_box()[:3]), np.asarray(sweep.bounding_box()[3:])
            v = timeline.material_met(sweep, blo, bhi, groups_before(s), CONTACT_MM3)
            if v > CONTACT_MM3:
                if int(seg.motion[s]) not in reported_motion:
                    reported_motion.add(int(seg.motion[s]))
                    tip = tip_through(path, groups_before(s)) if part == "cutter" and tip_decides(seg.tool[s], solids, tool_sources, stock) else 0.0
                    add("RAPID_INTO_STOCK", ERROR, s,
                        f"rapid from X{seg.start[s][0]:.3f} Y{seg.start[s][1]:.3f} Z{seg.start[s][2]:.3f} "
                        f"to X{seg.end[s][0]:.3f} Y{seg.end[s][1]:.3f} Z{seg.end[s][2]:.3f} meets "
                        f"{v:.3f} mm^3 of material still there (the {part} of T{sol.tool.number})"
                        + (f"; its tip runs {tip:.3f} mm through it, whatever the tool's shape" if tip else ""),
                        part=part, known=("shape",) if tip else ())
                break
    # feeds with the spindle stopped: while it stays stopped, report the first feed that meets
    # material (one finding per stretch keeps a program that never starts it cheap to check)
    stopped = seg.spindle_rpm == 0
    stretch = np.cumsum(np.r_[True, stopped[1:] != stopped[:-1]])
    done_stretch = set()
    for g in range(G):
        s = int(group_starts[g])
        if seg.kind[s] == canon.RAPID or not stopped[s] or int(stretch[s]) in done_stretch:
            continue
        thr = CONTACT_MM3
        v = timeline.material_met(timeline.hull(g), timeline.lo[g], timeline.hi[g], g, thr)
        if v > thr:
            done_stretch.add(int(stretch[s]))
            last = int(seg.line[np.flatnonzero(stretch == stretch[s])[-1]])
            tip = (tip_through(timeline.paths[timeline.offsets[g]:timeline.offsets[g + 1]], g,
                               solids[int(seg.tool[s])].cutter_points) if tip_decides(seg.tool[s], solids, tool_sources, stock) else 0.0)
            add("SPINDLE_OFF_CUT", ERROR, s, f"feed removes {v:.3f} mm^3 of material with the spindle "
                                             f"stopped (it stays stopped through line {last})"
                + (f"; its tip runs {tip:.3f} mm through it, whatever the tool's shape" if tip else ""),
                known=("shape",) if tip else ())
    # shank and holder: only where the flutes do not reach above the material; one finding per
    # stretch of consecutive sweeps that go deeper than the flutes (``deep``, above)
    hit_stretch = False
    for g in range(G):
        if not deep[g]:
            hit_stretch = False
            continue
        if hit_stretch:
            continue
        s = int(group_starts[g])
        sol = solids[int(seg.tool[s])]
        path = timeline.paths[timeline.offsets[g]:timeline.offsets[g + 1]]
        zmin = path[:, 2].min()
        above = None      # the tool sinks whole below the stock top: what holds it goes in too
        if zmin + sol.top_mm < sb[5] - 1e-9:
            r = sol.top_radius_mm
            above = revolve_profile([(r, sol.top_mm), (r, sb[5] - zmin + 1.0)],
                                    revolution_count(r, sol.tolerance_mm))
        for name, pts in (("shank", sol.shank_points), ("holder", sol.holder_points),
                          (f"spindle side (above the tool's modelled {sol.top_mm:g} mm)", above)):
            if pts is None:
                continue
            sweep = hull_of(pts, path)
            blo, bhi = np.asarray(sweep.bounding_box()[:3]), np.asarray(sweep.bounding_box()[3:])
            v = timeline.material_met(sweep, blo, bhi, g, CONTACT_MM3)
            if v > CONTACT_MM3:
                g_end = g
                while g_end + 1 < G and deep[g_end + 1]:
                    g_end += 1
                last = int(seg.line[int(group_starts[g_end])])
                add("HOLDER_COLLISION", ERROR, s,
                    f"the {name} of T{sol.tool.number} meets {v:.3f} mm^3 of material: the cut at "
                    f"Z{path[:, 2].min():.3f} is deeper than the flute length {sol.reach_mm:.3f} mm "
                    f"below the stock top Z{sb[5]:.3f}" + (f" (and stays so through line {last})"
                                                          if last != int(seg.line[s]) else ""), part=name)
                hit_stretch = True
                break
    # flat end mills going down steeper than the machine allows, judged by what the end face
    # meets: each descent (consecutive segments steeper than the ramp angle, below the stock top)
    # against the material still there before it (``plunge_depth``)
    d = seg.end - seg.start
    horiz = np.hypot(d[:, 0], d[:, 1])
    angle = np.degrees(np.arctan2(-d[:, 2], horiz))
    flat_tool = np.isin(seg.tool, [t for t, sol in solids.items() if sol.tool.shape == "flat"])
    steep = keep & flat_tool & (seg.kind != canon.RAPID) & (d[:, 2] < 0) & (angle > max_ramp_deg + 1e-9) \
        & (seg.end[:, 2] < sb[5] - 1e-9)
    plunges = Plunges(max_ramp_deg, files)
    for run in descents(seg, steep):
        sol = solids[int(seg.tool[run[0]])]
        if plunges.full(sol.tool.number):
            plunges.skip(sol.tool.number)
            continue
        # no deeper anywhere than the descent goes down (the face's sweep is no taller): most of
        # a relief's descents, answered without a boolean
        if min(seg.start[run[0], 2], sb[5]) - seg.end[run[-1], 2] + 2 * TIP_HALF_MM \
                <= ramp_depth_mm(sol.tool.diameter_mm, max_ramp_deg):
            continue
        pieces = []
        for s in run:
            a, b = seg.start[s].astype(float), seg.end[s].astype(float)
            if a[2] > sb[5]:             # the part above the stock top is in the air
                a = a + (b - a) * (a[2] - sb[5]) / (a[2] - b[2])
            pieces.append(hull_of(end_face_points(sol), np.array([a, b])))
        # (the shadow of the sweep cut at the stock top: a box stock's, sideways the sweep is
        # rarely outside it)
        depth = plunge_depth(pieces, sol.tool.diameter_mm, max_ramp_deg, None,
                             lambda sweep, lo, hi, thr: timeline.material_met(sweep, lo, hi, groups_before(run[0]), thr),
                             clear=lambda lo, hi: timeline.clear(lo, hi, groups_before(run[0])))
        if depth:
            plunges.add(seg, run, sol, depth, float(angle[run].max()))
    return found.findings() + plunges.findings()


def descents(seg, steep: np.ndarray) -> list[list[int]]:
    """The runs of consecutive ``steep`` segments, one after the other along one tool's path: a
    plunge written as several moves, a helix's chords, is one descent (the material its end face
    meets is the sum of what each piece meets)."""
    idx = np.flatnonzero(steep)
    if not len(idx):
        return []
    joined = np.zeros(len(idx), dtype=bool)
    joined[1:] = ((idx[1:] == idx[:-1] + 1) & (seg.tool[idx[1:]] == seg.tool[idx[:-1]])
                  & np.all(np.abs(seg.start[idx[1:]] - seg.end[idx[:-1]]) <= 1e-9, axis=1))
    return [r.tolist() for r in np.split(idx, np.flatnonzero(~joined)[1:])]


def ramp_depth_mm(diameter_mm: float, max_ramp_deg: float) -> float:
    """The mean depth of the new material under a flat end mill's end face on a ramp at the
    machine's angle into full material: the end face meets D tan(a) at its centre line (the tool
    advances its diameter while it goes down that much), pi/4 D tan(a) on average over its width."""
    return math.pi / 4.0 * diameter_mm * math.tan(math.radians(max_ramp_deg))


def end_face_points(sol) -> np.ndarray:
    """A flat end mill's end face: its cutter's bottom polygon, as a disc as thin as the tip's
    needle (``TIP_POINTS``: a solid, not a plane)."""
    pts = sol.cutter_points
    ring = pts[pts[:, 2] <= pts[:, 2].min() + 1e-12]
    return np.vstack([ring, ring + [0.0, 0.0, 2 * TIP_HALF_MM]])


def plunge_depth(pieces, diameter_mm: float, max_ramp_deg: float, stock_solid, material_met,
                 axis=None, clear=None) -> float:
    """The mean depth (mm) of the new material under a flat end mill's end face along a descent,
    when deeper than a ramp at the machine's angle puts there (``ramp_depth_mm``), else 0.
    ``pieces``: the end face's sweep along the descent, as solids (each the hull of the face at
    the two ends of a piece of it); the material still there inside them (``material_met(sweep,
    lo, hi, threshold)``) is what the end face, not the side, must cut, and over the sweep's
    shadow along the tool's ``axis`` (default +z; within ``stock_solid`` if given) it is a depth:
    a plunge's depth into full material, a ramp's pi/4 D tan(a), the skin a finishing pass takes
    off a surface it follows. ``clear(lo, hi)``: the box provably holds no material (a screen)."""
    import manifold3d as mf
    boxes = np.array([p.bounding_box() for p in pieces], float)
    lo, hi = boxes[:, :3].min(axis=0), boxes[:, 3:].max(axis=0)
    if clear is not None and clear(lo, hi):
        return 0.0
    sweep = pieces[0] if len(pieces) == 1 else mf.Manifold.batch_boolean(list(pieces), mf.OpType.Add)
    shadow = sweep ^ stock_solid if stock_solid is not None else sweep
    if axis is not None:
        shadow = shadow.transform(_to_z(axis))
    area = shadow.project().area()
    if area <= 1e-12:
        return 0.0
    thr = ramp_depth_mm(diameter_mm, max_ramp_deg) * area
    v = material_met(sweep, lo, hi, thr)
    return v / area if v > thr else 0.0


def _to_z(axis) -> np.ndarray:
    """A 3 x 4 rotation (no translation) taking the unit vector ``axis`` to +z."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    v, c = np.cross(a, [0.0, 0.0, 1.0]), float(a[2])
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    R = np.eye(3) + K + K @ K / (1.0 + c) if c > -1 + 1e-12 else np.diag([1.0, -1.0, -1.0])
    return np.column_stack([R, np.zeros(3)])


class Plunges:
    """PLUNGE_FLAT, one finding per tool: a finishing pass following a relief goes down steeper
    than the ramp angle thousands of times, so each tool's descents are counted and said once,
    with the deepest and the first lines (``WORST``, ``FIRST``), the finding at the first line.
    A plunge's depth costs every earlier cut around it (the material still there); after
    MAX_FINDINGS_PER_CODE plunges of a tool its further steep descents are only counted
    (``full``, ``skip``), as the other moment checks stop at that many findings."""
    FIRST, WORST = 10, 3

    def __init__(self, max_ramp_deg: float, files):
        self.max_ramp_deg, self.files, self.by_tool, self.skipped = max_ramp_deg, files, {}, {}

    def full(self, tool: int) -> bool:
        e = self.by_tool.get(int(tool))
        return e is not None and e["n"] >= MAX_FINDINGS_PER_CODE

    def skip(self, tool: int) -> None:
        """A steep descent of ``tool`` not judged (``full``)."""
        self.skipped[int(tool)] = self.skipped.get(int(tool), 0) + 1

    def add(self, seg, run, sol, depth_mm: float, angle_deg: float, line=None, file=None) -> None:
        """A descent (segments ``run``) of ``sol`` whose end face meets ``depth_mm`` of new material."""
        k = run[0]
        line = int(seg.line[k]) if line is None else line
        e = self.by_tool.setdefault(sol.tool.number, {"sol": sol, "n": 0, "lines": [], "worst": [],
                                                      "at": (line, file_name(self.files, seg.file[k]))})
        e["n"] += 1
        if len(e["lines"]) < self.FIRST:
            e["lines"].append(line)
        e["worst"] = sorted(e["worst"] + [(-round(depth_mm, 6), line, angle_deg)])[:self.WORST]

    def findings(self) -> list[Finding]:
        out = []
        for n, e in sorted(self.by_tool.items()):
            ramp = self.max_ramp_deg
            allowed = ramp_depth_mm(e["sol"].tool.diameter_mm, ramp)
            cases = ", ".join(f"{-d:.3f} mm at line {ln} ({a:.1f} deg)" for d, ln, a in e["worst"])
            more = self.skipped.get(n, 0)
            if e["n"] == 1:
                msg = (f"flat end mill T{n} goes down at {e['worst'][0][2]:.1f} deg into {-e['worst'][0][0]:.3f} mm "
                       f"of new material under its end face (a {ramp:g} deg ramp, what the machine allows, "
                       f"puts {allowed:.3f} mm there); ramp or helix in instead")
            else:
                msg = (f"flat end mill T{n} goes down steeper than {ramp:g} deg into more new material under "
                       f"its end face than a {ramp:g} deg ramp (what the machine allows) puts there ({allowed:.3f} "
                       f"mm on average) at {e['n']} descents"
                       + (f" (then {more} more descents steeper than {ramp:g} deg not judged)" if more else "")
                       + f": the deepest {cases}; the first at lines "
                       f"{', '.join(map(str, e['lines']))}{', ...' if e['n'] > len(e['lines']) else ''}; "
                       f"ramp or helix in instead")
            out.append(Finding(WARNING, "PLUNGE_FLAT", e["at"][0], msg, file=e["at"][1]))
        return out
