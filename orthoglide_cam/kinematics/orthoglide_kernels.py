"""The Orthoglide's hot loops, compiled (numba): ``orthoglide.joint_path``, the joint
acceleration from it and the inverse kinematics, the numpy forms their reference (the same operations in the same order: the same bits, tested in
tests/test_kinematics.py). Imported only where a kernel is asked for: numba costs about 0.5 s
to load."""
from __future__ import annotations

import math

from numba import njit

from .. import compiled  # noqa: F401  (keys numba's cache by the kernels' sources)


@njit(cache=True, inline="always")
def _sums(P, dP, ddP, n):
    """Per coordinate p_j^2, p_j p_j', p_j'^2 + p_j p_j'' and their sums over j, at point n."""
    a0, a1, a2 = P[n, 0] * P[n, 0], P[n, 1] * P[n, 1], P[n, 2] * P[n, 2]
    b0, b1, b2 = P[n, 0] * dP[n, 0], P[n, 1] * dP[n, 1], P[n, 2] * dP[n, 2]
    c0 = dP[n, 0] * dP[n, 0] + P[n, 0] * ddP[n, 0]
    c1 = dP[n, 1] * dP[n, 1] + P[n, 1] * ddP[n, 1]
    c2 = dP[n, 2] * dP[n, 2] + P[n, 2] * ddP[n, 2]
    return (a0, a1, a2), (b0, b1, b2), (c0, c1, c2), (a0 + a1) + a2, (b0 + b1) + b2, (c0 + c1) + c2


@njit(cache=True, inline="always")
def _leg(LL, sq, a, pdp, b, q, c, dp, ddp):
    """Leg i's r_i = sqrt(L^2 - sum_{j != i} p_j^2), rho_i' and rho_i'' (``orthoglide.joint_path``):
    the sums over j != i as the sum over all less the own term, as numpy forms them."""
    r = math.sqrt(LL - (sq - a))
    s1 = pdp - b
    return r, dp - s1 / r, ddp - (q - c) / r - s1 * s1 / (r * r * r)


@njit(cache=True)
def joint_acceleration(P, dP, ddP, sd, sdd, L, out):
    """out[n, i] = rho_i'' sdot^2 + rho_i' sddot at each point (``Orthoglide.joint_acceleration``)."""
    LL = L * L
    for n in range(P.shape[0]):
        a, b, c, sq, pdp, q = _sums(P, dP, ddP, n)
        v2, u = sd[n] * sd[n], sdd[n]
        for i in range(3):
            _, d1, d2 = _leg(LL, sq, a[i], pdp, b[i], q, c[i], dP[n, i], ddP[n, i])
            out[n, i] = d2 * v2 + d1 * u
    return out


@njit(cache=True)
def joint_path(P, dP, ddP, L, offset, rho, d1, d2):
    """``orthoglide.joint_path`` (rho with the joint offsets, rho', rho''), point by point."""
    LL = L * L
    for n in range(P.shape[0]):
        a, b, c, sq, pdp, q = _sums(P, dP, ddP, n)
        for i in range(3):
            r, d1[n, i], d2[n, i] = _leg(LL, sq, a[i], pdp, b[i], q, c[i], dP[n, i], ddP[n, i])
            rho[n, i] = (P[n, i] + r) + offset[i]
    return rho, d1, d2


@njit(cache=True, nogil=True)
def ik(P, L, offset, rho):
    """``Orthoglide.ik`` (rho with the joint offsets) point by point; False, with rho unfinished,
    where a point is outside the domain (a leg's radicand not positive: the numpy form's NaN)."""
    LL = L * L
    for n in range(P.shape[0]):
        a0, a1, a2 = P[n, 0] * P[n, 0], P[n, 1] * P[n, 1], P[n, 2] * P[n, 2]
        sq = (a0 + a1) + a2
        for i, a in enumerate((a0, a1, a2)):
            rad = LL - (sq - a)
            if not rad > 0.0:
                return False
            rho[n, i] = (P[n, i] + math.sqrt(rad)) + offset[i]
    return True
