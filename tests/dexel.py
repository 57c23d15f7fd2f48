"""An independent reference for stock removal: a fine height map (dexels) of a box stock.

Shares nothing with ``orthoglide_cam.sim.stock`` but the motion array and the ``Tool`` dataclass. Each
grid column keeps the lowest height any tool reached over it. For the true (round, not polygonal)
cutter the lowest point of a straight sweep over a column has a closed form: a flat end mill is a
disc swept along the segment (lowest end of the covering interval), a ball end mill a capsule
(end spheres or the lateral cylinder), a vee a cone (convex in the parameter, minimiser in closed
form; a drill is the same cone, its body above it lowers no column); a bull nose is
minimised by golden section (convex). Valid for 3-axis cutters whose flutes
reach above the stock top (material above the lowest point of a column is all removed).
"""
from __future__ import annotations

import math

import numpy as np

from orthoglide_cam import canon

PLANE = {17: (0, 1, 2), 18: (2, 0, 1), 19: (1, 2, 0)}


def tip_segments(motions, sagitta_mm: float = 0.0005):
    """(start, end, tool) of straight pieces; arcs split by angle so the sagitta stays tiny."""
    starts, ends, tools = [], [], []
    for m in motions:
        k = int(m["kind"])
        if k not in (canon.RAPID, canon.FEED, canon.ARC):
            continue
        off = np.asarray(m["tool_offset"], float)
        a, b = np.asarray(m["start"], float) - off, np.asarray(m["end"], float) - off
        if k != canon.ARC:
            starts.append(a)
            ends.append(b)
            tools.append(int(m["tool"]))
            continue
        i, j, n = PLANE[int(m["plane"])]
        c = np.asarray(m["center"], float) - off
        r0 = math.hypot(a[i] - c[i], a[j] - c[j])
        r1 = math.hypot(b[i] - c[i], b[j] - c[j])
        t0 = math.atan2(a[j] - c[j], a[i] - c[i])
        t1 = math.atan2(b[j] - c[j], b[i] - c[i])
        turns = int(m["turns"])
        if turns >= 0:
            sweep = (t1 - t0) % (2 * math.pi) or 2 * math.pi
        else:
            sweep = -((t0 - t1) % (2 * math.pi) or 2 * math.pi)
        sweep += math.copysign(2 * math.pi * max(abs(turns) - 1, 0), sweep)
        r = max(r0, r1, 1e-9)
        step = 2 * math.acos(max(-1.0, 1 - sagitta_mm / r))
        count = max(1, math.ceil(abs(sweep) / step))
        u = np.linspace(0, 1, count + 1)
        pts = np.empty((count + 1, 3))
        ang = t0 + u * sweep
        rad = r0 + u * (r1 - r0)
        pts[:, i] = c[i] + rad * np.cos(ang)
        pts[:, j] = c[j] + rad * np.sin(ang)
        pts[:, n] = a[n] + u * (b[n] - a[n])
        pts[0], pts[-1] = a, b
        starts += list(pts[:-1])
        ends += list(pts[1:])
        tools += [int(m["tool"])] * count
    return np.array(starts).reshape(-1, 3), np.array(ends).reshape(-1, 3), np.array(tools, dtype=int)


def _cover_interval(qx, qy, a, d, R):
    """Parameters t in [0, 1] where the tool axis passes within R of the column (qx, qy)."""
    px, py = qx - a[0], qy - a[1]
    A = d[0] ** 2 + d[1] ** 2
    B = px * d[0] + py * d[1]
    C = px * px + py * py - R * R
    if A < 1e-18:
        inside = C <= 0
        return np.where(inside, 0.0, 1.0), np.where(inside, 1.0, 0.0)
    disc = B * B - A * C
    s = np.sqrt(np.maximum(disc, 0.0))
    r1, r2 = (B - s) / A, (B + s) / A
    ok = (disc >= 0) & (r2 >= 0) & (r1 <= 1)      # the covering interval meets [0, 1]
    t1 = np.where(ok, np.clip(r1, 0, 1), 1.0)
    t2 = np.where(ok, np.clip(r2, 0, 1), 0.0)
    return t1, t2


def _lowest_flat(qx, qy, a, d, R):
    t1, t2 = _cover_interval(qx, qy, a, d, R)
    t = np.where(d[2] > 0, t1, t2)
    return np.where(t1 <= t2, a[2] + t * d[2], np.inf)


def _lowest_ball(qx, qy, a, d, R):
    def sphere(c):
        r2 = (qx - c[0]) ** 2 + (qy - c[1]) ** 2
        return np.where(r2 <= R * R, c[2] + R - np.sqrt(np.maximum(R * R - r2, 0)), np.inf)
    best = np.minimum(sphere(a), sphere(a + d))
    L = float(np.linalg.norm(d))
    if L < 1e-12:
        return best
    u = d / L
    alpha = 1.0 - u[2] ** 2
    if alpha < 1e-12:
        return best
    c0 = a + np.array([0.0, 0.0, R])
    w0 = np.stack([qx - c0[0], qy - c0[1], np.full_like(qx, -c0[2])], -1)
    w0p = w0 - (w0 @ u)[..., None] * u
    ep = np.array([0.0, 0.0, 1.0]) - u[2] * u
    beta = w0p @ ep
    gamma = np.einsum("...i,...i->...", w0p, w0p) - R * R
    disc = beta * beta - alpha * gamma
    ok = disc >= 0
    s = (-beta - np.sqrt(np.where(ok, disc, 0.0))) / alpha
    foot = ((w0 @ u) + s * u[2]) / L
    ok &= (foot >= 0) & (foot <= 1)
    return np.minimum(best, np.where(ok, s, np.inf))


def _lowest_vee(qx, qy, a, d, R, k):
    t1, t2 = _cover_interval(qx, qy, a, d, R)
    L = math.hypot(d[0], d[1])
    if L < 1e-12:
        t = np.where(d[2] > 0, t1, t2)
    else:
        px, py = qx - a[0], qy - a[1]
        al = (px * d[0] + py * d[1]) / L
        be = np.abs(px * d[1] - py * d[0]) / L
        g = d[2] / (k * L)
        if abs(g) < 1:
            t = (al - g * be / math.sqrt(1 - g * g)) / L
        else:
            t = np.full_like(qx, -np.inf if g >= 1 else np.inf)
        t = np.clip(t, t1, t2)
    rho = np.hypot(qx - a[0] - t * d[0], qy - a[1] - t * d[1])
    return np.where(t1 <= t2, a[2] + t * d[2] + k * rho, np.inf)


def _lowest_bull(qx, qy, a, d, R, rc):
    t1, t2 = _cover_interval(qx, qy, a, d, R)
    flat_r = R - rc

    def f(t):
        rho = np.hypot(qx - a[0] - t * d[0], qy - a[1] - t * d[1])
        e = np.clip(rho - flat_r, 0, rc)
        return a[2] + t * d[2] + rc - np.sqrt(np.maximum(rc * rc - e * e, 0))
    lo, hi = t1.copy(), t2.copy()
    g = (math.sqrt(5) - 1) / 2
    for _ in range(60):
        m1, m2 = hi - g * (hi - lo), lo + g * (hi - lo)
        left = f(m1) <= f(m2)
        hi = np.where(left, m2, hi)
        lo = np.where(left, lo, m1)
    return np.where(t1 <= t2, f(0.5 * (lo + hi)), np.inf)


def height_map(motions, tools: dict, box, cell_mm: float = 0.1):
    """Lowest tool height over each column of a grid over the box; (xs, ys, heights)."""
    box = np.asarray(box, float)
    nx = max(1, int(math.ceil((box[3] - box[0]) / cell_mm)))
    ny = max(1, int(math.ceil((box[4] - box[1]) / cell_mm)))
    hx, hy = (box[3] - box[0]) / nx, (box[4] - box[1]) / ny
    xs = box[0] + hx * (np.arange(nx) + 0.5)
    ys = box[1] + hy * (np.arange(ny) + 0.5)
    H = np.full((nx, ny), np.inf)
    S, E, T = tip_segments(motions)

    def tool_of(n):
        return tools[n] if n in tools else next(iter(tools.values()))
    for a, b, tn in zip(S, E, T):
        tool = tool_of(int(tn))
        R = tool.diameter_mm / 2
        if min(a[2], b[2]) >= box[5]:
            continue
        i0 = max(0, int(math.floor((min(a[0], b[0]) - R - box[0]) / hx)))
        i1 = min(nx, int(math.ceil((max(a[0], b[0]) + R - box[0]) / hx)) + 1)
        j0 = max(0, int(math.floor((min(a[1], b[1]) - R - box[1]) / hy)))
        j1 = min(ny, int(math.ceil((max(a[1], b[1]) + R - box[1]) / hy)) + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        qx, qy = np.meshgrid(xs[i0:i1], ys[j0:j1], indexing="ij")
        d = b - a
        if tool.shape == "flat":
            z = _lowest_flat(qx, qy, a, d, R)
        elif tool.shape == "ball":
            z = _lowest_ball(qx, qy, a, d, R)
        elif tool.shape in ("vee", "drill"):   # a drill: the cone within its radius, body above
            z = _lowest_vee(qx, qy, a, d, R, 1.0 / math.tan(math.radians(tool.tip_angle_deg) / 2))
        elif tool.shape == "bull":
            z = _lowest_bull(qx, qy, a, d, R, tool.corner_radius_mm)
        else:
            raise ValueError(tool.shape)
        H[i0:i1, j0:j1] = np.minimum(H[i0:i1, j0:j1], z)
    return xs, ys, H


def removed_volume(motions, tools: dict, box, cell_mm: float = 0.1) -> float:
    """Removed volume (mm^3) of a box stock: per column, material from the lowest tool height
    (clipped to the stock) up to the top."""
    box = np.asarray(box, float)
    xs, ys, H = height_map(motions, tools, box, cell_mm)
    depth = box[5] - np.clip(H, box[2], box[5])
    cell = (box[3] - box[0]) / len(xs) * (box[4] - box[1]) / len(ys)
    return float(depth.sum() * cell)
