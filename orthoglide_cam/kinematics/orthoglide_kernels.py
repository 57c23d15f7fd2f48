"""The Orthoglide's hot loop, compiled (numba): ``orthoglide.joint_path``'s joint acceleration,
the numpy form its reference (the same operations in the same order: the same bits, tested in
tests/test_kinematics.py). Imported only where a kernel is asked for: numba costs about 0.5 s
to load."""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def _leg(LL, sq, a, pdp, b, q, c, dp, ddp, v2, sdd):
    r = math.sqrt(LL - (sq - a))
    s1 = pdp - b
    d1 = dp - s1 / r
    d2 = ddp - (q - c) / r - s1 * s1 / (r * r * r)
    return d2 * v2 + d1 * sdd


@njit(cache=True)
def joint_acceleration(P, dP, ddP, sd, sdd, L, out):
    """out[n, i] = rho_i'' sdot^2 + rho_i' sddot at each point (``Orthoglide.joint_acceleration``):
    r_i = sqrt(L^2 - sum_{j != i} p_j^2), rho_i' = p_i' - s1_i / r_i,
    rho_i'' = p_i'' - s2_i / r_i - s1_i^2 / r_i^3 (``orthoglide.joint_path``)."""
    LL = L * L
    for n in range(P.shape[0]):
        a0, a1, a2 = P[n, 0] * P[n, 0], P[n, 1] * P[n, 1], P[n, 2] * P[n, 2]
        b0, b1, b2 = P[n, 0] * dP[n, 0], P[n, 1] * dP[n, 1], P[n, 2] * dP[n, 2]
        c0 = dP[n, 0] * dP[n, 0] + P[n, 0] * ddP[n, 0]
        c1 = dP[n, 1] * dP[n, 1] + P[n, 1] * ddP[n, 1]
        c2 = dP[n, 2] * dP[n, 2] + P[n, 2] * ddP[n, 2]
        sq, pdp, q = (a0 + a1) + a2, (b0 + b1) + b2, (c0 + c1) + c2
        v2, u = sd[n] * sd[n], sdd[n]
        out[n, 0] = _leg(LL, sq, a0, pdp, b0, q, c0, dP[n, 0], ddP[n, 0], v2, u)
        out[n, 1] = _leg(LL, sq, a1, pdp, b1, q, c1, dP[n, 1], ddP[n, 1], v2, u)
        out[n, 2] = _leg(LL, sq, a2, pdp, b2, q, c2, dP[n, 2], ddP[n, 2], v2, u)
    return out


@njit(cache=True)
def joint_path(P, dP, ddP, L, offset, rho, d1, d2):
    """``orthoglide.joint_path`` (rho with the joint offsets, rho', rho''), point by point."""
    LL = L * L
    for n in range(P.shape[0]):
        a0, a1, a2 = P[n, 0] * P[n, 0], P[n, 1] * P[n, 1], P[n, 2] * P[n, 2]
        b0, b1, b2 = P[n, 0] * dP[n, 0], P[n, 1] * dP[n, 1], P[n, 2] * dP[n, 2]
        c0 = dP[n, 0] * dP[n, 0] + P[n, 0] * ddP[n, 0]
        c1 = dP[n, 1] * dP[n, 1] + P[n, 1] * ddP[n, 1]
        c2 = dP[n, 2] * dP[n, 2] + P[n, 2] * ddP[n, 2]
        sq, pdp, q = (a0 + a1) + a2, (b0 + b1) + b2, (c0 + c1) + c2
        for i in range(3):
            a = a0 if i == 0 else (a1 if i == 1 else a2)
            b = b0 if i == 0 else (b1 if i == 1 else b2)
            c = c0 if i == 0 else (c1 if i == 1 else c2)
            r = math.sqrt(LL - (sq - a))
            s1 = pdp - b
            rho[n, i] = (P[n, i] + r) + offset[i]
            d1[n, i] = dP[n, i] - s1 / r
            d2[n, i] = ddP[n, i] - (q - c) / r - s1 * s1 / (r * r * r)
    return rho, d1, d2
