"""The Orthoglide: every formula of its kinematics and its design, vectorised over (N, 3) arrays.

Conventions (see ``../shared/reference/orthoglide-kinematics.md``): machine frame at the isotropic
point, actuator i slides along e_i, carriage B_i = rho_i e_i, every leg has length L and ends at the
tool centre point P (platform offsets folded into rho). The working assembly has B_i beyond P along
+e_i:

    rho_i = p_i + r_i,   r_i = sqrt(L^2 - sum_{j != i} p_j^2)

The module functions are pure functions of arrays and L. ``derive_design`` places the cube and
fixes L from a cube side and psi bounds; ``OrthoglideCells`` gives the workspace octree its sound
per-cell bounds; ``Orthoglide`` is the kinematics plug-in (strokes, offsets, design) built on them.
No per-point Python loop and no batched SVD: the 3x3 symmetric eigenproblem has a closed form.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import MachineFileError
from ..schema import Key
from . import body as bodymod
from .base import (OK, OUTSIDE_CUBE, OUTSIDE_IK_DOMAIN, OUTSIDE_STROKE, PSI_OUT_OF_BOUNDS,  # noqa: F401
                   REASON_TEXT, Kinematics, points)

_points = points
MAX_SIZE_MM = 1e5   # cube sides and leg lengths beyond 100 m are typing errors (and overflow squares)
PSI_LIMITS = (0.01, 100.0)   # velocity-factor bounds outside these are no design (and overflow)


def leg_radicand(P, L: float) -> np.ndarray:
    """L^2 - sum_{j != i} p_j^2 per leg, (N, 3): positive inside the IK domain."""
    P = _points(P)
    sq = P * P
    return L * L - (sq.sum(axis=1, keepdims=True) - sq)


def in_ik_domain(P, L: float) -> np.ndarray:
    """True where every leg reaches P with its carriage strictly beyond P (no serial singularity)."""
    return np.all(leg_radicand(P, L) > 0.0, axis=1)


def ik(P, L: float) -> np.ndarray:
    """Joint coordinates rho (N, 3) of the working assembly. Points outside the domain give NaN:
    callers that must not see NaN check ``in_ik_domain`` first (``Machine.ik`` raises)."""
    P = _points(P)
    rad = leg_radicand(P, L)
    with np.errstate(invalid="ignore"):
        return P + np.sqrt(np.where(rad > 0.0, rad, np.nan))


def fk_discriminant(rho, L: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients of a w^2 - w/2 + c = 0 (w = L^2 - |P|^2) and its discriminant 1/4 - 4ac."""
    rho = _points(rho)
    a = np.sum(0.25 / (rho * rho), axis=1)
    c = 0.25 * np.sum(rho * rho, axis=1) - L * L
    return a, c, 0.25 - 4.0 * a * c


def fk_reachable(rho, L: float) -> np.ndarray:
    """True where joint coordinates assemble in the working mode (real root, w > 0, rho > 0)."""
    rho = _points(rho)
    a, c, disc = fk_discriminant(rho, L)
    with np.errstate(invalid="ignore"):
        w = (0.5 + np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2.0 * a)
    return (disc >= 0) & (w > 0) & np.all(rho > 0, axis=1)


def fk(rho, L: float) -> np.ndarray:
    """Closed-form forward kinematics, working assembly mode only (the '+' root; the other root is
    the mirror mode, e.g. 207.055 (1,1,1) at rho = (L, L, L)). Unassemblable rho give NaN."""
    rho = _points(rho)
    a, c, disc = fk_discriminant(rho, L)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = (0.5 + np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2.0 * a)
        return (rho * rho - w[:, None]) / (2.0 * rho)


def leg_vectors(P, L: float) -> np.ndarray:
    """A (N, 3, 3): row i is c_i - b_i = P - rho_i e_i, the leg from carriage to platform."""
    P = _points(P)
    rho = ik(P, L)
    A = np.repeat(P[:, None, :], 3, axis=1)
    idx = np.arange(3)
    A[:, idx, idx] -= rho
    return A


def parallel_jacobian(P, L: float) -> np.ndarray:
    """The paper's A (eq. 3), (N, 3, 3)."""
    return leg_vectors(P, L)


def serial_jacobian(P, L: float) -> np.ndarray:
    """The paper's B = diag(eta_i), eta_i = (c_i - b_i) . e_i = p_i - rho_i = -r_i, (N, 3, 3)."""
    P = _points(P)
    eta = P - ik(P, L)
    B = np.zeros((len(P), 3, 3))
    idx = np.arange(3)
    B[:, idx, idx] = eta
    return B


def inverse_jacobian(P, L: float) -> np.ndarray:
    """J^-1 = B^-1 A (N, 3, 3): joint rates = J^-1 @ Cartesian velocity of P.
    Row i is (P - rho_i e_i) / (p_i - rho_i): 1 on the diagonal, -p_j / r_i off it."""
    P = _points(P)
    r = np.sqrt(leg_radicand(P, L))                      # (N, 3)
    Jinv = -P[:, None, :] / r[:, :, None]
    idx = np.arange(3)
    Jinv[:, idx, idx] = 1.0
    return Jinv


def jacobian(P, L: float) -> np.ndarray:
    """J = (J^-1)^-1 = A^-1 B (N, 3, 3): Cartesian velocity = J @ joint rates."""
    return np.linalg.inv(inverse_jacobian(P, L))


def joint_path(P, dP, ddP, L: float):
    """rho, rho' and rho'' along a Cartesian path given P(s), P'(s), P''(s), all (N, 3).

    rho' = J^-1 P' and rho'' = J^-1 P'' + (d J^-1 / ds) P', written out per leg:
    r_i' = -(sum_{j!=i} p_j p_j') / r_i,
    r_i'' = -(sum_{j!=i} p_j'^2 + p_j p_j'') / r_i - (sum_{j!=i} p_j p_j')^2 / r_i^3.
    """
    P, dP, ddP = _points(P), _points(dP), _points(ddP)
    r = np.sqrt(leg_radicand(P, L))
    pdp = P * dP
    s1 = pdp.sum(axis=1, keepdims=True) - pdp                           # sum_{j!=i} p_j p_j'
    q = dP * dP + P * ddP
    s2 = q.sum(axis=1, keepdims=True) - q                               # sum_{j!=i} p_j'^2 + p_j p_j''
    rho = P + r
    drho = dP - s1 / r
    ddrho = ddP - s2 / r - s1 * s1 / (r * r * r)
    return rho, drho, ddrho


def _sym3_eigvals(a11, a22, a33, a12, a13, a23) -> np.ndarray:
    """Eigenvalues of symmetric 3x3 matrices given by their six entries (each (N,)), descending.

    Closed form, several times faster than numpy's batched eigh/SVD (~1.5 s per 1e6 here). The
    trigonometric solution of the characteristic cubic (Smith 1961) loses accuracy where two
    eigenvalues nearly coincide -- which is exactly where the psi bounds are met (Q2 has psi_1 =
    psi_2) -- so only the well-separated eigenvalue is taken from it: the close pair comes from the
    2x2 projection of M onto the plane orthogonal to that eigenvalue's eigenvector, whose
    eigenvalues have a cancellation-free formula."""
    q = (a11 + a22 + a33) / 3.0
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    p2 = b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    det = (b11 * (b22 * b33 - a23 * a23) - a12 * (a12 * b33 - a23 * a13)
           + a13 * (a12 * a23 - b22 * a13))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(p > 0, det / (2.0 * p * p * p), 0.0)
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    e1 = q + 2.0 * p * np.cos(phi)
    e3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e2 = 3.0 * q - e1 - e3
    top_is_far = (e1 - e2) >= (e2 - e3)
    lam = np.where(top_is_far, e1, e3)
    # Eigenvector of the separated eigenvalue: the largest cross product of rows of M - lam I
    # (flat component arrays throughout: (N, 3) temporaries cost several times more here).
    d11, d22, d33 = a11 - lam, a22 - lam, a33 - lam
    # r1 x r2, r1 x r3, r2 x r3 with r1 = (d11, a12, a13), r2 = (a12, d22, a23), r3 = (a13, a23, d33)
    c = [(a12 * a23 - a13 * d22, a13 * a12 - d11 * a23, d11 * d22 - a12 * a12),
         (a12 * d33 - a13 * a23, a13 * a13 - d11 * d33, d11 * a23 - a12 * a13),
         (d22 * d33 - a23 * a23, a23 * a13 - a12 * d33, a12 * a23 - d22 * a13)]
    n = [x * x + y * y + z * z for x, y, z in c]
    use0 = (n[0] >= n[1]) & (n[0] >= n[2])
    use1 = ~use0 & (n[1] >= n[2])
    vx = np.where(use0, c[0][0], np.where(use1, c[1][0], c[2][0]))
    vy = np.where(use0, c[0][1], np.where(use1, c[1][1], c[2][1]))
    vz = np.where(use0, c[0][2], np.where(use1, c[1][2], c[2][2]))
    vn = np.sqrt(np.where(use0, n[0], np.where(use1, n[1], n[2])))
    degenerate = ~(vn > 0)                       # M = lam I (e.g. the isotropic point)
    vn = np.where(degenerate, 1.0, vn)
    vx, vy, vz = vx / vn, vy / vn, np.where(degenerate, 1.0, vz / vn)
    # u1 = v x e_k with e_k the axis least aligned with v, u2 = v x u1: the plane orthogonal to v.
    ax, ay, az = np.abs(vx), np.abs(vy), np.abs(vz)
    kx = (ax <= ay) & (ax <= az)
    ky = ~kx & (ay <= az)
    u1x = np.where(kx, 0.0, np.where(ky, -vz, vy))
    u1y = np.where(kx, vz, np.where(ky, 0.0, -vx))
    u1z = np.where(kx, -vy, np.where(ky, vx, 0.0))
    un = np.sqrt(u1x * u1x + u1y * u1y + u1z * u1z)
    u1x, u1y, u1z = u1x / un, u1y / un, u1z / un
    u2x, u2y, u2z = vy * u1z - vz * u1y, vz * u1x - vx * u1z, vx * u1y - vy * u1x

    def quad(x0, x1, x2, y0, y1, y2):  # x^T M y
        return (a11 * x0 * y0 + a22 * x1 * y1 + a33 * x2 * y2 + a12 * (x0 * y1 + x1 * y0)
                + a13 * (x0 * y2 + x2 * y0) + a23 * (x1 * y2 + x2 * y1))
    pa = quad(u1x, u1y, u1z, u1x, u1y, u1z)
    pd = quad(u2x, u2y, u2z, u2x, u2y, u2z)
    pb = quad(u1x, u1y, u1z, u2x, u2y, u2z)
    mid, half = 0.5 * (pa + pd), np.hypot(0.5 * (pa - pd), pb)
    hi_, lo_ = mid + half, mid - half
    out = np.empty((len(lam), 3))
    out[:, 0] = np.where(top_is_far, lam, hi_)
    out[:, 1] = np.where(top_is_far, hi_, lo_)
    out[:, 2] = np.where(top_is_far, lo_, lam)
    return out


def velocity_factors(P, L: float) -> np.ndarray:
    """psi_1 >= psi_2 >= psi_3 (N, 3): singular values of J, i.e. 1/xi_k with xi_k^2 the
    eigenvalues of (J J^T)^-1 = J^-T J^-1 (paper 3.3).

    M = J^-T J^-1 is written out entry by entry from J^-1 = [[1, -y/r1, -z/r1], [-x/r2, 1, -z/r2],
    [-x/r3, -y/r3, 1]] so that 1e6 points cost a few dozen flat array operations."""
    P = _points(P)
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    L2 = L * L
    x2, y2, z2 = x * x, y * y, z * z
    i1 = 1.0 / (L2 - y2 - z2)            # 1 / r_i^2
    i2 = 1.0 / (L2 - x2 - z2)
    i3 = 1.0 / (L2 - x2 - y2)
    s1, s2, s3 = np.sqrt(i1), np.sqrt(i2), np.sqrt(i3)
    m11 = 1.0 + x2 * (i2 + i3)
    m22 = 1.0 + y2 * (i1 + i3)
    m33 = 1.0 + z2 * (i1 + i2)
    m12 = x * y * i3 - y * s1 - x * s2
    m13 = x * z * i2 - z * s1 - x * s3
    m23 = y * z * i1 - z * s2 - y * s3
    xi2 = _sym3_eigvals(m11, m22, m33, m12, m13, m23)    # descending
    # The smallest eigenvalue of M loses all accuracy near a singularity (M's spread passes 1e16);
    # det(J^-1)^2 / (xi_1^2 xi_2^2) keeps it, because the two large eigenvalues and the determinant
    # stay accurate there. Exactly singular points give det = 0 and psi_1 = inf, as they should.
    det = 1.0 - y * z * s2 * s3 - x * y * s1 * s2 - x * z * s1 * s3 - 2.0 * x * y * z * s1 * s2 * s3
    with np.errstate(divide="ignore", invalid="ignore"):
        xi2[:, 2] = det * det / (xi2[:, 0] * xi2[:, 1])
        return 1.0 / np.sqrt(xi2[:, ::-1])                # ascending xi -> descending psi


def condition_number(P, L: float) -> np.ndarray:
    """kappa = sigma_max / sigma_min of J (the same for J^-1), (N,)."""
    psi = velocity_factors(P, L)
    return psi[:, 0] / psi[:, 2]


def joint_rate_amplification(P, direction, L: float) -> np.ndarray:
    """|J^-1 u| for a unit Cartesian direction u (3,) or (N, 3): joint speed per unit tool speed."""
    u = np.broadcast_to(np.asarray(direction, dtype=float), _points(P).shape)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    return np.linalg.norm(np.einsum("nij,nj->ni", inverse_jacobian(P, L), u), axis=1)


def serial_singularity_distance(P, L: float) -> np.ndarray:
    """Cartesian distance (mm) from P to the nearest serial singularity, (N,): leg i is
    perpendicular to its actuator on the cylinder sum_{j!=i} p_j^2 = L^2, so the distance is
    L - sqrt(sum_{j!=i} p_j^2), negative once beyond it."""
    P = _points(P)
    sq = P * P
    q = sq.sum(axis=1, keepdims=True) - sq
    return np.min(L - np.sqrt(q), axis=1)


def parallel_singularity_distance(P, L: float) -> np.ndarray:
    """First-order Cartesian distance (mm) to the parallel singularity det A = 0, (N,):
    |det A| / |grad det A| (Jacobi's formula with dA_i/dP_k = e_k - (J^-1)_ik e_i). Exact on a
    plane, an estimate elsewhere; inf where det A is stationary (the isotropic point, where it is
    largest). ``parallel_singularity_index`` is the bounded companion."""
    P = _points(P)
    A = leg_vectors(P, L)
    Jinv = inverse_jacobian(P, L)
    det = np.linalg.det(A)
    # Cofactor matrix C_ij = d det / d A_ij.
    C = np.empty_like(A)
    for i in range(3):
        for j in range(3):
            i1, i2 = [k for k in range(3) if k != i]
            j1, j2 = [k for k in range(3) if k != j]
            C[:, i, j] = ((-1) ** (i + j)) * (A[:, i1, j1] * A[:, i2, j2] - A[:, i1, j2] * A[:, i2, j1])
    diagC = np.einsum("nii->ni", C)
    grad = C.sum(axis=1) - np.einsum("nik,ni->nk", Jinv, diagC)
    with np.errstate(divide="ignore"):
        return np.abs(det) / np.linalg.norm(grad, axis=1)


def parallel_singularity_index(P, L: float) -> np.ndarray:
    """det A / L^3 (N,): the volume spanned by the unit leg directions, 1 at the isotropic point
    (legs orthogonal), 0 at a parallel singularity (legs coplanar)."""
    return np.linalg.det(leg_vectors(P, L)) / L**3 * -1.0


# ========================================================================================= design
@dataclass(frozen=True)
class Design:
    """What a cube side and psi bounds imply (machine frame, mm)."""
    cube_side_mm: float
    psi_bounds: tuple[float, float]
    leg_length_mm: float
    t1_mm: float            # Q1 = t1 (1,1,1), the vertex towards +x+y+z
    t2_mm: float            # Q2 = t2 (1,1,1), the vertex towards -x-y-z
    joint_min_mm: float     # lowest rho over the cube (all three joints alike by symmetry)
    joint_max_mm: float     # highest rho over the cube, reached at (t1, 0, 0), not at Q1

    @property
    def cube_min(self) -> np.ndarray:
        return np.full(3, self.t2_mm)

    @property
    def cube_max(self) -> np.ndarray:
        return np.full(3, self.t1_mm)


def _diagonal_factors(u: float) -> tuple[float, float]:
    """psi along the diagonal and the double factor across it at p = u (1,1,1), unit leg."""
    s = math.sqrt(1.0 - 2.0 * u * u)
    return s / abs(s - 2.0 * u), s / abs(s + u)


def _diagonal_limits(lo: float, hi: float) -> tuple[float, float]:
    """Where, on a unit leg, psi first leaves [lo, hi] along the diagonal p = u (1,1,1).

    With s = sqrt(1 - 2u^2), the factor along the diagonal is f_a = s / (s - 2u) and the double one
    across it f_b = s / (s + u). Towards +u, f_a grows from 1 to infinity and f_b falls from 1;
    towards -u, f_b grows and f_a falls. Each "factor = bound" equation squares to a quadratic in
    u^2: f_a = f gives s (f - 1) = 2 f u, f_b = f gives s (1 - f) = f u. Q1 is the nearer of the
    two positive roots, Q2 the nearer of the two negative ones (closed form: no root finding)."""
    def root(f: float, k: float) -> float:     # the u with s (1 - f) = k f u
        return (1.0 - f) / math.copysign(math.sqrt(k * k * f * f + 2.0 * (1.0 - f) ** 2), k)
    u1 = min(root(hi, -2.0), root(lo, 1.0))     # f_a = hi, f_b = lo
    u2 = max(root(hi, 1.0), root(lo, -2.0))     # f_b = hi, f_a = lo
    return u1, u2


def cube_joint_range(cube_min, cube_max, L: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact joint range over an axis-aligned box: rho_i = p_i + sqrt(L^2 - p_j^2 - p_k^2) grows
    with p_i and with the distance of (p_j, p_k) from the axis shrinking."""
    lo, hi = np.asarray(cube_min, float), np.asarray(cube_max, float)
    far = np.maximum(np.abs(lo), np.abs(hi))                     # largest |p_j| in the box
    near = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    jmin, jmax = np.empty(3), np.empty(3)
    for i in range(3):
        j, k = [a for a in range(3) if a != i]
        rad_min = L * L - far[j] ** 2 - far[k] ** 2
        rad_max = L * L - near[j] ** 2 - near[k] ** 2
        if rad_min <= 0:
            raise MachineFileError(f"leg length {L:.3f} mm cannot reach the whole cube "
                                   f"(a leg would pass its serial singularity)")
        jmin[i] = lo[i] + math.sqrt(rad_min)
        jmax[i] = hi[i] + math.sqrt(rad_max)
    return jmin, jmax


def derive_design(cube_side_mm: float, psi_bounds=(0.5, 2.0)) -> Design:
    """L, cube placement and joint range from a cube side and bounds [lo, hi] on psi."""
    lo, hi = float(psi_bounds[0]), float(psi_bounds[1])
    if not (0 < cube_side_mm <= MAX_SIZE_MM):
        raise MachineFileError(f"cube side must be a positive number of mm up to {MAX_SIZE_MM:g}, "
                               f"got {cube_side_mm}")
    if not (PSI_LIMITS[0] <= lo < 1 < hi <= PSI_LIMITS[1]):
        raise MachineFileError(f"psi bounds must satisfy {PSI_LIMITS[0]:g} <= low < 1 < high <= "
                               f"{PSI_LIMITS[1]:g}, got [{lo}, {hi}]")
    u1, u2 = _diagonal_limits(lo, hi)
    L = cube_side_mm / (u1 - u2)
    if not L <= MAX_SIZE_MM:
        raise MachineFileError(f"a {cube_side_mm:g} mm cube with psi in [{lo:.10g}, {hi:.10g}] needs "
                               f"{L:.4g} mm legs: widen the psi bounds")
    t1, t2 = u1 * L, u2 * L
    jmin, jmax = cube_joint_range(np.full(3, t2), np.full(3, t1), L)
    return Design(cube_side_mm, (lo, hi), L, t1, t2, float(jmin[0]), float(jmax[0]))


# ============================================================================ workspace cells
OUTSIDE_CELL, BOUNDARY_CELL, INSIDE_CELL = 0, 1, 2     # workspace.OUTSIDE / BOUNDARY / INSIDE
_SVD_MARGIN = 1e-12                  # relative slack for the floating point SVD of the midpoint matrix


def _others(a: np.ndarray) -> np.ndarray:
    """sum over j != i of a_j, per column i."""
    return a.sum(axis=1, keepdims=True) - a


@dataclass(frozen=True)
class OrthoglideCells:
    """Sound bounds of the Orthoglide's reach constraints over axis-aligned boxes, for the
    workspace octree. A point is reachable when every leg reaches it, every joint lies within its
    stroke, psi within its bounds (when ``psi_bounds`` is set) and det J^-1 > 0 (the isotropic
    point's side of the parallel singularity).

    * IK domain and strokes: exact per box by monotonicity. rho_i grows with p_i and falls with
      p_j^2 + p_k^2, so its range over a box is [lo_i + sqrt(L^2 - far_j^2 - far_k^2),
      hi_i + sqrt(L^2 - near_j^2 - near_k^2)] (far/near = largest/smallest |p| over the box).
    * psi: a rigorous interval bound. Each off-diagonal entry of J^-1, -p_j / sqrt(L^2 - p_j^2 -
      p_k^2), is monotone in p_j and in p_k^2, so its exact range over the box is read off the
      corners of the box. Every J^-1(P) for P in the box is then C + E with C the midpoint matrix
      and |E_ij| <= R_ij (the entry radii), hence ||E||_2 <= e = min(||R||_F, sqrt(||R||_1
      ||R||_inf)). Weyl's inequality gives |xi_k(P) - xi_k(C)| <= e for the singular values
      xi_k = 1/psi_k of J^-1. So xi_min(C) - e >= 1/psi_hi and xi_max(C) + e <= 1/psi_lo proves
      psi inside its bounds on the whole box, and the opposite strict inequalities prove it
      outside on the whole box. The overestimate shrinks linearly with the cell.
    * Parallel singularity side: if xi_min(C) - e > 0 no matrix of the family is singular, so
      det J^-1 keeps one sign over the box: that of det C.
    * Serial singularity (psi bounded only): row i of J^-1 has norm L / r_i, so psi_min <= r_i / L
      and a box whose largest r_i is below psi_lo L is outside; this also settles boxes that
      straddle the IK domain's edge, where J^-1 has no interval bound.

    Soundness is up to floating point rounding of the bound formulas (~1e-13 relative); the SVD of
    C gets an explicit relative slack of 1e-12."""
    leg_length_mm: float
    joint_min_mm: np.ndarray
    joint_max_mm: np.ndarray
    joint_offset_mm: np.ndarray
    psi_bounds: tuple[float, float] | None       # None: strokes and singularities only

    @property
    def psi_bounded(self) -> bool:
        return self.psi_bounds is not None

    def relaxed(self, stroke_mm: float, psi_relative: float) -> "OrthoglideCells":
        b = self.psi_bounds
        return OrthoglideCells(self.leg_length_mm, self.joint_min_mm - stroke_mm, self.joint_max_mm + stroke_mm,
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

    def classify_boxes(self, box_min, box_max) -> np.ndarray:
        """INSIDE / OUTSIDE / BOUNDARY per axis-aligned box (N, 3) from sound bounds over each box."""
        lo, hi = np.atleast_2d(np.asarray(box_min, float)), np.atleast_2d(np.asarray(box_max, float))
        n = len(lo)
        L2 = self.leg_length_mm ** 2
        lo2, hi2 = lo * lo, hi * hi
        far2 = np.maximum(lo2, hi2)
        near2 = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(lo2, hi2))
        rad_min = L2 - _others(far2)               # smallest L^2 - p_j^2 - p_k^2 over the box, per leg
        rad_max = L2 - _others(near2)
        dom_in = np.all(rad_min > 0, axis=1)
        dom_out = np.any(rad_max <= 0, axis=1)

        # Joint range over the in-domain part of the box (a valid bound even for straddling boxes).
        rho_lo = lo + np.sqrt(np.maximum(rad_min, 0.0)) + self.joint_offset_mm
        rho_hi = hi + np.sqrt(np.maximum(rad_max, 0.0)) + self.joint_offset_mm
        stroke_in = np.all((rho_lo >= self.joint_min_mm) & (rho_hi <= self.joint_max_mm), axis=1)
        stroke_out = np.any((rho_hi < self.joint_min_mm) | (rho_lo > self.joint_max_mm), axis=1)

        inside = dom_in & stroke_in
        outside = dom_out | stroke_out
        if self.psi_bounds is not None:
            # Row i of J^-1 is the leg vector over -r_i, of norm L / r_i, so xi_max >= L / r_i and
            # psi_min <= r_i / L: near the serial singularity psi_min falls below its bound. This also
            # settles boxes that straddle the IK domain, where J^-1 has no interval bound.
            outside |= np.any(np.sqrt(np.maximum(rad_max, 0.0)) < self.psi_bounds[0] * self.leg_length_mm, axis=1)
        todo = np.flatnonzero(dom_in & ~outside)    # J^-1 only exists on boxes wholly in the domain
        if len(todo):
            sing_in, sing_out = self._jinv_bounds(lo[todo], hi[todo], lo2[todo], far2[todo], near2[todo])
            inside[todo] &= sing_in
            outside[todo] |= sing_out
        status = np.full(n, BOUNDARY_CELL, dtype=np.int8)
        status[inside & ~outside] = INSIDE_CELL
        status[outside] = OUTSIDE_CELL
        return status

    def _jinv_bounds(self, lo, hi, lo2, far2, near2):
        """(proved fine, proved bad) per box from the interval bound on J^-1 (class docstring)."""
        L2 = self.leg_length_mm ** 2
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
        if self.psi_bounds is not None:
            psi_lo, psi_hi = self.psi_bounds
            fine &= (xi_min - e >= 1.0 / psi_hi) & (xi_max + e <= 1.0 / psi_lo)
            bad |= (xi_min + e < 1.0 / psi_hi) | (xi_max - e > 1.0 / psi_lo)
        return fine, bad

    def reachable(self, P) -> np.ndarray:
        """The pointwise test the boxes bound, (N,) bool."""
        P = _points(P)
        L = self.leg_length_mm
        ok = in_ik_domain(P, L)
        Pd = P[ok]
        rho = ik(Pd, L) + self.joint_offset_mm
        sub = np.all((rho >= self.joint_min_mm) & (rho <= self.joint_max_mm), axis=1)
        sub &= np.linalg.det(inverse_jacobian(Pd, L)) > 0
        if self.psi_bounds is not None:
            psi = velocity_factors(Pd, L)
            sub &= (psi[:, 0] <= self.psi_bounds[1]) & (psi[:, 2] >= self.psi_bounds[0])
        ok[ok] = sub
        return ok


# =================================================================================== plug-in
def _leg_length_bound(name, v) -> None:
    if not (0 < v <= MAX_SIZE_MM):
        raise MachineFileError(f"{name} must be > 0 and at most {MAX_SIZE_MM:g}, got {v}")


KEYS = (
    Key("design.psi_bounds", "vector", "bounds [low, high] on the velocity factors psi over the cube "
        "(0.01 <= low < 1 < high <= 100): they place the cube (Q1, Q2 where psi meets them) and fix L",
        default=(0.5, 2.0), size=2),
    Key("design.leg_length_mm", "number", "override the derived leg length L (the strokes are "
        "re-derived for the cube)", default_text="derived: 310.583 for the prototype",
        bound=_leg_length_bound),
) + bodymod.KEYS


@dataclass(frozen=True)
class Orthoglide(Kinematics):
    """The Orthoglide: three orthogonal linear actuators, three parallelogram legs of length L,
    a platform that only translates. Joint i is carriage i's position rho_i (mm, offset added)."""
    design: Design
    leg_length_mm: float
    joint_min_mm: np.ndarray
    joint_max_mm: np.ndarray
    joint_offset_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    body: bodymod.BodyGeometry = field(default_factory=bodymod.BodyGeometry)   # the legs' solids, for the body check

    name: ClassVar[str] = "orthoglide"
    joint_names: ClassVar[tuple[str, ...]] = ("rho1", "rho2", "rho3")
    joint_units: ClassVar[tuple[str, ...]] = ("mm", "mm", "mm")
    keys: ClassVar[tuple] = KEYS

    @classmethod
    def from_design(cls, design: Design) -> "Orthoglide":
        return cls(design, design.leg_length_mm, np.full(3, design.joint_min_mm),
                   np.full(3, design.joint_max_mm))

    @classmethod
    def from_config(cls, values: dict, given: set, preset=None) -> "Orthoglide":
        base = preset.design if isinstance(preset, Orthoglide) else None
        side = (values["design.cube_side_mm"] if "design.cube_side_mm" in given or base is None
                else base.cube_side_mm)
        bounds = (tuple(values["design.psi_bounds"]) if "design.psi_bounds" in given or base is None
                  else base.psi_bounds)
        d = derive_design(side, bounds)
        L = values["design.leg_length_mm"] if "design.leg_length_mm" in given else d.leg_length_mm
        if L != d.leg_length_mm:
            # A hand-set L keeps the cube as derived; its strokes must still cover that cube.
            jmin, jmax = cube_joint_range(d.cube_min, d.cube_max, L)
        else:
            jmin, jmax = np.full(3, d.joint_min_mm), np.full(3, d.joint_max_mm)
        if "joints.stroke_min_mm" in given:
            jmin = values["joints.stroke_min_mm"]
        if "joints.stroke_max_mm" in given:
            jmax = values["joints.stroke_max_mm"]
        return cls(d, L, jmin, jmax, values["joints.offset_mm"], bodymod.BodyGeometry.from_config(values, given))

    def validate(self) -> None:
        if np.any(self.joint_min_mm >= self.joint_max_mm) or np.any(self.joint_min_mm <= 0):
            raise MachineFileError("joint strokes must satisfy 0 < stroke_min_mm < stroke_max_mm, got "
                                   f"{self.joint_min_mm.tolist()} .. {self.joint_max_mm.tolist()}")
        # The cube must be reachable at all (a hand-set L may be too short).
        cube_joint_range(self.cube_min, self.cube_max, self.leg_length_mm)

    @property
    def cube_min(self) -> np.ndarray:
        return self.design.cube_min

    @property
    def cube_max(self) -> np.ndarray:
        return self.design.cube_max

    @property
    def velocity_factor_range(self) -> tuple[float, float]:
        return self.design.psi_bounds

    @property
    def speed_bound_factor(self) -> float:
        return self.design.psi_bounds[0]

    def describe(self) -> dict:
        return {"leg_length_mm": self.leg_length_mm, "cube_side_mm": self.design.cube_side_mm,
                "psi_bounds": list(self.design.psi_bounds)}

    def report_fields(self, jerk_limited: bool = True) -> dict:
        return {"leg_length_mm": self.leg_length_mm}

    def design_rows(self) -> list[tuple[str, str]]:
        lo, hi = self.design.psi_bounds
        return [("leg length L", f"{self.leg_length_mm:.3f} mm"), ("psi bounds", f"[{lo:.4g}, {hi:.4g}]")]

    # ----------------------------------------------------------------- the interface
    def in_domain(self, P) -> np.ndarray:
        return in_ik_domain(P, self.leg_length_mm)

    def joints_of(self, P) -> np.ndarray:
        return ik(P, self.leg_length_mm) + self.joint_offset_mm

    def ik(self, P) -> np.ndarray:
        """``Kinematics.ik`` with the radicand computed once (the setpoint writer's hot path):
        ``joints_of`` is NaN exactly where a point is outside the domain, and only then does the
        interface's check run, to raise naming the first such point."""
        R = self.joints_of(P)
        if np.isnan(R).any():
            return super().ik(P)
        return R

    def compiled_ik(self, P) -> np.ndarray:
        from .orthoglide_kernels import ik as kernel    # numba loads on first use
        P = np.ascontiguousarray(_points(P), dtype=float)
        R = np.empty((len(P), 3))
        if not kernel(P, float(self.leg_length_mm), np.asarray(self.joint_offset_mm, float) * np.ones(3), R):
            return self.ik(P)           # a point outside the domain: raise naming it
        return R

    def assembles(self, R) -> np.ndarray:
        return fk_reachable(_points(R) - self.joint_offset_mm, self.leg_length_mm)

    def points_of(self, R) -> np.ndarray:
        return fk(_points(R) - self.joint_offset_mm, self.leg_length_mm)

    def inverse_jacobian(self, P) -> np.ndarray:
        return inverse_jacobian(P, self.leg_length_mm)

    def jacobian(self, P) -> np.ndarray:
        return jacobian(P, self.leg_length_mm)

    def joint_path(self, P, dP, ddP):
        rho, d1, d2 = joint_path(P, dP, ddP, self.leg_length_mm)
        return rho + self.joint_offset_mm, d1, d2

    def compiled_joint_path(self, P, dP, ddP):
        from .orthoglide_kernels import joint_path as kernel    # numba loads on first use
        P, dP, ddP = (np.ascontiguousarray(_points(x), dtype=float) for x in (P, dP, ddP))
        n = len(P)
        return kernel(P, dP, ddP, float(self.leg_length_mm), np.asarray(self.joint_offset_mm, float) * np.ones(3),
                      np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)))

    def joint_acceleration(self, P, dP, ddP, sd, sdd, compiled: bool = False) -> np.ndarray:
        if not compiled:
            return super().joint_acceleration(P, dP, ddP, sd, sdd)
        from .orthoglide_kernels import joint_acceleration    # numba loads on first use
        P, dP, ddP = (np.ascontiguousarray(_points(x), dtype=float) for x in (P, dP, ddP))
        return joint_acceleration(P, dP, ddP, np.ascontiguousarray(sd, float), np.ascontiguousarray(sdd, float),
                                  float(self.leg_length_mm), np.empty((len(P), 3)))

    def velocity_factors(self, P) -> np.ndarray:
        return velocity_factors(P, self.leg_length_mm)

    def condition_number(self, P) -> np.ndarray:
        return condition_number(P, self.leg_length_mm)

    def joint_rate_amplification(self, P, direction) -> np.ndarray:
        return joint_rate_amplification(P, direction, self.leg_length_mm)

    def extra_flags(self, P, psi=None) -> np.ndarray:
        psi = velocity_factors(P, self.leg_length_mm) if psi is None else psi
        lo, hi = self.design.psi_bounds
        psi_bad = (psi[:, 0] > hi * (1 + 1e-9)) | (psi[:, 2] < lo * (1 - 1e-9))
        sub = np.zeros(len(P), dtype=np.int8)
        sub[psi_bad] |= PSI_OUT_OF_BOUNDS
        return sub

    def joint_range(self, box_min, box_max) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = cube_joint_range(box_min, box_max, self.leg_length_mm)
        return lo + self.joint_offset_mm, hi + self.joint_offset_mm

    def body_pose(self, P, nose) -> bodymod.BodyPose:
        """The legs' bars, carriages, platform and spindle housing at controlled points P with the
        spindle's gauge line at ``nose`` (``kinematics.body``)."""
        return bodymod.pose(self.body, P, nose, -leg_vectors(P, self.leg_length_mm))

    def body_motion_bound(self, box_min, box_max) -> np.ndarray:
        """The most any point of the body moves per mm the controlled point moves, over each box
        (N,): the platform 1:1, carriage i by |d rho_i| <= |row i of J^-1| |dP| = (L / r_i) |dP|, a
        bar point between its two ends; +inf where the box leaves the IK domain."""
        lo, hi = np.atleast_2d(np.asarray(box_min, float)), np.atleast_2d(np.asarray(box_max, float))
        far2 = np.maximum(lo * lo, hi * hi)
        rad_min = self.leg_length_mm ** 2 - _others(far2)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(rad_min > 0, self.leg_length_mm / np.sqrt(np.maximum(rad_min, 0.0)), np.inf)
        return np.maximum(1.0, g.max(axis=1))

    def workspace_cells(self, psi: bool = True) -> OrthoglideCells:
        return OrthoglideCells(float(self.leg_length_mm), np.asarray(self.joint_min_mm, float),
                               np.asarray(self.joint_max_mm, float), np.asarray(self.joint_offset_mm, float),
                               tuple(self.design.psi_bounds) if psi else None)
