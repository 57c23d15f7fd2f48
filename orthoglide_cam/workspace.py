"""The Cartesian workspace of a machine: octree, volume, largest inscribed cube, t-connectedness, maps.

A tool point P (machine frame, mm) is *reachable* when every leg reaches it (inside the IK domain,
i.e. short of the serial singularity), every joint coordinate rho_i = p_i + sqrt(L^2 - p_j^2 - p_k^2)
(+ offset) lies within its stroke, the velocity factors psi lie within the machine's psi bounds, and
P is on the isotropic point's side of the parallel singularity (det J^-1 > 0, J^-1 = I at P = 0).
With psi bounds the set stays away from both singularities (psi -> inf or 0 there); without them
(``psi=False``) it is the region bounded by the strokes alone, which is larger than the cube.

The octree classifies each cell inside / outside / boundary from *bounds of the constraints over
the whole cell*, never from samples, and refines only boundary cells, one numpy pass per level:

* IK domain and strokes: exact per box by monotonicity. rho_i grows with p_i and falls with
  p_j^2 + p_k^2, so its range over a box is [lo_i + sqrt(L^2 - far_j^2 - far_k^2),
  hi_i + sqrt(L^2 - near_j^2 - near_k^2)] (far/near = largest/smallest |p| over the box).
* psi: a rigorous interval bound, not a Lipschitz guess. Each off-diagonal entry of J^-1,
  -p_j / sqrt(L^2 - p_j^2 - p_k^2), is monotone in p_j and in p_k^2, so its exact range over the box
  is read off the corners of the box. Every J^-1(P) for P in the box is then C + E with C the
  midpoint matrix and |E_ij| <= R_ij (the entry radii), hence ||E||_2 <= e = min(||R||_F,
  sqrt(||R||_1 ||R||_inf)). Weyl's inequality for singular values gives |xi_k(P) - xi_k(C)| <= e
  for the singular values xi_k = 1/psi_k of J^-1. So xi_min(C) - e >= 1/psi_hi and
  xi_max(C) + e <= 1/psi_lo proves psi inside its bounds on the whole box, and the opposite strict
  inequalities prove it outside on the whole box. The overestimate shrinks linearly with the cell.
* Parallel singularity side: if xi_min(C) - e > 0 no matrix of the family is singular, so det J^-1
  keeps one sign over the box: that of det C.
* Serial singularity (psi bounded only): row i of J^-1 has norm L / r_i, so psi_min <= r_i / L and
  a box whose largest r_i is below psi_lo L is outside; this also settles boxes that straddle the
  IK domain's edge, where J^-1 has no interval bound. Without psi bounds such boxes stay boundary.

Soundness is up to floating point rounding of the bound formulas (~1e-13 relative), far below any
tolerance a machinist cares about; the SVD of C gets an explicit relative slack of 1e-12.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from . import kinematics as kin

OUTSIDE, BOUNDARY, INSIDE = 0, 1, 2
DEFAULT_RESOLUTION_MM = 4.0          # finest octree cell at most this (prototype: 3.86 mm, 7 levels)
GRID_MAX_DEPTH = 8                   # voxel grids (largest cube, connectivity, drawing) stop here
_CHUNK_CELLS = 500_000              # classify at most this many cells at once (bounds the memory)
_SVD_MARGIN = 1e-12                  # relative slack for the floating point SVD of the midpoint matrix

_CHILD_OFFSETS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)


# ------------------------------------------------------------------------------- constraints
@dataclass(frozen=True)
class Limits:
    """The constraints a point must meet; ``relaxed`` widens them for containment proofs."""
    leg_length_mm: float
    joint_min_mm: np.ndarray
    joint_max_mm: np.ndarray
    joint_offset_mm: np.ndarray
    psi_bounds: tuple[float, float] | None       # None: strokes and singularities only

    @classmethod
    def of(cls, machine, psi: bool = True) -> "Limits":
        return cls(float(machine.leg_length_mm), np.asarray(machine.joint_min_mm, float),
                   np.asarray(machine.joint_max_mm, float), np.asarray(machine.joint_offset_mm, float),
                   tuple(machine.design.psi_bounds) if psi else None)

    def relaxed(self, stroke_mm: float, psi_relative: float) -> "Limits":
        b = self.psi_bounds
        return Limits(self.leg_length_mm, self.joint_min_mm - stroke_mm, self.joint_max_mm + stroke_mm,
                      self.joint_offset_mm,
                      None if b is None else (b[0] * (1 - psi_relative), b[1] * (1 + psi_relative)))

    def root_box(self) -> tuple[np.ndarray, float]:
        """A cube holding every reachable point: r_i in (0, L] gives p_i in
        [rho_min - offset - L, rho_max - offset], and the IK domain gives |p_i| < L."""
        L = self.leg_length_mm
        lo = np.maximum(-L, self.joint_min_mm - self.joint_offset_mm - L)
        hi = np.minimum(L, self.joint_max_mm - self.joint_offset_mm)
        side = float(np.max(hi - lo))
        return lo - 1e-9 * side, side * (1 + 2e-9)


def _others(a: np.ndarray) -> np.ndarray:
    """sum over j != i of a_j, per column i."""
    return a.sum(axis=1, keepdims=True) - a


def classify_boxes(limits: Limits, box_min, box_max) -> np.ndarray:
    """INSIDE / OUTSIDE / BOUNDARY per axis-aligned box (N, 3) from sound bounds over each box."""
    lo, hi = np.atleast_2d(np.asarray(box_min, float)), np.atleast_2d(np.asarray(box_max, float))
    n = len(lo)
    L2 = limits.leg_length_mm ** 2
    lo2, hi2 = lo * lo, hi * hi
    far2 = np.maximum(lo2, hi2)
    near2 = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(lo2, hi2))
    rad_min = L2 - _others(far2)               # smallest L^2 - p_j^2 - p_k^2 over the box, per leg
    rad_max = L2 - _others(near2)
    dom_in = np.all(rad_min > 0, axis=1)
    dom_out = np.any(rad_max <= 0, axis=1)

    # Joint range over the in-domain part of the box (a valid bound even for straddling boxes).
    rho_lo = lo + np.sqrt(np.maximum(rad_min, 0.0)) + limits.joint_offset_mm
    rho_hi = hi + np.sqrt(np.maximum(rad_max, 0.0)) + limits.joint_offset_mm
    stroke_in = np.all((rho_lo >= limits.joint_min_mm) & (rho_hi <= limits.joint_max_mm), axis=1)
    stroke_out = np.any((rho_hi < limits.joint_min_mm) | (rho_lo > limits.joint_max_mm), axis=1)

    inside = dom_in & stroke_in
    outside = dom_out | stroke_out
    if limits.psi_bounds is not None:
        # Row i of J^-1 is the leg vector over -r_i, of norm L / r_i, so xi_max >= L / r_i and
        # psi_min <= r_i / L: near the serial singularity psi_min falls below its bound. This also
        # settles boxes that straddle the IK domain, where J^-1 has no interval bound.
        outside |= np.any(np.sqrt(np.maximum(rad_max, 0.0)) < limits.psi_bounds[0] * limits.leg_length_mm, axis=1)
    todo = np.flatnonzero(dom_in & ~outside)    # J^-1 only exists on boxes wholly in the domain
    if len(todo):
        sing_in, sing_out = _jinv_bounds(limits, lo[todo], hi[todo], lo2[todo], far2[todo], near2[todo])
        inside[todo] &= sing_in
        outside[todo] |= sing_out
    status = np.full(n, BOUNDARY, dtype=np.int8)
    status[inside & ~outside] = INSIDE
    status[outside] = OUTSIDE
    return status


def _jinv_bounds(limits: Limits, lo, hi, lo2, far2, near2):
    """(proved fine, proved bad) per box from the interval bound on J^-1 (module docstring)."""
    L2 = limits.leg_length_mm ** 2
    n = len(lo)
    C = np.zeros((n, 3, 3))
    R = np.zeros((n, 3, 3))
    for i in range(3):
        C[:, i, i] = 1.0
        for j in range(3):
            if j == i:
                continue
            k = 3 - i - j
            # f = p_j / sqrt(L^2 - p_j^2 - p_k^2): increasing in p_j, |f| increasing in p_k^2.
            pk2_at_hi = np.where(hi[:, j] >= 0, far2[:, k], near2[:, k])
            pk2_at_lo = np.where(lo[:, j] >= 0, near2[:, k], far2[:, k])
            f_max = hi[:, j] / np.sqrt(L2 - hi[:, j] ** 2 - pk2_at_hi)
            f_min = lo[:, j] / np.sqrt(L2 - lo2[:, j] - pk2_at_lo)
            C[:, i, j] = -0.5 * (f_max + f_min)          # entry (J^-1)_ij = -f
            R[:, i, j] = 0.5 * (f_max - f_min)
    frob = np.sqrt(np.sum(R * R, axis=(1, 2)))
    holder = np.sqrt(R.sum(axis=1).max(axis=1) * R.sum(axis=2).max(axis=1))
    sv = np.linalg.svd(C, compute_uv=False)               # descending xi
    e = np.minimum(frob, holder) + _SVD_MARGIN * sv[:, 0]
    xi_max, xi_min = sv[:, 0], sv[:, 2]
    nonsingular = xi_min - e > 0
    wrong_side = nonsingular & (np.linalg.det(C) < 0)
    fine = nonsingular & ~wrong_side
    bad = wrong_side.copy()
    if limits.psi_bounds is not None:
        psi_lo, psi_hi = limits.psi_bounds
        fine &= (xi_min - e >= 1.0 / psi_hi) & (xi_max + e <= 1.0 / psi_lo)
        bad |= (xi_min + e < 1.0 / psi_hi) | (xi_max - e > 1.0 / psi_lo)
    return fine, bad


def reachable(machine, P, psi: bool = True) -> np.ndarray:
    """Pointwise version of the octree's test, (N,) bool: the reference for Monte Carlo and maps."""
    return _reachable_points(Limits.of(machine, psi), P)


def _reachable_points(limits: Limits, P) -> np.ndarray:
    P = kin._points(P)
    L = limits.leg_length_mm
    ok = kin.in_ik_domain(P, L)
    Pd = P[ok]
    rho = kin.ik(Pd, L) + limits.joint_offset_mm
    sub = np.all((rho >= limits.joint_min_mm) & (rho <= limits.joint_max_mm), axis=1)
    sub &= np.linalg.det(kin.inverse_jacobian(Pd, L)) > 0
    if limits.psi_bounds is not None:
        psi = kin.velocity_factors(Pd, L)
        sub &= (psi[:, 0] <= limits.psi_bounds[1]) & (psi[:, 2] >= limits.psi_bounds[0])
    ok[ok] = sub
    return ok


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
    limits: Limits = field(repr=False)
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


def depth_for(limits: Limits, resolution_mm: float) -> int:
    _, side = limits.root_box()
    return max(0, math.ceil(math.log2(side / resolution_mm)))


def compute(machine, *, resolution_mm: float = DEFAULT_RESOLUTION_MM, psi: bool = True,
            depth: int | None = None, limits: Limits | None = None) -> Workspace:
    """Octree of the workspace down to cells of at most ``resolution_mm`` (or exactly ``depth``
    levels below the root cube). Only boundary cells are split; each level is one numpy pass."""
    import time
    t0 = time.perf_counter()
    limits = limits or Limits.of(machine, psi)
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
        status = np.concatenate([classify_boxes(limits, c, c + cell)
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
    return Workspace(machine.name, limits.psi_bounds is not None, root_min, side, depth,
                     np.concatenate(inside_parts), np.concatenate(inside_depths), boundary,
                     tuple(levels), limits, time.perf_counter() - t0)


def monte_carlo_volume(machine, n: int = 2_000_000, *, psi: bool = True, seed: int = 0,
                       box=None, chunk: int = 500_000) -> tuple[float, float]:
    """Workspace volume (mm^3) and its standard error from n uniform points in the root cube."""
    limits = Limits.of(machine, psi)
    if box is None:
        lo, side = limits.root_box()
        hi = lo + side
    else:
        lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    rng = np.random.default_rng(seed)
    hits = 0
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        hits += int(_reachable_points(limits, lo + rng.random((m, 3)) * (hi - lo)).sum())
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
        hit = _reachable_points(ws.limits, P.reshape(-1, 3)).reshape(len(idx), samples_per_cell).any(axis=1)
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
    limits = Limits.of(machine, psi).relaxed(stroke_tolerance_mm, psi_tolerance)
    return _contains(limits, box_min, box_max, max_depth=max_depth, max_cells=max_cells)


def _contains(limits: Limits, box_min, box_max, *, max_depth: int = 40, max_cells: int = 400_000) -> Containment:
    lo0, hi0 = np.asarray(box_min, float), np.asarray(box_max, float)
    size = hi0 - lo0
    corners = lo0[None, :].copy()
    total = 0
    for d in range(max_depth + 1):
        cell = size / 2 ** d
        status = classify_boxes(limits, corners, corners + cell)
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
    L = machine.leg_length_mm
    dom = kin.in_ik_domain(P, L)
    psi = np.full((len(P), 3), np.nan)
    amp = np.full(len(P), np.nan)
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    psi[dom] = kin.velocity_factors(P[dom], L)
    amp[dom] = kin.joint_rate_amplification(P[dom], d, L)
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
    L = machine.leg_length_mm
    psi = kin.velocity_factors(P, L)
    kappa = psi[:, 0] / psi[:, 2]
    amp = kin.joint_rate_amplification(P, direction, L)

    def where(vals, best):
        return P[np.abs(vals - best) <= tie_tolerance * abs(best)]

    hi, lo, kh = psi[:, 0].max(), psi[:, 2].min(), kappa.max()
    d = np.asarray(direction, float)
    return CubeExtremes(float(hi), where(psi[:, 0], hi), float(lo), where(psi[:, 2], lo),
                        float(kh), where(kappa, kh), float(amp.max()), d / np.linalg.norm(d))
