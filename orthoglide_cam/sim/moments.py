"""The moment checks: what depends on the moment a motion runs (a rapid into material, a cut with
the spindle stopped, the shank or holder rubbing, a flat plunge), each a test of the motion's
sweep against the material still there (``timeline.Timeline``). Shared with the part-frame checks
of a table machine (``table``): the contact threshold (``contact_threshold_mm3``), what a finding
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
from .solids import ToolSolid, hull_of, revolution_count, revolve_profile
from .stock import Stock

if TYPE_CHECKING:
    from .timeline import Timeline

MAX_FINDINGS_PER_CODE = 50   # beyond this, one summary finding says how many more
MOMENT_CODES = ("RAPID_INTO_STOCK", "SPINDLE_OFF_CUT", "HOLDER_COLLISION", "PLUNGE_FLAT")


def contact_threshold_mm3(solid: ToolSolid) -> float:
    """The volume (mm^3) of material a tool part must meet to touch it: material thinner on
    average than the tool tolerance over the tool's section is not contact."""
    return max(1e-4, solid.tolerance_mm * math.pi * solid.radius_mm ** 2)


def assumptions(code: str, tool: int, stock: Stock, tool_sources: dict, part: str = "cutter") -> str:
    """What an error finding would rest on that nobody stated ("" when only facts): the stock, the
    tool's shape and size, and, where the shank or the holder met the material, its flute length
    (where the shank starts) and its holder."""
    why = [stock.assumed] if stock.assumed else []
    src = tool_sources.get(int(tool))
    if src is not None:
        rests = {"shape", "diameter"} | ({"flute length"} if part in ("shank", "holder") else set()) \
            | ({"holder"} if part == "holder" else set())
        parts = [a for a in src.assumed if a in rests]
        if src.source == "assumed":
            why.append(f"an assumed tool T{int(tool)} (nobody described it)")
        elif parts:
            why.append(f"T{int(tool)}'s assumed {' and '.join(parts)} (from {src.source})")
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

    def add(self, code: str, sev: str, k: int, msg: str, part: str = "cutter") -> None:
        """A finding of ``code`` at segment k (the ``part`` of its tool met the material)."""
        seg = self.seg
        if sev == ERROR:
            why = assumptions(code, int(seg.tool[k]), self.stock, self.tool_sources, part)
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
            v = timeline.material_met(sweep, blo, bhi, groups_before(s), contact_threshold_mm3(sol))
            if v > contact_threshold_mm3(sol):
                if int(seg.motion[s]) not in reported_motion:
                    reported_motion.add(int(seg.motion[s]))
                    add("RAPID_INTO_STOCK", ERROR, s,
                        f"rapid from X{seg.start[s][0]:.3f} Y{seg.start[s][1]:.3f} Z{seg.start[s][2]:.3f} "
                        f"to X{seg.end[s][0]:.3f} Y{seg.end[s][1]:.3f} Z{seg.end[s][2]:.3f} meets "
                        f"{v:.3f} mm^3 of material still there (the {part} of T{sol.tool.number})",
                        part=part)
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
        thr = contact_threshold_mm3(solids[int(seg.tool[s])])
        v = timeline.material_met(timeline.hull(g), timeline.lo[g], timeline.hi[g], g, thr)
        if v > thr:
            done_stretch.add(int(stretch[s]))
            last = int(seg.line[np.flatnonzero(stretch == stretch[s])[-1]])
            add("SPINDLE_OFF_CUT", ERROR, s, f"feed removes {v:.3f} mm^3 of material with the spindle "
                                             f"stopped (it stays stopped through line {last})")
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
            v = timeline.material_met(sweep, blo, bhi, g, contact_threshold_mm3(sol))
            if v > contact_threshold_mm3(sol):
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
    # flat end mills going down steeper than the machine allows, into material
    d = seg.end - seg.start
    horiz = np.hypot(d[:, 0], d[:, 1])
    angle = np.degrees(np.arctan2(-d[:, 2], horiz))
    flat_tool = np.isin(seg.tool, [t for t, sol in solids.items() if sol.tool.shape == "flat"])
    cand = np.flatnonzero(keep & flat_tool & (seg.kind != canon.RAPID) & (d[:, 2] < 0) & (angle > max_ramp_deg + 1e-9))
    seen = set()
    unchecked = 0
    for s in cand.tolist():
        if int(seg.motion[s]) in seen:
            continue
        if found.full("PLUNGE_FLAT"):
            unchecked += 1              # enough said; each check costs a local boolean
            continue
        sol = solids[int(seg.tool[s])]
        sweep = hull_of(sol.cutter_points, np.array([seg.start[s], seg.end[s]]))
        blo, bhi = np.asarray(sweep.bounding_box()[:3]), np.asarray(sweep.bounding_box()[3:])
        v = timeline.material_met(sweep, blo, bhi, groups_before(s), contact_threshold_mm3(sol))
        if v > contact_threshold_mm3(sol):
            seen.add(int(seg.motion[s]))
            add("PLUNGE_FLAT", WARNING, s,
                f"flat end mill T{sol.tool.number} goes down at {angle[s]:.1f} deg into material "
                f"(machine allows {max_ramp_deg:g} deg ramps); ramp or helix in instead")
    findings = found.findings()
    if unchecked:
        findings.append(Finding(WARNING, "PLUNGE_FLAT", None,
                                f"{unchecked} more descents steeper than {max_ramp_deg:g} deg not checked "
                                f"after the first {MAX_FINDINGS_PER_CODE} plunges"))
    return findings
