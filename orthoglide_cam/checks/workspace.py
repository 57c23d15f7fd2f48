"""The Cartesian workspace of a machine: octree, volume, largest inscribed cube, t-connectedness, maps.

A tool point P (machine frame, mm) is *reachable* when the kinematics says so: for the Orthoglide,
every leg reaches it, every joint lies within its stroke, the velocity factors lie within the psi
bounds and P is on the isotropic point's side of the parallel singularity; without psi bounds
(``psi=False``) the region bounded by the strokes alone, which is larger than the cube. For the
Cartesian machine it is the box of its strokes.

The octree classifies each cell inside / outside / boundary from *bounds of the constraints over
the whole cell*, never from samples, and refines only boundary cells, one numpy pass per level.
The bounds come from the kinematics (``Kinematics.workspace_cells``: for the Orthoglide exact
monotone joint-range bounds and an interval + Weyl bound on the singular values of J^-1, see
``kinematics.orthoglide.OrthoglideCells``); this module knows no formula of any mechanism.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

OUTSIDE, BOUNDARY, INSIDE = 0, 1, 2
DEFAULT_RESOLUTION_MM = 4.0          # finest octree cell at most this (prototype: 3.86 mm, 7 levels)
GRID_MAX_DEPTH = 8                   # voxel grids (largest cube, connectivity, drawing) stop here
_CHUNK_CELLS = 500_000              # classify at most this many cells at once (bounds the memory)

_CHILD_OFFSETS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)


# ------------------------------------------------------------------------------- constraints
def limits_of(machine, psi: bool = True):
    """The kinematics' per-cell bounds (``Kinematics.workspace_cells``): ``classify_boxes``,
    ``reachable``, ``root_box``, ``relaxed``, ``psi_bounded``."""
    return machine.kinematics.workspace_cells(psi)


def classify_boxes(limits, box_min, box_max) -> np.ndarray:
    """INSIDE / OUTSIDE / BOUNDARY per axis-aligned box (N, 3) from sound bounds over each box."""
    return limits.classify_boxes(box_min, box_max)


def reachable(machine, P, psi: bool = True) -> np.ndarray:
    """Pointwise version of the octree's test, (N,) bool: the reference for Monte Carlo and maps."""
    return limits_of(machine, psi).reachable(P)


# ------------------------------------------------------------------------------------ octree
@dataclass(frozen=True)
class Level:
    """State after classifying one octree depth: inside volume so far and what is still undecided."""
    depth: int
    cell_mm: float
    cells_classified: int
    inside_cells: int          # inside cells found at this depth
    boundary_cells: int
    inside_mm3: float          # all inside cells up to this depth
    boundary_mm3: float

    @property
    def volume_mm3(self) -> float:
        return self.inside_mm3 + 0.5 * self.boundary_mm3

    @property
    def volume_error_mm3(self) -> float:
        """Half the boundary volume: the true volume lies in volume_mm3 -+ this."""
        return 0.5 * self.boundary_mm3


@dataclass(frozen=True)
class Workspace:
    """Octree of a machine's workspace. Cells are stored by lower corner and depth; ``depth`` is the
    finest level, whose cell edge is ``cell_mm``."""
    machine_name: str
    psi_bounded: bool
    root_min_mm: np.ndarray
    root_side_mm: float
    depth: int
    inside_corner_mm: np.ndarray        # (N, 3) lower corners of inside cells, all depths
    inside_depth: np.ndarray            # (N,)
    boundary_corner_mm: np.ndarray      # (M, 3) boundary cells at the finest depth
    levels: tuple[Level, ...]
    limits: object = field(repr=False)   # the kinematics' workspace_cells
    elapsed_s: float = 0.0

    @property
    def cell_mm(self) -> float:
        return self.root_side_mm / 2 ** self.depth

    @property
    def inside_mm3(self) -> float:
        return self.levels[-1].inside_mm3

    @property
    def boundary_mm3(self) -> float:
        return self.levels[-1].boundary_mm3

    @property
    def volume_mm3(self) -> float:
        return self.levels[-1].volume_mm3

    @property
    def volume_error_mm3(self) -> float:
        return self.levels[-1].volume_error_mm3

    @property
    def grid_depth(self) -> int:
        """Depth of the voxel grids below (capped: 2^8 cells per axis is 16.8 M voxels)."""
        return min(self.depth, GRID_MAX_DEPTH)

    @property
    def grid_cell_mm(self) -> float:
        return self.root_side_mm / 2 ** self.grid_depth

    def grid(self, include_boundary: bool = False) -> np.ndarray:
        """Boolean voxel grid (n, n, n), n = 2^grid_depth, index = floor((P - root_min) /
        grid_cell_mm). Without ``include_boundary``: True where the voxel is wholly made of inside
        cells (proved reachable). With it: True where any inside or boundary cell lies in the voxel
        (the cover, which holds the whole workspace)."""
        gd = self.grid_depth
        n = 2 ** gd
        g = np.zeros((n, n, n), dtype=bool)
        c = self.grid_cell_mm
        fine_units = np.zeros(n ** 3, dtype=np.int64) if self.depth > gd else None
        for d in np.unique(self.inside_depth):
            d = int(d)
            base = np.floor((self.inside_corner_mm[self.inside_depth == d] - self.root_min_mm) / c + 1e-6).astype(np.int64)
            if d <= gd:
                s = 2 ** (gd - d)                 # a cell of depth d spans s grid voxels per axis
                fine = (base[:, None, :] + np.indices((s, s, s)).reshape(3, -1).T[None]).reshape(-1, 3)
                g[fine[:, 0], fine[:, 1], fine[:, 2]] = True
            else:                                 # finer than the grid: count the volume it fills
                flat = np.ravel_multi_index(base.T, (n, n, n))
                np.add.at(fine_units, flat, 8 ** (self.depth - d))
                if include_boundary:
                    g.ravel()[flat] = True
        if fine_units is not None:
            g.ravel()[fine_units == 8 ** (self.depth - gd)] = True
        if include_boundary and len(self.boundary_corner_mm):
            b = np.floor((self.boundary_corner_mm - self.root_min_mm) / c + 1e-6).astype(np.int64)
            g[b[:, 0], b[:, 1], b[:, 2]] = True
        return g

    def cell_centres(self, grid_index: np.ndarray) -> np.ndarray:
        """Centres (mm) of grid voxels given their (k, 3) indices."""
        return self.root_min_mm + (np.asarray(grid_index, float) + 0.5) * self.grid_cell_mm


def depth_for(limits, resolution_mm: float) -> int:
    _, side = limits.root_box()
    return max(0, math.ceil(math.log2(side / resolution_mm)))


def compute(machine, *, resolution_mm: float = DEFAULT_RESOLUTION_MM, psi: bool = True,
            depth: int | None = None, limits=None) -> Workspace:
    """Octree of the workspace down to cells of at most ``resolution_mm`` (or exactly ``depth``
    levels below the root cube). Only boundary cells are split; each level is one numpy pass."""
    import time
    t0 = time.perf_counter()
    limits = limits or limits_of(machine, psi)
    root_min, side = limits.root_box()
    if depth is None:
        if not (resolution_mm > 0 and math.isfinite(resolution_mm)):
            raise ValueError(f"resolution_mm must be > 0, got {resolution_mm}")
        depth = depth_for(limits, resolution_mm)
    corners = root_min[None, :].copy()
    inside_parts, inside_depths, levels = [], [], []
    inside_mm3 = 0.0
    boundary = corners[:0]
    for d in range(depth + 1):
        cell = side / 2 ** d
        status = np.concatenate([limits.classify_boxes(c, c + cell)
                                 for c in np.array_split(corners, max(1, len(corners) // _CHUNK_CELLS))])
        ins = corners[status == INSIDE]
        boundary = corners[status == BOUNDARY]
        inside_parts.append(ins)
        inside_depths.append(np.full(len(ins), d, dtype=np.int16))
        inside_mm3 += len(ins) * cell ** 3
        levels.append(Level(d, cell, len(corners), len(ins), len(boundary), inside_mm3,
                            len(boundary) * cell ** 3))
        if d < depth:
            corners = (boundary[:, None, :] + 0.5 * cell * _CHILD_OFFSETS[None]).reshape(-1, 3)
    return Workspace(machine.name, limits.psi_bounded, root_min, side, depth,
                     np.concatenate(inside_parts), np.concatenate(inside_depths), boundary,
                     tuple(levels), limits, time.perf_counter() - t0)


def monte_carlo_volume(machine, n: int = 2_000_000, *, psi: bool = True, seed: int = 0,
                       box=None, chunk: int = 500_000, limits=None) -> tuple[float, float]:
    """Workspace volume (mm^3) and its standard error from n uniform points in the root cube
    (``limits``: other cell bounds, e.g. ``checks.body.obstacle_cells``)."""
    limits = limits or limits_of(machine, psi)
    if box is None:
        lo, side = limits.root_box()
        hi = lo + side
    else:
        lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    rng = np.random.default_rng(seed)
    hits = 0
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        hits += int(limits.reachable(lo + rng.random((m, 3)) * (hi - lo)).sum())
    box_mm3 = float(np.prod(hi - lo))
    p = hits / n
    return p * box_mm3, math.sqrt(p * (1 - p) / n) * box_mm3


# --------------------------------------------------------------------- cube, connectedness
@dataclass(frozen=True)
class CubeFit:
    """Largest axis-aligned cube inside the workspace, bracketed by the octree."""
    side_mm: float               # certified: a cube of this side made of inside cells
    cube_min_mm: np.ndarray
    cube_max_mm: np.ndarray
    side_upper_mm: float         # no cube inside the workspace is larger than this

    @property
    def centre_mm(self) -> np.ndarray:
        return 0.5 * (self.cube_min_mm + self.cube_max_mm)


def _largest_cube_cells(g: np.ndarray) -> tuple[int, tuple[int, int, int]]:
    """Largest k with a k^3 block of True in g, and its lowest corner: binary search on k with
    window sums from a summed-volume table (numpy, no loop over cells)."""
    S = np.zeros(tuple(s + 1 for s in g.shape), dtype=np.int32)
    S[1:, 1:, 1:] = g.astype(np.int32).cumsum(0).cumsum(1).cumsum(2)

    def blocks(k):
        a, b = slice(None, -k), slice(k, None)
        w = (S[b, b, b] - S[a, b, b] - S[b, a, b] - S[b, b, a]
             + S[a, a, b] + S[a, b, a] + S[b, a, a] - S[a, a, a])
        return w == k ** 3

    lo_k, hi_k, best = 0, min(g.shape), None
    while lo_k < hi_k:                       # invariant: a lo_k block exists, no block above hi_k
        k = (lo_k + hi_k + 1) // 2
        hit = np.argwhere(blocks(k))
        if len(hit):
            lo_k, best = k, hit
        else:
            hi_k = k - 1
    if best is None:
        return 0, (0, 0, 0)
    # Among equal blocks take the one nearest the grid's centre of mass of True cells (stable choice).
    centre = np.argwhere(g).mean(axis=0) - (lo_k - 1) / 2
    i = int(np.argmin(np.sum((best - centre) ** 2, axis=1)))
    return lo_k, tuple(int(v) for v in best[i])


def largest_cube(ws: Workspace, machine=None, *, refine: bool = True, tolerance_mm: float = 0.05) -> CubeFit:
    """Largest axis-aligned cube in the workspace.

    The octree brackets it: the certified side comes from a block of inside cells, the upper bound
    from inside + boundary cells (a cube of side s holds at least floor(s/c) - 1 whole cells per
    axis, so s <= (k_upper + 2) c). With ``refine`` the best certified cube (the grid block, or
    the machine's prescribed cube when ``contains_box`` proves it inside) is then grown about its
    centre by bisection, every step proved by ``contains_box``; the placement is not optimised
    beyond that, so the true optimum lies between ``side_mm`` and ``side_upper_mm``."""
    k, corner = _largest_cube_cells(ws.grid(False))
    k_up, _ = _largest_cube_cells(ws.grid(True))
    c = ws.grid_cell_mm
    upper = (k_up + 2) * c
    cmin = ws.root_min_mm + np.asarray(corner, float) * c
    best = (k * c, cmin)
    if not refine:
        return CubeFit(best[0], best[1], best[1] + best[0], upper)
    limits = ws.limits.relaxed(1e-6, 1e-7)
    candidates = [best]
    if machine is not None:
        side = float(np.min(machine.cube_max - machine.cube_min))
        candidates.append((side, np.asarray(machine.cube_min, float)))
    for side, lo in candidates:
        if side <= 0 or _contains(limits, lo, lo + side, max_cells=50_000).contained is not True:
            continue
        centre = lo + 0.5 * side
        a, b = side, upper
        while b - a > tolerance_mm:
            mid = 0.5 * (a + b)
            if _contains(limits, centre - 0.5 * mid, centre + 0.5 * mid, max_cells=50_000).contained:
                a = mid
            else:
                b = mid
        if a > best[0]:
            best = (a, centre - 0.5 * a)
    return CubeFit(best[0], best[1], best[1] + best[0], upper)


@dataclass(frozen=True)
class Connectivity:
    """How the workspace splits into singularity-free regions, at the octree's resolution.

    Inside cells are proved reachable and away from both singularities. The workspace lies in the
    union of inside and boundary cells (the cover); pieces of the cover that do not touch, even at
    a corner, hold disjoint parts of the workspace. A region is a cover piece holding an inside
    cell or a reachable sample point; cover pieces with neither stay undecided."""
    regions: int                         # cover pieces with proved or sampled reachable points
    region_mm3: tuple[float, ...]        # inside volume of each region, largest first
    inside_components: int               # face-connected pieces of the inside cells alone
    undecided_mm3: float                 # cover pieces with no inside cell and no reachable sample

    @property
    def t_connected(self) -> bool:
        return self.regions == 1


def connectivity(ws: Workspace, samples_per_cell: int = 8, seed: int = 0) -> Connectivity:
    inside = ws.grid(False)
    cover = inside | ws.grid(True)
    lab, n = ndimage.label(cover, structure=np.ones((3, 3, 3), bool))
    cell3 = ws.grid_cell_mm ** 3
    inside_vol = np.bincount(lab[inside], minlength=n + 1) * cell3
    holds = inside_vol > 0
    # Boundary-only pieces: look for reachable points inside them before calling them empty.
    pieces = np.flatnonzero(~holds[1:]) + 1
    undecided = 0.0
    if len(pieces):
        idx = np.argwhere(np.isin(lab, pieces) & ~inside)
        rng = np.random.default_rng(seed)
        jitter = rng.random((len(idx), samples_per_cell, 3))
        P = ws.root_min_mm + (idx[:, None, :] + jitter) * ws.grid_cell_mm
        hit = ws.limits.reachable(P.reshape(-1, 3)).reshape(len(idx), samples_per_cell).any(axis=1)
        found = np.unique(lab[tuple(idx[hit].T)])
        holds[found] = True
        undecided = float(np.isin(lab[tuple(idx.T)], pieces[~np.isin(pieces, found)]).sum()) * cell3
    holds[0] = False
    vols = tuple(sorted((float(v) for v in inside_vol[holds]), reverse=True))
    _, n_inside = ndimage.label(inside)
    return Connectivity(int(holds.sum()), vols, int(n_inside), undecided)


def is_t_connected(ws: Workspace) -> bool:
    """True when the workspace is one singularity-free region at the octree's resolution."""
    return connectivity(ws).t_connected


@dataclass(frozen=True)
class Containment:
    contained: bool | None      # True proved, False disproved, None undecided at max_depth
    depth: int
    cells_classified: int
    outside_example_mm: np.ndarray | None = None


def contains_box(machine, box_min, box_max, *, psi: bool = True, stroke_tolerance_mm: float = 1e-6,
                 psi_tolerance: float = 1e-7, max_depth: int = 40, max_cells: int = 400_000) -> Containment:
    """Prove (or refute) that a box lies in the workspace: subdivide the box itself with the sound
    classifier until every piece is inside. A prescribed cube touches its bounds exactly (psi at
    Q1/Q2, the strokes at (t1,0,0) and Q2), so the limits are widened by a tolerance, else the
    pieces at the touching points never resolve."""
    limits = limits_of(machine, psi).relaxed(stroke_tolerance_mm, psi_tolerance)
    return _contains(limits, box_min, box_max, max_depth=max_depth, max_cells=max_cells)


def _contains(limits, box_min, box_max, *, max_depth: int = 40, max_cells: int = 400_000) -> Containment:
    lo0, hi0 = np.asarray(box_min, float), np.asarray(box_max, float)
    size = hi0 - lo0
    corners = lo0[None, :].copy()
    total = 0
    for d in range(max_depth + 1):
        cell = size / 2 ** d
        status = limits.classify_boxes(corners, corners + cell)
        total += len(corners)
        if np.any(status == OUTSIDE):
            bad = corners[status == OUTSIDE][0] + 0.5 * cell
            return Containment(False, d, total, bad)
        boundary = corners[status == BOUNDARY]
        if len(boundary) == 0:
            return Containment(True, d, total)
        if len(boundary) * 8 > max_cells:
            break
        corners = (boundary[:, None, :] + 0.5 * cell * _CHILD_OFFSETS[None]).reshape(-1, 3)
    return Containment(None, d, total)


# ------------------------------------------------------------------------------------- maps
_AXES = "xyz"


def parse_plane(plane) -> tuple[int, float]:
    """'z=0', 'x = -26.8', ('y', 10.0) or (2, 0.0) -> (axis index, offset mm)."""
    if isinstance(plane, str):
        mt = re.fullmatch(r"\s*([xyzXYZ])\s*=\s*([-+0-9.eE]+)\s*(mm)?\s*", plane)
        if not mt:
            raise ValueError(f"plane must look like 'z=0' (mm, machine frame), got {plane!r}")
        return _AXES.index(mt.group(1).lower()), float(mt.group(2))
    a, v = plane
    axis = _AXES.index(a.lower()) if isinstance(a, str) else int(a)
    return axis, float(v)


@dataclass(frozen=True)
class PlaneMap:
    """Velocity factors and their kin over a plane section (machine frame, mm). Arrays are
    (len(v), len(u)) as imshow/contour want them; NaN outside the IK domain."""
    axis: int
    offset_mm: float
    u_axis: int
    v_axis: int
    u_mm: np.ndarray
    v_mm: np.ndarray
    psi_max: np.ndarray
    psi_min: np.ndarray
    kappa: np.ndarray
    amplification: np.ndarray          # |J^-1 d|: joint speed per unit tool speed along direction
    direction: np.ndarray
    reachable: np.ndarray              # all constraints (strokes, psi, singularity side)
    stroke_reachable: np.ndarray       # strokes and singularity side only
    isotropic_point_mm: np.ndarray     # (0,0,0) projected into the plane
    isotropic_on_plane: bool

    @property
    def label(self) -> str:
        return f"{_AXES[self.axis]} = {self.offset_mm:.1f} mm"


def maps(machine, plane="z=0", *, extent_mm=None, n: int = 161, direction=(1.0, 0.0, 0.0)) -> PlaneMap:
    """psi_max, psi_min, kappa and the joint-rate amplification along ``direction`` over a plane.
    ``extent_mm`` = ((u_lo, u_hi), (v_lo, v_hi)); default: the cube's extent plus 25 % each side."""
    axis, off = parse_plane(plane)
    ua, va = [a for a in range(3) if a != axis]
    if extent_mm is None:
        lo, hi = machine.cube_min, machine.cube_max
        pad = 0.25 * (hi - lo)
        extent_mm = ((lo[ua] - pad[ua], hi[ua] + pad[ua]), (lo[va] - pad[va], hi[va] + pad[va]))
    u = np.linspace(*extent_mm[0], n)
    v = np.linspace(*extent_mm[1], n)
    U, V = np.meshgrid(u, v)
    P = np.empty((U.size, 3))
    P[:, axis], P[:, ua], P[:, va] = off, U.ravel(), V.ravel()
    return _map_points(machine, P, U.shape, axis, off, ua, va, u, v, direction)


def _map_points(machine, P, shape, axis, off, ua, va, u, v, direction):
    k = machine.kinematics
    dom = k.in_domain(P)
    psi = np.full((len(P), 3), np.nan)
    amp = np.full(len(P), np.nan)
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    psi[dom] = k.velocity_factors(P[dom])
    amp[dom] = k.joint_rate_amplification(P[dom], d)
    reach = reachable(machine, P, psi=True)
    sreach = reachable(machine, P, psi=False)
    iso = np.zeros(3)
    return PlaneMap(axis, off, ua, va, u, v, psi[:, 0].reshape(shape), psi[:, 2].reshape(shape),
                    (psi[:, 0] / psi[:, 2]).reshape(shape), amp.reshape(shape), d,
                    reach.reshape(shape), sreach.reshape(shape), iso, abs(off) < 1e-9)


@dataclass(frozen=True)
class CubeExtremes:
    """Extremes of the velocity factors over the prescribed cube (grid sample, vertices included)."""
    psi_max: float
    psi_max_at_mm: np.ndarray          # (k, 3) every grid point within tolerance of the extreme
    psi_min: float
    psi_min_at_mm: np.ndarray
    kappa_max: float
    kappa_max_at_mm: np.ndarray
    amplification_max: float
    direction: np.ndarray


def cube_extremes(machine, *, n: int = 41, direction=(1.0, 0.0, 0.0), tie_tolerance: float = 1e-9) -> CubeExtremes:
    g = np.linspace(0.0, 1.0, n)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    P = machine.cube_min + np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1) * (machine.cube_max - machine.cube_min)
    psi = machine.kinematics.velocity_factors(P)
    kappa = psi[:, 0] / psi[:, 2]
    amp = machine.kinematics.joint_rate_amplification(P, direction)

    def where(vals, best):
        return P[np.abs(vals - best) <= tie_tolerance * abs(best)]

    hi, lo, kh = psi[:, 0].max(), psi[:, 2].min(), kappa.max()
    d = np.asarray(direction, float)
    return CubeExtremes(float(hi), where(psi[:, 0], hi), float(lo), where(psi[:, 2], lo),
                        float(kh), where(kappa, kh), float(amp.max()), d / np.linalg.norm(d))
