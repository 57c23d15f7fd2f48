"""The machine page: one self-contained HTML file describing a machine's workspace and velocity
factors (paper figures 3-4 and section 3.3), optionally two designs side by side.

Contents: the table of derived figures (L, cube, strokes, psi range, workspace volume, largest
cube, t-connectedness), the octree workspace in four 3D views, octree cross sections through chosen
planes (like the paper's figure 4), psi along the cube diagonal, and psi_max / psi_min / kappa /
joint-rate amplification maps with the psi bounds drawn.
"""
from __future__ import annotations

import html
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from . import htmlpage
from ..checks import workspace as W
from ..output.atomic import atomic_write
from ..machine import ASSUMED_JERK_PER_S

AXES = "xyz"
RENDER_CELLS = 64            # the 3D views draw the workspace on at most this many cells per axis
# (title, elevation, azimuth, the axis the view looks along: its ticks would overprint)
VIEWS = (("isometric", 28, -58, None), ("front, along +y", 0, -90, 1), ("side, along -x", 0, 0, 0),
         ("top, along -z", 90, -90, 2))


# ------------------------------------------------------------------------------- analysis
@dataclass(frozen=True)
class MachineAnalysis:
    machine: object
    workspace: W.Workspace                 # strokes + psi bounds + singularities
    stroke_workspace: W.Workspace          # strokes + singularities only
    cube_fit: W.CubeFit
    connectivity: W.Connectivity
    cube_contained: W.Containment
    cube_extremes: W.CubeExtremes
    monte_carlo_mm3: tuple[float, float] | None
    planes: tuple[tuple[int, float], ...]
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)   # tool direction of the amplification map
    # a machine with a rotary table: the analysis above is of the machine under the table (its
    # ``positioner``, what places the tool point); the table's own section reads this
    table_machine: object = None


def default_planes(machine) -> tuple[tuple[int, float], ...]:
    """Sections through the cube's bottom face (Q2), its centre, the isotropic point and its top
    face (Q1). The machine is symmetric under permuting axes, so z sections say it all."""
    t2, c, t1 = machine.cube_min[2], machine.cube_centre[2], machine.cube_max[2]
    return ((2, float(t2)), (2, float(c)), (2, 0.0), (2, float(t1)))


def analyse(machine, *, resolution_mm: float = W.DEFAULT_RESOLUTION_MM, planes=None,
            monte_carlo_points: int = 500_000, direction=(1.0, 0.0, 0.0)) -> MachineAnalysis:
    table_machine = None
    if machine.kinematics.positioner is not machine.kinematics:
        table_machine = machine
        machine = machine.replace(kinematics=machine.kinematics.positioner)
    ws = W.compute(machine, resolution_mm=resolution_mm)
    strokes = W.compute(machine, resolution_mm=resolution_mm, psi=False)
    mc = W.monte_carlo_volume(machine, monte_carlo_points) if monte_carlo_points else None
    planes = default_planes(machine) if planes is None else tuple(W.parse_plane(p) for p in planes)
    d = np.asarray(direction, float)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.linalg.norm(d) > 0:
        raise ValueError(f"direction must be a non-zero 3-vector, got {direction!r}")
    d = tuple(float(x) for x in d / np.linalg.norm(d))
    return MachineAnalysis(machine, ws, strokes, W.largest_cube(ws, machine), W.connectivity(ws),
                           W.contains_box(machine, machine.cube_min, machine.cube_max),
                           W.cube_extremes(machine, direction=d), mc, planes, d, table_machine)


# ------------------------------------------------------------------------------------ table
def _vec(v, fmt="{:.3f}") -> str:
    v = np.asarray(v, float)
    return fmt.format(v[0]) if np.allclose(v, v[0]) else ", ".join(fmt.format(x) for x in v)


def _pt(v) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in np.asarray(v, float)) + ")"


def _cube_joint_text(m) -> str:
    """Exact joint range over the cube (``Kinematics.joint_range``) against the strokes."""
    try:
        lo, hi = m.kinematics.joint_range(m.cube_min, m.cube_max)
    except Exception as e:                      # a hand-set L too short for the cube
        return f"not reachable: {e}"
    margin = np.minimum(lo - m.joint_min_mm, m.joint_max_mm - hi)
    return (f"{_vec(lo)} .. {_vec(hi)} mm; margin to the strokes {_vec(margin)} mm"
            + (" (the strokes do NOT cover the cube)" if np.any(margin < -1e-6) else ""))


def derived_rows(a: MachineAnalysis) -> list[tuple[str, str]]:
    m, ws, st = a.machine, a.workspace, a.stroke_workspace
    d = m.kinematics.describe()
    e = a.cube_extremes
    proof = {True: "yes (proved over the whole cube by the octree bounds)", False: "NO",
             None: "undecided at the proof's depth limit"}[a.cube_contained.contained]
    rows = [
        ("machine", m.name), ("source", m.source),
        ("kinematics", m.kinematics.name),
        *m.kinematics.design_rows(),
        ("prescribed cube side", f"{d['cube_side_mm']:.3f} mm"),
        ("cube, machine frame", f"{_pt(m.cube_min)} .. {_pt(m.cube_max)} mm"),
        ("cube centre", f"{_pt(m.cube_centre)} mm (the isotropic point is the origin)"),
        ("joint strokes", f"{_vec(m.joint_min)} .. {_vec(m.joint_max)} mm "
                          f"(length {_vec(m.joint_max - m.joint_min)} mm)"),
        ("joint range the cube needs", _cube_joint_text(m)),
        ("psi over the cube", f"[{e.psi_min:.4f}, {e.psi_max:.4f}] (grid 41^3 with vertices); "
                              f"psi_max at {', '.join(_pt(p) for p in e.psi_max_at_mm[:2])}, "
                              f"psi_min at {_pt(e.psi_min_at_mm[0])}"),
        ("kappa over the cube", f"<= {e.kappa_max:.4f}, at {_pt(e.kappa_max_at_mm[0])}"),
        ("joint-rate amplification over the cube", f"|J^-1 u| <= {e.amplification_max:.4f} for u = {_pt(e.direction)}"),
        ("cube inside the workspace", proof),
        ("workspace volume (strokes, psi bounds)",
         f"{ws.volume_mm3 / 1e6:.3f} +- {ws.volume_error_mm3 / 1e6:.3f} dm^3 "
         f"(octree {ws.depth} levels, {ws.cell_mm:.2f} mm cells, {ws.elapsed_s:.2f} s)"),
    ]
    if a.monte_carlo_mm3 is not None:
        v, s = a.monte_carlo_mm3
        rows.append(("  Monte-Carlo check", f"{v / 1e6:.3f} +- {s / 1e6:.3f} dm^3 (1 sigma)"))
    rows += [
        ("workspace volume (strokes only)",
         f"{st.volume_mm3 / 1e6:.3f} +- {st.volume_error_mm3 / 1e6:.3f} dm^3"),
        ("prescribed cube volume", f"{np.prod(m.cube_max - m.cube_min) / 1e6:.3f} dm^3"),
        ("largest axis-aligned cube", f"side {a.cube_fit.side_mm:.2f} mm proved inside, "
                                      f"no cube beyond {a.cube_fit.side_upper_mm:.2f} mm; "
                                      f"at {_pt(a.cube_fit.cube_min_mm)} .. {_pt(a.cube_fit.cube_max_mm)}"),
        ("t-connected (one singularity-free region)",
         f"{'yes' if a.connectivity.t_connected else 'NO'}: {a.connectivity.regions} region(s)"
         + (f", {a.connectivity.undecided_mm3 / 1e6:.4f} dm^3 undecided" if a.connectivity.undecided_mm3 else "")),
        ("joint velocity / acceleration", f"{_vec(m.joint_velocity_mm_s, '{:.0f}')} mm/s, "
                                          f"{_vec(m.joint_acceleration_mm_s2, '{:.0f}')} mm/s^2"
                                          + (" (assumed, not published)" if m.limits_assumed else "")),
        ("joint jerk", f"{_vec(m.jerk_limit_mm_s3, '{:.4g}')} mm/s^3"
                       + (f" (assumed: {ASSUMED_JERK_PER_S:g} x the acceleration per second)" if m.jerk_assumed else "")),
    ]
    return rows


def table_rows(m) -> list[tuple[str, str]]:
    """The rotary table's figures: layout, each axis' travel and limits, pivots, the part's place,
    and where on the table a part can be machined (``table_reach``)."""
    from ..checks import table_reach
    k = m.kinematics
    rows = [("table layout", f"{k.layout} (LinuxCNC xyz{k.layout.lower()}-trt conventions: a positive "
                             "angle turns the part right-handed about the + machine axis)")]
    for ax in k.axes:
        rows.append((f"{ax.name.upper()} axis", f"travel {ax.range_deg[0]:g} .. {ax.range_deg[1]:g} deg; "
                     f"{ax.velocity_deg_s:g} deg/s, {ax.acceleration_deg_s2:g} deg/s^2, "
                     f"jerk {ax.jerk_limit_deg_s3:.4g} deg/s^3"
                     + (f" (assumed: {ASSUMED_JERK_PER_S:g} x the acceleration per second)" if ax.jerk_assumed else "")))
    rows += [("rotation point", f"{_pt(k.rot_point_mm)} mm, machine frame, every angle 0"),
             ("tilting axis offset from it", f"{_pt(k.offset_mm)} mm"),
             ("program zero on the table", f"{_pt(k.part_offset_mm)} mm from the rotation point"
                                           + (" (assumed: the machine file does not place the part)"
                                              if k.part_offset_assumed else ""))]
    return rows + table_reach.orientation_rows(m)


def fig_part_regions(m) -> Figure:
    """Part-frame sections through program zero (y = 0 and z = 0): the region whose tool points
    are in the cube at each named orientation (outlines) and at every orientation (filled)."""
    from ..checks import table_reach
    fig = Figure(figsize=(11, 5.2))
    for col, plane in enumerate((1, 2)):
        ax = fig.add_subplot(1, 2, col + 1)
        u, axes, named, common = table_reach.part_sections(m, plane)
        ext = (u[0], u[-1], u[0], u[-1])
        ax.imshow(common, origin="lower", extent=ext, cmap=ListedColormap(["white", "#9ecae1"]),
                  interpolation="nearest")
        for i, (label, grid) in enumerate(named):
            ax.contour(u, u, grid.astype(float), levels=[0.5], colors=[f"C{i}"], linewidths=1.2)
            ax.plot([], [], color=f"C{i}", label=label)
        ax.plot([0], [0], "k+", ms=10)
        ax.set_xlabel(f"part {AXES[axes[0]]} (mm)")
        ax.set_ylabel(f"part {AXES[axes[1]]} (mm)")
        ax.set_title(f"part frame, {AXES[plane]} = 0: filled = at every orientation")
        ax.set_aspect("equal")
        if col == 1:
            ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def convergence_rows(a: MachineAnalysis, last: int = 4) -> list[tuple]:
    """The octree's last levels: the volume bracket narrows as cells halve."""
    rows = []
    for lv in a.workspace.levels[-last:]:
        rows.append((lv.depth, f"{lv.cell_mm:.2f}", f"{lv.cells_classified:,}", f"{lv.inside_cells:,}",
                     f"{lv.boundary_cells:,}", f"{lv.inside_mm3 / 1e6:.3f} .. {(lv.inside_mm3 + lv.boundary_mm3) / 1e6:.3f}",
                     f"{lv.volume_mm3 / 1e6:.3f} +- {lv.volume_error_mm3 / 1e6:.3f}"))
    if a.monte_carlo_mm3 is not None:
        v, e = a.monte_carlo_mm3
        rows.append(("Monte Carlo", "", "", "", "", "", f"{v / 1e6:.3f} +- {e / 1e6:.3f} (1 sigma)"))
    return rows


CONVERGENCE_HEADER = ("depth", "cell mm", "cells classified", "inside", "boundary", "bracket dm^3", "volume dm^3")


# ---------------------------------------------------------------------------------- figures
def _render_grid(ws: W.Workspace) -> tuple[np.ndarray, np.ndarray, float]:
    """Inside cells on a grid of at most RENDER_CELLS per axis: a coarse cell is drawn when most
    of its fine cells are inside (drawing, not analysis)."""
    g = ws.grid(False)
    f = max(1, g.shape[0] // RENDER_CELLS)
    if f > 1:
        n = g.shape[0] // f
        g = g[:n * f, :n * f, :n * f].reshape(n, f, n, f, n, f).mean(axis=(1, 3, 5)) >= 0.5
    return g, ws.root_min_mm, ws.grid_cell_mm * f


def surface_quads(grid: np.ndarray, origin, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Exposed faces of a boolean voxel grid as quads (Q, 4, 3) mm and outward normals (Q, 3)."""
    quads, normals = [], []
    pad = np.pad(grid, 1)
    for ax in range(3):
        for sign in (-1, 1):
            nb = np.roll(pad, -sign, axis=ax)
            idx = np.argwhere(pad & ~nb) - 1          # cells whose neighbour on that side is empty
            if not len(idx):
                continue
            b, c = [a for a in range(3) if a != ax]
            base = idx.astype(float)
            base[:, ax] += 1.0 if sign > 0 else 0.0
            q = np.repeat(base[:, None, :], 4, axis=1)
            q[:, 1, b] += 1
            q[:, 2, b] += 1
            q[:, 2, c] += 1
            q[:, 3, c] += 1
            quads.append(np.asarray(origin) + q * cell)
            nrm = np.zeros((len(idx), 3))
            nrm[:, ax] = sign
            normals.append(nrm)
    if not quads:
        return np.zeros((0, 4, 3)), np.zeros((0, 3))
    return np.concatenate(quads), np.concatenate(normals)


def _cube_edges(lo, hi):
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return [(c[i], c[j]) for i in range(8) for j in range(i + 1, 8) if np.sum(c[i] != c[j]) == 1]


def fig_workspace_3d(a: MachineAnalysis) -> Figure:
    m = a.machine
    grid, origin, cell = _render_grid(a.workspace)
    quads, normals = surface_quads(grid, origin, cell)
    light = np.array([0.4, -0.6, 0.7])
    shade = 0.35 + 0.65 * np.clip(normals @ (light / np.linalg.norm(light)), 0, 1)
    z = quads[:, :, 2].mean(axis=1)
    zn = (z - z.min()) / max(np.ptp(z), 1e-9)
    base = np.stack([0.25 + 0.5 * zn, 0.55 + 0.2 * zn, 0.85 - 0.4 * zn], 1)
    colours = np.clip(base * shade[:, None], 0, 1)
    fig = Figure(figsize=(13, 11.5))
    lo, hi = quads.reshape(-1, 3).min(0), quads.reshape(-1, 3).max(0)
    for k, (title, elev, azim, along) in enumerate(VIEWS):
        ax = fig.add_subplot(2, 2, k + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(quads, facecolors=colours, edgecolors="none"))
        for p, q in _cube_edges(m.cube_min, m.cube_max):
            ax.plot(*zip(p, q), color="crimson", lw=1.4, zorder=10)
        ax.scatter([0], [0], [0], color="k", s=18, zorder=11)
        ax.set_xlim(lo[0], hi[0]); ax.set_ylim(lo[1], hi[1]); ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(hi - lo, zoom=1.2)
        ax.view_init(elev=elev, azim=azim)
        if along is not None:
            ax.set_proj_type("ortho")        # views along an axis: front and back cube edges coincide
        for i, axis in enumerate((ax.xaxis, ax.yaxis, ax.zaxis)):
            axis.set_label_text("" if i == along else f"{AXES[i]} mm")
            if i == along:
                axis.set_ticks([])
        ax.set_title(title, fontsize=10)
    fig.suptitle(f"{m.name}: octree workspace ({a.workspace.cell_mm:.2f} mm cells, drawn at "
                 f"{cell:.1f} mm); red: prescribed cube, dot: isotropic point", fontsize=10)
    return fig


SECTION_CMAP = ListedColormap(["#ffffff", "#f3c98b", "#8fc98f"])


def fig_sections(a: MachineAnalysis, n: int = 241) -> Figure:
    """Octree cross sections (paper fig. 4): octree cells cut by the plane, over the pointwise
    classification (green: usable, orange: within the strokes but psi out of bounds)."""
    m, ws = a.machine, a.workspace
    planes = a.planes
    cols = min(2, len(planes))
    rows = -(-len(planes) // cols)
    fig = Figure(figsize=(6.2 * cols, 5.6 * rows))
    # the usable workspace with a margin (where the strokes-only region shows), not the whole root cube
    cover = np.concatenate([ws.inside_corner_mm, ws.boundary_corner_mm])
    sizes_all = np.concatenate([ws.root_side_mm / 2.0 ** ws.inside_depth, np.full(len(ws.boundary_corner_mm), ws.cell_mm)])
    root_lo = cover.min(axis=0) - 30.0
    root_hi = (cover + sizes_all[:, None]).max(axis=0) + 30.0
    for k, (axis, off) in enumerate(planes):
        ua, va = [x for x in range(3) if x != axis]
        ext = ((root_lo[ua], root_hi[ua]), (root_lo[va], root_hi[va]))
        mp = W.maps(m, (axis, off), extent_mm=ext, n=n)
        cat = np.where(mp.reachable, 2, np.where(mp.stroke_reachable, 1, 0))
        ax = fig.add_subplot(rows, cols, k + 1)
        ax.imshow(cat, origin="lower", extent=(*ext[0], *ext[1]), cmap=SECTION_CMAP, vmin=0, vmax=2,
                  interpolation="nearest")
        # octree cells cut by the plane: inside (all depths) and finest boundary cells
        sizes = ws.root_side_mm / 2.0 ** ws.inside_depth
        cut = (ws.inside_corner_mm[:, axis] <= off) & (ws.inside_corner_mm[:, axis] + sizes > off)
        rects = _rects(ws.inside_corner_mm[cut], sizes[cut], ua, va)
        ax.add_collection(PolyCollection(rects, facecolors="none", edgecolors="#1f5f1f", linewidths=0.35))
        bc = ws.boundary_corner_mm
        cutb = (bc[:, axis] <= off) & (bc[:, axis] + ws.cell_mm > off)
        rects = _rects(bc[cutb], np.full(cutb.sum(), ws.cell_mm), ua, va)
        ax.add_collection(PolyCollection(rects, facecolors="#d9534f55", edgecolors="none"))
        lo, hi = m.cube_min, m.cube_max
        if lo[axis] <= off <= hi[axis]:
            ax.add_patch(_rect_patch(lo[ua], lo[va], hi[ua] - lo[ua], hi[va] - lo[va]))
        ax.plot([0], [0], "k+", ms=10, mew=1.5)
        ax.set_xlim(*ext[0]); ax.set_ylim(*ext[1]); ax.set_aspect("equal")
        ax.set_xlabel(f"{AXES[ua]} mm"); ax.set_ylabel(f"{AXES[va]} mm")
        ax.set_title(f"section {AXES[axis]} = {off:.1f} mm", fontsize=10)
    fig.suptitle("Cross sections: green usable (strokes + psi bounds), orange strokes only, "
                 "lines inside octree cells, red boundary cells, red box the cube, + isotropic point",
                 fontsize=9)
    return fig


def _rects(corners, sizes, ua, va):
    u0, v0 = corners[:, ua], corners[:, va]
    u1, v1 = u0 + sizes, v0 + sizes
    return np.stack([np.stack([u0, v0], 1), np.stack([u1, v0], 1), np.stack([u1, v1], 1),
                     np.stack([u0, v1], 1)], axis=1)


def _rect_patch(x, y, w, h):
    from matplotlib.patches import Rectangle
    return Rectangle((x, y), w, h, fill=False, edgecolor="crimson", lw=1.6)


OBSTACLE_CMAP = ListedColormap(["#ffffff", "#e8a09a", "#8fc98f"])


def fig_obstacles(machine, ow, planes, n: int = 201) -> Figure:
    """Sections of the workspace with obstacles beside the free one: green where the spindle's
    gauge line can go with the body clear of every obstacle, red where the machine reaches but its
    body would meet one, the obstacles' outlines (blue; the table's top as a line) and the cube."""
    from ..checks import body
    cells = body.obstacle_cells(machine, ow.obstacles)
    lo, hi = machine.cube_min - 40.0, machine.cube_max + 40.0
    cols = min(2, len(planes))
    rows = -(-len(planes) // cols)
    fig = Figure(figsize=(6.2 * cols, 5.6 * rows))
    for k, (axis, off) in enumerate(planes):
        ua, va = [x for x in range(3) if x != axis]
        u = np.linspace(lo[ua], hi[ua], n)
        v = np.linspace(lo[va], hi[va], n)
        U, V = np.meshgrid(u, v)
        P = np.zeros((U.size, 3))
        P[:, ua], P[:, va], P[:, axis] = U.ravel(), V.ravel(), off
        reach = cells.base.reachable(P)
        free = cells.reachable(P)
        cat = np.where(free, 2, np.where(reach, 1, 0)).reshape(U.shape)
        ax = fig.add_subplot(rows, cols, k + 1)
        ax.imshow(cat, origin="lower", extent=(lo[ua], hi[ua], lo[va], hi[va]), cmap=OBSTACLE_CMAP,
                  vmin=0, vmax=2, interpolation="nearest")
        from matplotlib.patches import Rectangle
        for ob in ow.obstacles:
            c, h = ob.centre, ob.world_half
            if ob.name == "table":
                top = c[2] + h[2]
                if axis != 2:
                    ax.axhline(top, color="#1f4e9f", lw=1.2) if va == 2 else ax.axvline(top, color="#1f4e9f", lw=1.2)
                continue
            if c[axis] - h[axis] <= off <= c[axis] + h[axis]:
                ax.add_patch(Rectangle((c[ua] - h[ua], c[va] - h[va]), 2 * h[ua], 2 * h[va], fill=False,
                                       edgecolor="#1f4e9f", lw=1.4))
        cmin, cmax = machine.cube_min, machine.cube_max
        if cmin[axis] <= off <= cmax[axis]:
            ax.add_patch(_rect_patch(cmin[ua], cmin[va], cmax[ua] - cmin[ua], cmax[va] - cmin[va]))
        ax.set_xlim(lo[ua], hi[ua]); ax.set_ylim(lo[va], hi[va]); ax.set_aspect("equal")
        ax.set_xlabel(f"{AXES[ua]} mm"); ax.set_ylabel(f"{AXES[va]} mm")
        ax.set_title(f"section {AXES[axis]} = {off:.1f} mm", fontsize=10)
    fig.suptitle("Where the gauge line can go: green with the body clear of the obstacles, red where the "
                 "body would meet one; blue the obstacles, red box the cube", fontsize=9)
    return fig


def obstacle_rows(ow) -> list[tuple[str, str]]:
    w, f = ow.workspace, ow.free
    v, s = ow.monte_carlo_mm3
    return [("obstacles (machine frame)", "; ".join(o.describe() for o in ow.obstacles)),
            ("workspace free of them", f"{w.volume_mm3 / 1e6:.3f} +- {w.volume_error_mm3 / 1e6:.3f} dm^3 "
                                       f"(octree, {w.cell_mm:.2f} mm cells)"),
            ("  Monte-Carlo check", f"{v / 1e6:.3f} +- {s / 1e6:.3f} dm^3 (1 sigma): "
                                    + ("within" if ow.agrees else "OUTSIDE") + " the octree's bracket"),
            ("workspace without them", f"{f.volume_mm3 / 1e6:.3f} +- {f.volume_error_mm3 / 1e6:.3f} dm^3")]


def fig_diagonal(a: MachineAnalysis) -> Figure:
    """psi_1..3 along the diagonal p = t (1,1,1): where the design puts Q1 and Q2."""
    m = a.machine
    pad = 0.25 * float(m.cube_max[0] - m.cube_min[0])
    t = np.linspace(m.cube_min[0] - pad, m.cube_max[0] + pad, 800)
    P = np.repeat(t[:, None], 3, axis=1)
    psi = np.full((len(P), 3), np.nan)
    ok = W.reachable(m, P, psi=False)          # within the strokes, on the isotropic side
    psi[ok] = m.kinematics.velocity_factors(P[ok])
    lo, hi = m.kinematics.velocity_factor_range
    fig = Figure(figsize=(7.5, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    for k, name in enumerate(("psi_1", "psi_2", "psi_3")):
        ax.plot(t, psi[:, k], lw=1.5, label=name)
    ax.axhline(hi, color="k", ls="--", lw=1); ax.axhline(lo, color="k", ls="--", lw=1)
    ax.axvspan(m.cube_min[0], m.cube_max[0], color="crimson", alpha=0.08)
    for x, name in ((m.cube_min[0], "Q2"), (m.cube_max[0], "Q1"), (0.0, "isotropic")):
        ax.axvline(x, color="crimson" if name != "isotropic" else "grey", lw=0.8)
        ax.text(x, hi * 1.6, name, ha="center", fontsize=8)
    ax.set_yscale("log"); ax.set_ylim(lo / 2, hi * 2)
    ax.set_xlabel("t mm, P = t (1, 1, 1)"); ax.set_ylabel("velocity factor psi")
    ax.set_title(f"psi along the diagonal; dashed: bounds [{lo:.4g}, {hi:.4g}], shaded: the cube", fontsize=10)
    ax.legend(fontsize=8)
    return fig


def fig_maps(a: MachineAnalysis, n: int = 161) -> Figure:
    m = a.machine
    lo_b, hi_b = m.kinematics.velocity_factor_range
    planes = a.planes
    fig = Figure(figsize=(17, 3.9 * len(planes)))
    for r, (axis, off) in enumerate(planes):
        mp = W.maps(m, (axis, off), n=n, direction=a.direction)
        ua, va = mp.u_axis, mp.v_axis
        U, V = np.meshgrid(mp.u_mm, mp.v_mm)
        panels = (("psi_max", mp.psi_max, [hi_b], "magma_r"), ("psi_min", mp.psi_min, [lo_b], "viridis"),
                  ("kappa", mp.kappa, [hi_b / lo_b, hi_b], "magma_r"),
                  (f"|J^-1 u|, u = {_pt(mp.direction)}", mp.amplification, [1.0 / lo_b], "cividis"))
        for c, (name, val, bounds, cmap) in enumerate(panels):
            ax = fig.add_subplot(len(planes), 4, 4 * r + c + 1)
            clip = np.where(mp.stroke_reachable, val, np.nan)
            finite = clip[np.isfinite(clip)]
            vmax = np.percentile(finite, 99) if finite.size else 1
            im = ax.pcolormesh(U, V, clip, shading="auto", cmap=cmap, vmin=np.nanmin(clip) if finite.size else 0,
                               vmax=vmax)
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
            if finite.size:
                cs = ax.contour(U, V, np.where(np.isfinite(val), val, np.nan), levels=sorted(set(bounds)),
                                colors="k", linewidths=1.6)
                ax.clabel(cs, fmt="%.3g", fontsize=7)
                ax.contour(U, V, mp.reachable.astype(float), levels=[0.5], colors="w", linewidths=1.3,
                           linestyles="--")
            lo, hi = m.cube_min, m.cube_max
            if lo[axis] - 1e-9 <= off <= hi[axis] + 1e-9:
                ax.add_patch(_rect_patch(lo[ua], lo[va], hi[ua] - lo[ua], hi[va] - lo[va]))
            ax.plot([mp.isotropic_point_mm[ua]], [mp.isotropic_point_mm[va]], marker="*",
                    color="w" if mp.isotropic_on_plane else "grey", mec="k", ms=11)
            ax.set_aspect("equal")
            ax.set_title(f"{name}, {AXES[axis]} = {off:.1f} mm", fontsize=9)
            ax.set_xlabel(f"{AXES[ua]} mm", fontsize=8); ax.set_ylabel(f"{AXES[va]} mm", fontsize=8)
            ax.tick_params(labelsize=7)
    fig.suptitle(f"Velocity factor maps: black lines are the psi bounds [{lo_b:.4g}, {hi_b:.4g}] "
                 f"(kappa: {hi_b / lo_b:.3g} and {hi_b:.3g}; |J^-1 u| <= 1/psi_min: {1 / lo_b:.3g}), white dashes the usable region's edge, "
                 "red the cube, star the isotropic point (grey: projected)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


# ------------------------------------------------------------------------------------- page
def _img(fig, alt, dpi=90) -> str:
    return htmlpage.img_tag(htmlpage.figure_png(fig, dpi=dpi), alt)


def _side_by_side(parts) -> str:
    if len(parts) == 1:
        return parts[0]
    cells = "".join(f"<div style='flex:1 1 0;min-width:0'>{p}</div>" for p in parts)
    return f"<div style='display:flex;gap:1.5em'>{cells}</div>"


_NO_PSI = "<p>No psi bounds: this kinematics' velocity factors are constant (J = I, psi = 1).</p>"


def render_machine_report(analyses, obstacle_workspace=None) -> str:
    analyses = list(analyses)
    names = [a.machine.name for a in analyses]
    if len(analyses) == 1:
        table = htmlpage.table(derived_rows(analyses[0]), header=("figure", "value"))
    else:
        rows = [r for r in zip(*(derived_rows(a) for a in analyses))]
        table = htmlpage.table([(r[0][0], *(c[1] for c in r)) for r in rows], header=("figure", *names))
    heads = [f"<h3>{html.escape(n)}</h3>" for n in names] if len(analyses) > 1 else [""]
    sections = [
        ("Derived figures", table + "<p>Reachable: every leg reaches the point, each joint within "
         "its stroke, psi within the bounds, on the isotropic side of the parallel singularity. "
         "Volumes are octree brackets: inside cells are proved reachable from bounds over the whole "
         "cell, the +- is half the volume of the undecided boundary cells.</p>"),
        ("Octree convergence",
         _side_by_side([h + htmlpage.table(convergence_rows(a), header=CONVERGENCE_HEADER)
                        for h, a in zip(heads, analyses)])),
        ("Workspace in 3D (octree, paper figure 3)",
         _side_by_side([h + _img(fig_workspace_3d(a), f"3D views of the workspace of {a.machine.name}")
                        for h, a in zip(heads, analyses)])),
        ("Cross sections (paper figure 4)",
         _side_by_side([h + _img(fig_sections(a), f"workspace cross sections of {a.machine.name}")
                        for h, a in zip(heads, analyses)])),
        ("Velocity factors along the diagonal (paper 3.3)",
         _side_by_side([h + (_img(fig_diagonal(a), f"psi along the diagonal of {a.machine.name}")
                             if a.machine.kinematics.velocity_factor_range is not None else _NO_PSI)
                        for h, a in zip(heads, analyses)])),
    ]
    for h, a in zip(heads, analyses):
        sections.append((f"Velocity factor maps{': ' + a.machine.name if len(analyses) > 1 else ''}",
                         _img(fig_maps(a), f"psi, kappa and amplification maps of {a.machine.name}")
                         if a.machine.kinematics.velocity_factor_range is not None else _NO_PSI))
    for h, a in zip(heads, analyses):
        if a.table_machine is not None:
            sections.append((f"The rotary table (paper section 4){': ' + a.machine.name if len(analyses) > 1 else ''}",
                             htmlpage.table(table_rows(a.table_machine), header=("figure", "value"))
                             + "<p>Everything above is the machine under the table, which places the tool "
                             "point. Here: where a part on the table can be machined, in the part frame "
                             "(program zero at the origin), as the cube turned back through the table's "
                             "rotation.</p>"
                             + _img(fig_part_regions(a.table_machine),
                                    f"part-frame regions inside the cube of {a.machine.name}")))
    if obstacle_workspace is not None:
        a = analyses[0]
        sections.append(("Workspace with obstacles",
                         htmlpage.table(obstacle_rows(obstacle_workspace), header=("figure", "value"))
                         + "<p>The region the spindle's gauge line can reach with the legs, carriages, "
                         "platform and spindle housing clear of the stock, the fixture and the table "
                         "(octree with obstacles: a cell is clear when the body's clearance at its centre "
                         "exceeds how far any body point can move within it). The body's geometry is "
                         + ("the machine file's" if not a.machine.kinematics.body.assumed else
                            "ASSUMED (state it under [body] in the machine file)") + ".</p>"
                         + _img(fig_obstacles(a.machine, obstacle_workspace, a.planes),
                                f"workspace sections with obstacles of {a.machine.name}")))
    title = "Machine analysis: " + " vs ".join(names)
    return htmlpage.page(title, sections)


def write_machine_report(machine, path, *, compare_with=None,
                         resolution_mm: float = W.DEFAULT_RESOLUTION_MM, planes=None,
                         monte_carlo_points: int = 500_000, direction=(1.0, 0.0, 0.0),
                         obstacles=None, obstacle_workspace=None) -> Path:
    """Analyse the machine (and ``compare_with``, another Machine, side by side) and write the page
    through atomic_write. ``planes``: section planes like 'z=0' (default: through Q2, the cube
    centre, the isotropic point and Q1). ``obstacles`` (``checks.body.Obstacle``): also the
    workspace the body leaves free of them (or the ``obstacle_workspace`` computed already)."""
    machines = [machine] + ([compare_with] if compare_with is not None else [])
    analyses = [analyse(m, resolution_mm=resolution_mm, planes=planes,
                        monte_carlo_points=monte_carlo_points, direction=direction) for m in machines]
    if obstacles is not None and obstacle_workspace is None:
        from ..checks import body
        obstacle_workspace = body.obstacle_workspace(machine, obstacles, resolution_mm=resolution_mm)
    text = render_machine_report(analyses, obstacle_workspace)
    path = Path(path)
    with atomic_write(path) as f:
        f.write(text)
    return path


def write_design_report(path, cube_side_mm: float, psi_range, *, compare_with=None, **kw) -> Path:
    """The page for a new design (cube side, psi bounds; L and strokes derived), beside
    ``compare_with`` (e.g. the current machine) when given."""
    from ..machine import Machine
    design = Machine.from_design(float(cube_side_mm), tuple(float(b) for b in psi_range))
    return write_machine_report(design, path, compare_with=compare_with, **kw)
