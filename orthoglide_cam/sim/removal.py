"""Stock removal with manifold3d on a machine whose tool keeps its axis along the program's +z
(3-axis): the machined part, and the moment checks on the way (``moments``).

The part is the stock minus the swept volume of every motion. The sweep of a convex tool along a
straight segment is exactly the convex hull of the tool at its two end positions; arcs and helices
are split into chords whose sagitta stays under ``arc_tolerance_mm`` (``segments``). Tools are
polyhedra that circumscribe the real cutter (``solids``: every face at or outside the true
surface, the farthest vertex at most ``tool_tolerance_mm`` outside), so the simulated part is
never thicker than the real one.

Scaling: consecutive segments on one vertical plane whose path is convex seen from below (a
valley, a plunge-across-retract slot) are one hull, because a tool whose cross-sections grow
upwards sweeps exactly the hull of its positions there (``_merge_runs`` says why). Motions that
touch no stock are culled; hulls are unioned in chronological chunks in worker processes, each
by a tree of small evaluated ``Manifold.batch_boolean`` batches (``workers``), and the chunk
unions are subtracted from the stock in one batch. (Spatial tiles were measured and rejected: on
a quarter of bear.nc each tile's box-minus-sweeps cost 2.2 times the CPU per sweep of the chunks,
sweeps crossing tiles counted 1.7 times.) The default tool tolerance follows the program's mean
cut depth (``stock.tool_tolerance_for``).

Checks that depend on the moment (a rapid into material, a cut with the spindle stopped, the
holder rubbing, a flat plunge) test the motion's sweep against the stock minus the cuts made
*before* it, only where its bounding box meets them: the latest cuts first, and a sweep is
cleared as soon as they leave no more than the contact threshold in it (``timeline.Timeline``).
Probe moves end where they trip (``probes``).

A table machine's removal is ``table.simulate``, in the part frame; ``simulation.simulate``
chooses between the two. The fit check (STOCK_OUTSIDE_CUBE) needs no simulation (``fit``); the
workspace check (OUT_OF_WORKSPACE) is ``reach.check``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .. import canon
from ..output.atomic import atomic_path
from ..machine import Machine
from .moments import moment_checks
from .probes import probe_findings, probes_to_contact
from .segments import ARC_TOLERANCE_MM, Segments, motion_segments, tool_for, with_a_tool
from .solids import TOOL_TOLERANCE_MM, cut_off, tool_solid
from .stock import Stock, manifold_to_trimesh, tool_tolerance_for
from .timeline import Timeline
from .workers import subtract_unions, union_chunk


@dataclass
class SimResult:
    """The machined part and what the simulation found (program frame, mm)."""
    part: object                       # manifold3d.Manifold
    stock: Stock
    stock_volume_mm3: float
    part_volume_mm3: float
    removed_volume_mm3: float
    part_bbox_mm: np.ndarray           # (6,) or NaN if nothing is left
    findings: list = field(default_factory=list)
    segments: int = 0                  # straight segments after arcs were split
    cutting_segments: int = 0          # of them, those that touch the stock
    sweeps: int = 0                    # hulls after merging runs
    tool_tolerance_mm: float = TOOL_TOLERANCE_MM
    arc_tolerance_mm: float = ARC_TOLERANCE_MM
    elapsed_s: float = 0.0
    worker_peak_mb: float = 0.0        # largest resident set of a worker process (0: none ran)
    probes: list = field(default_factory=list)   # ProbeContact per probe move, in program order
    # the cuts in program order (the moment checks' ``Timeline``) and the motion each starts at:
    # "is there material here at this moment" for the checks after the simulation (the body's)
    timeline: object = field(default=None, repr=False)
    group_first_motion: np.ndarray | None = field(default=None, repr=False)

    def material_after(self, solid, lo, hi, motion: int, threshold_mm3: float = 0.0) -> float:
        """Volume (mm^3) of stock inside ``solid`` (a manifold with box [lo, hi], program frame)
        once every cut up to and through motion ``motion`` is made (cuts that run on past it
        too): material that is certainly there while that motion runs."""
        if self.timeline is None or self.group_first_motion is None:
            return float((solid ^ self.part).volume())
        before = int(np.searchsorted(self.group_first_motion, motion, side="right"))
        # every cut that has begun by then is subtracted: a superset of what is cut at that moment
        n = len(self.group_first_motion)
        return self.timeline.material_met(solid, np.asarray(lo, float), np.asarray(hi, float),
                                          before if before <= n else n, threshold_mm3)

    @property
    def watertight(self) -> bool:
        """manifold3d results are closed oriented 2-manifolds unless it reports an error."""
        return self.part.status().name == "NoError"

    def to_trimesh(self):
        return manifold_to_trimesh(self.part)

    def summary(self) -> dict:
        return {
            "stock_volume_mm3": self.stock_volume_mm3,
            "removed_volume_mm3": self.removed_volume_mm3,
            "part_volume_mm3": self.part_volume_mm3,
            "part_bbox_mm": [float(v) for v in self.part_bbox_mm],
            "stock_box_mm": [float(v) for v in self.stock.box_mm],
            "segments": self.segments,
            "cutting_segments": self.cutting_segments,
            "sweeps": self.sweeps,
            "part_triangles": int(self.part.num_tri()),
            "part_watertight": self.watertight,
            "tool_tolerance_mm": self.tool_tolerance_mm,
            "arc_tolerance_mm": self.arc_tolerance_mm,
            "elapsed_s": self.elapsed_s,
            "worker_peak_mb": self.worker_peak_mb,
            "probes": [p.to_dict() for p in self.probes],
        }


def _merge_runs(seg: Segments, keep: np.ndarray, solids: dict, stock_top: float) -> np.ndarray:
    """Group ids for the kept segments. A run merges consecutive, continuous segments of one
    tool and one kind whose tip path lies on one vertical plane, heads one way along it and is
    convex seen from below (slope non-decreasing, a plunge first, a retract last). For a tool whose
    horizontal sections never shrink upwards, path (+) tool equals hull(path) (+) tool below the
    run's lowest tip + flute length: a point above the path within the tool's reach is inside the
    tool anyway. So the hull of the run is exact in the stock when the flutes reach its top."""
    idx = np.flatnonzero(keep)
    gid = np.full(len(seg), -1, dtype=np.int64)
    if not len(idx):
        return gid
    s, e = seg.start, seg.end
    d = e - s
    h = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(h > 1e-9, d[:, 2] / h, np.where(d[:, 2] < 0, -np.inf, np.inf))
    ux = np.where(h > 1e-9, d[:, 0] / np.where(h > 0, h, 1), 0.0)
    uy = np.where(h > 1e-9, d[:, 1] / np.where(h > 0, h, 1), 0.0)
    reach = {t: solids[t].reach_mm for t in solids}
    sl, uxl, uyl, hl = slope.tolist(), ux.tolist(), uy.tolist(), (h > 1e-9).tolist()
    kind, tool, rpm = seg.kind.tolist(), seg.tool.tolist(), (seg.spindle_rpm != 0).tolist()
    cont = np.zeros(len(seg), dtype=bool)
    cont[1:] = np.all(np.abs(s[1:] - e[:-1]) <= 1e-9, axis=1) & keep[1:] & keep[:-1]
    contl, zs, ze = cont.tolist(), s[:, 2].tolist(), e[:, 2].tolist()
    sx, sy = s[:, 0].tolist(), s[:, 1].tolist()
    g = -1
    run_dir = None
    run_slope = -math.inf
    run_zmin = math.inf
    run_origin = (0.0, 0.0)
    for i in idx.tolist():
        ok = contl[i] and kind[i] == kind[i - 1] and tool[i] == tool[i - 1] and rpm[i] == rpm[i - 1] \
            and kind[i] != canon.RAPID
        if ok and sl[i] < run_slope - 1e-9:
            ok = False
        if ok and hl[i]:
            if run_dir is None:
                run_dir = (uxl[i], uyl[i])
            else:
                # same direction and on the run's line (lateral offset of this start)
                dot = uxl[i] * run_dir[0] + uyl[i] * run_dir[1]
                lat = abs((sx[i] - run_origin[0]) * run_dir[1] - (sy[i] - run_origin[1]) * run_dir[0])
                ok = dot > 1 - 1e-12 and lat <= 1e-7
        zmin = min(run_zmin, zs[i], ze[i]) if ok else min(zs[i], ze[i])
        if ok and zmin + reach[tool[i]] < stock_top - 1e-9:
            ok = False
        if not ok:
            g += 1
            run_dir = (uxl[i], uyl[i]) if hl[i] else None
            run_origin = (sx[i], sy[i])
            zmin = min(zs[i], ze[i])
        run_slope = sl[i]
        run_zmin = zmin
        gid[i] = g
    return gid


CUTTER_CUT_STEP_MM = 0.05    # the heights the union's cutters are cut off at (fewer distinct solids)


def _cutters_below(solids, tools: np.ndarray, need_mm: np.ndarray):
    """The cutter of each sweep for the union, cut off by a horizontal plane at least ``need_mm``
    above its tip (rounded up to CUTTER_CUT_STEP_MM), when that is below its top. Exact for the
    part: every point of hull(tool + path) at a height z is t + c with c in the hull of the path
    (c_z >= its lowest tip), so where z is at most the material's highest under the sweep, t lies
    in the cut-off tool, and the cut-off hull is inside the full one. The rest of the sweep is in
    the air: fewer triangles (15 % on the generated relief) for the same part.
    Returns (point sets, index of each sweep's)."""
    sets, index, variant = [], {}, np.zeros(len(tools), dtype=np.int64)
    steps = np.ceil(np.asarray(need_mm, float) / CUTTER_CUT_STEP_MM - 1e-9).astype(np.int64)
    for i, (t, k) in enumerate(zip(np.asarray(tools).tolist(), steps.tolist())):
        sol = solids[int(t)]
        height = k * CUTTER_CUT_STEP_MM
        key = (int(t), k) if 0 < height < sol.reach_mm else (int(t), None)
        if key not in index:
            pts = sol.cutter_points
            if key[1] is not None:
                pts = cut_off(pts, height)
            index[key] = len(sets)
            sets.append(pts)
        variant[i] = index[key]
    return sets, variant


def simulate(motions, tools: dict, stock: Stock, machine: Machine | None = None, *, progress=None,
             workers: int = 2, tool_tolerance_mm: float | None = None,
             arc_tolerance_mm: float = ARC_TOLERANCE_MM, files=None,
             chunk_sweeps: int = 256, tool_sources: dict | None = None) -> SimResult:
    """Cut ``stock`` with every motion and check the moments that matter. ``tools`` maps tool
    number -> ``machine.Tool`` (a program without M6 uses the only tool given). ``progress`` is
    called as ``progress(done, total)`` while chunks finish. ``workers`` processes share the
    unions (1 = in this process). ``tool_tolerance_mm`` None: ``tool_tolerance_for`` the
    program (finer for shallow reliefs). ``tool_sources`` (``tooling.ToolSource`` per tool): what
    of each tool is assumed; a finding resting on an assumed tool or stock is a warning. A
    table machine's is ``table.simulate`` (``simulation.simulate`` chooses)."""
    if not isinstance(stock, Stock):
        stock = Stock.from_box(stock)
    t_start = time.perf_counter()
    if isinstance(motions, canon.Program):
        files = files or motions.files
        motions = motions.motions
    max_ramp = machine.max_ramp_angle_deg if machine is not None else 5.0
    seg = with_a_tool(motion_segments(motions, arc_tolerance_mm), tools)
    if tool_tolerance_mm is None:
        tool_tolerance_mm = tool_tolerance_for(seg, stock.box_mm, tools)
    used = sorted({int(t) for t in np.unique(seg.tool)}) if len(seg) else []
    solids = {t: tool_solid(tool_for(tools, t), tool_tolerance_mm) for t in used}
    motions, probes = probes_to_contact(motions, solids, stock)
    if probes:
        seg = with_a_tool(motion_segments(motions, arc_tolerance_mm), tools)
    sb = stock.box_mm
    stock_top = float(sb[5])
    # ---- cull: cutter sweep bounding box against the stock box
    K = len(seg)
    # per tool, then per segment (a Python loop over the segments costs seconds on 1M motions)
    numbers = np.array(used, dtype=np.int64)
    of_seg = np.searchsorted(numbers, seg.tool) if K else np.zeros(0, np.int64)
    R = np.array([solids[t].cutter_points[:, :2].max() for t in used])[of_seg] if K else np.zeros(0)
    reach = np.array([solids[t].reach_mm for t in used])[of_seg] if K else np.zeros(0)
    lo = np.minimum(seg.start, seg.end) - np.column_stack([R, R, np.zeros(K)])
    hi = np.maximum(seg.start, seg.end) + np.column_stack([R, R, reach])
    eps = 1e-9
    touch = np.all(lo < sb[3:] - eps, axis=1) & np.all(hi > sb[:3] + eps, axis=1)
    zero_len = np.all(np.abs(seg.end - seg.start) < 1e-12, axis=1)
    # a probe move ends at first contact (probes_to_contact): it removes nothing and is no cut
    keep = touch & ~zero_len & (seg.kind != canon.PROBE)
    gid = _merge_runs(seg, keep, solids, stock_top)
    kept = np.flatnonzero(keep)
    G = int(gid.max()) + 1 if len(kept) else 0
    # ---- per group: path points (first start, then every end), tool, bbox
    if G:
        kg = gid[kept]
        first_of = np.flatnonzero(np.r_[True, kg[1:] != kg[:-1]])
        counts = np.diff(np.r_[first_of, len(kept)])
        offsets = np.r_[0, np.cumsum(counts + 1)]
        paths = np.empty((offsets[-1], 3))
        starts_at = offsets[:-1]
        paths[starts_at] = seg.start[kept[first_of]]
        pos = np.arange(len(kept)) - first_of[np.repeat(np.arange(G), counts)]
        paths[starts_at[np.repeat(np.arange(G), counts)] + 1 + pos] = seg.end[kept]
        group_tool = seg.tool[kept[first_of]].astype(int)
        glo = np.minimum.reduceat(lo[kept], first_of, axis=0)
        ghi = np.maximum.reduceat(hi[kept], first_of, axis=0)
    else:
        offsets = np.zeros(1, dtype=int)
        paths = np.zeros((0, 3))
        group_tool = np.zeros(0, dtype=int)
        glo = ghi = np.zeros((0, 3))
    # ---- the cuts in program order, for the moment checks and the screen (material_top): a
    # sweep that provably meets no material removes nothing, and is left out of the union
    timeline = Timeline(stock, paths, offsets, group_tool, solids, glo, ghi)
    highest = timeline.top.highest_before(glo, ghi, np.arange(G)) if G else np.zeros(0)
    cutting = np.flatnonzero(~((glo[:, 2] >= highest) | timeline.inside_previous)) if G else np.zeros(0, int)
    # ---- union chunks (chronological: neighbouring sweeps overlap, so unions stay small), each
    # sweep's cutter cut off above the highest the material can be under it (_cutters_below)
    cutters, variant = _cutters_below(solids, group_tool[cutting], highest[cutting] - glo[cutting, 2])
    clip_lo, clip_hi = sb[:3] - 0.5, sb[3:] + 0.5
    jobs = []
    for a in range(0, len(cutting), chunk_sweeps):
        groups = cutting[a:a + chunk_sweeps]
        n_pts = offsets[groups + 1] - offsets[groups]
        rows = np.repeat(offsets[groups] - np.r_[0, np.cumsum(n_pts)[:-1]], n_pts) + np.arange(n_pts.sum())
        used_here = variant[a:a + chunk_sweeps]
        jobs.append((paths[rows], np.r_[0, np.cumsum(n_pts)], {int(v): cutters[v] for v in np.unique(used_here)},
                     used_here, clip_lo, clip_hi))
    part, worker_peak_mb = subtract_unions(stock.solid, union_chunk, jobs, workers, progress)
    stock_volume = stock.volume_mm3
    part_volume = float(part.volume())
    if progress:
        progress(len(jobs) + 1, len(jobs) + 1)
    # ---- the moment checks
    findings = moment_checks(seg, gid, keep, solids, timeline, stock, max_ramp, files, tool_sources or {})
    findings += probe_findings(probes, stock, files, tool_sources)
    bb = np.asarray(part.bounding_box(), float) if not part.is_empty() else np.full(6, np.nan)
    return SimResult(part=part, stock=stock, stock_volume_mm3=stock_volume, part_volume_mm3=part_volume,
                     removed_volume_mm3=stock_volume - part_volume, part_bbox_mm=bb, findings=findings,
                     segments=K, cutting_segments=int(keep.sum()), sweeps=G,
                     tool_tolerance_mm=tool_tolerance_mm, arc_tolerance_mm=arc_tolerance_mm,
                     elapsed_s=time.perf_counter() - t_start, worker_peak_mb=worker_peak_mb,
                     probes=probes, timeline=timeline,
                     group_first_motion=(seg.motion[kept[first_of]].astype(np.int64) if G else np.zeros(0, np.int64)))


def write_stl(result: SimResult, path, staged: bool = False) -> None:
    """The machined part as binary STL, written atomically (``staged``: ``path`` is already an
    ``OutputSet`` temporary file, see ``atomic.atomic_write``)."""
    mesh = result.to_trimesh()
    with atomic_path(path, staged) as tmp:
        mesh.export(str(tmp), file_type="stl")
