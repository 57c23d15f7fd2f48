"""Tools as solids: the polyhedra that circumscribe a cutter, its shank and its holder.

A tool is point sets whose convex hulls are its parts (``ToolSolid``, tip at the origin, axis
+z): every face at or outside the true surface, the farthest vertex at most ``tol_mm`` outside
(``tool_solid``), so the simulated part is never thicker than the real one. The sweep of such a
convex part along a straight path is exactly the hull of it at the path's points (``hull_of``);
``cut_off`` keeps what lies below a height above the tip (the rest is in the air).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import OrthoglideError
from ..machine import Tool

TOOL_TOLERANCE_MM = 0.05      # polygonal tools: farthest vertex outside the true surface (mm)


def _segments_for(radius_mm: float, tol_mm: float, span_rad: float) -> int:
    """Tangent-polygon segments over an arc so the vertices stand at most tol outside it; the
    bound is split between the meridian and the revolution (vertex radius R / (cos a cos b))."""
    if radius_mm <= 0:
        return 1
    c = 1.0 / math.sqrt(1.0 + tol_mm / radius_mm)   # cos a = cos b, product = R / (R + tol)
    half = math.acos(min(c, 1.0 - 1e-12))
    return max(1, math.ceil(span_rad / (2.0 * half)))


def revolution_count(radius_mm: float, tol_mm: float) -> int:
    """Sides of the polygon that circumscribes a circle of ``radius_mm`` within ``tol_mm`` (the
    revolution of ``revolve_profile``), at least 8."""
    # multiple of 4: flats face +-x and +-y, so axis-aligned slots come out exactly tool wide
    n = _segments_for(radius_mm, tol_mm, 2 * math.pi)
    return max(8, 4 * math.ceil(n / 4))


def _circumscribed_arc(cr, ch, rho, phi0, phi1, m):
    """Tangent polyline outside a circular arc of the profile: centre (cr, ch), radius rho, angle
    from the tool axis downwards phi0..phi1 (points r = cr + rho sin phi, h = ch - rho cos phi)."""
    d = (phi1 - phi0) / m
    mids = phi0 + d * (np.arange(m) + 0.5)
    rr = cr + rho * np.sin(mids) / math.cos(d / 2)
    hh = ch - rho * np.cos(mids) / math.cos(d / 2)
    pts = [(cr + rho * math.sin(phi0), ch - rho * math.cos(phi0))]
    pts += list(zip(rr, hh))
    pts.append((cr + rho * math.sin(phi1), ch - rho * math.cos(phi1)))
    return pts


def _ball_division(radius_mm: float, tol_mm: float) -> tuple[int, int]:
    """(meridian segments over the quarter circle, sides of the equator ring) with the fewest
    vertices whose farthest vertex is within tol of the sphere: the bound is
    R / (cos(d/2) cos(pi/n)) <= R + tol, and an even split between the two (``_segments_for``)
    rounds badly once n is a multiple of 4 (R 1.5875, tol 0.05: 99 vertices instead of 117)."""
    limit = radius_mm / (radius_mm + tol_mm)
    best = None
    for m in range(1, 64):
        cm = math.cos(math.pi / (4 * m))
        if cm <= limit:
            continue
        n = max(8, 4 * math.ceil(math.pi / math.acos(limit / cm) / 4 - 1e-9))
        d = math.pi / 2 / m
        rings = [radius_mm * math.sin(d * (i + 0.5)) / math.cos(d / 2) for i in range(m)]
        count = 1 + sum(_ring_sides(r, n, radius_mm) for r in rings) + 2 * n
        if best is None or count < best[0]:
            best = (count, m, n)
        if n == 8:
            break
    return best[1], best[2]


def _ring_sides(r: float, n: int, sphere_radius_mm: float | None) -> int:
    """Sides of a ring of radius r: n, or on a sphere fewer where r tan(pi/k) <= R tan(pi/n)
    (the vertex is then no farther off the sphere than at the equator, see revolve_profile)."""
    if not sphere_radius_mm or r >= sphere_radius_mm:
        return n
    k_min = math.pi / math.atan(sphere_radius_mm / r * math.tan(math.pi / n))
    return min(n, max(4, math.ceil(k_min - 1e-9)))


def tool_profile(tool: Tool, tol_mm: float = TOOL_TOLERANCE_MM, top_mm: float | None = None):
    """Circumscribed (radius, height above tip) profile of the cutting part, bottom to top,
    radius non-decreasing; ``top_mm`` defaults to the flute length."""
    R = tool.diameter_mm / 2.0
    top = tool.flute_length_mm if top_mm is None else top_mm
    if tool.shape == "flat":
        prof = [(R, 0.0)]
    elif tool.shape == "ball":
        m, _ = _ball_division(R, tol_mm)
        prof = _circumscribed_arc(0.0, R, R, 0.0, math.pi / 2, m)
    elif tool.shape == "bull":
        rc = tool.corner_radius_mm
        m = _segments_for(rc, tol_mm, math.pi / 2)
        prof = _circumscribed_arc(R - rc, rc, rc, 0.0, math.pi / 2, m)
    elif tool.shape in ("vee", "drill"):
        # a drill is a cylinder with a conical point: the same profile, the cone shorter
        cone_h = R / math.tan(math.radians(tool.tip_angle_deg) / 2.0)
        prof = [(0.0, 0.0), (R, cone_h)]
    else:
        raise OrthoglideError(f"T{tool.number}: unknown shape {tool.shape!r}")
    h_end = prof[-1][1]                      # the profile reaches the full radius R here
    if top >= h_end - 1e-12:
        if top > h_end + 1e-12:
            prof.append((R, top))           # the cylinder above the curved part
        return prof
    # flutes shorter than the curved part: cut the (linear between vertices) profile at the top
    hs, rs = [h for _, h in prof], [r for r, _ in prof]
    return [(r, h) for r, h in prof if h < top - 1e-12] + [(float(np.interp(top, hs, rs)), top)]


def revolve_profile(profile, n: int, sphere_radius_mm: float | None = None) -> np.ndarray:
    """Vertices of regular polygons around a profile, each scaled by 1/cos(pi/k) so it
    circumscribes its circle; the hull of consecutive rings then holds the true frustum between
    them (a convex combination of two polygons holding two discs holds the interpolated disc).
    On a sphere (``sphere_radius_mm``) a ring of radius r needs only n r / R sides: its outward
    step there is mostly along the surface: a vertex at r / cos(pi/k) lies sqrt(rho^2 + r^2
    tan^2(pi/k)) from the centre, no more than at the equator when r tan(pi/k) <= R tan(pi/n)."""
    pts = []
    for r, h in profile:
        if r <= 1e-12:
            pts.append(np.array([[0.0, 0.0, h]]))
            continue
        # r tan(pi/k) <= R tan(pi/n): the vertex is no farther off the sphere than at the equator
        k = _ring_sides(r, n, sphere_radius_mm)
        theta = 2 * np.pi * (np.arange(k) + 0.5) / k
        ring = np.stack([np.cos(theta), np.sin(theta)], 1) / math.cos(math.pi / k)
        pts.append(np.column_stack([r * ring, np.full(k, h)]))
    return np.vstack(pts)


@dataclass(frozen=True)
class ToolSolid:
    """A tool as point sets whose hulls are the solids: cutter (tip at the origin), shank, holder."""
    tool: Tool
    cutter_points: np.ndarray
    shank_points: np.ndarray | None
    holder_points: np.ndarray | None
    radius_mm: float                 # of the cutter
    reach_mm: float                  # flute length (cutter top above the tip)
    top_mm: float                    # highest point of shank/holder above the tip
    max_radius_mm: float             # widest part (holder or shank)
    tolerance_mm: float
    top_radius_mm: float = 0.0       # of the topmost part (holder, else shank): what holds it is wider


VEE_RELATIVE_TOLERANCE = 0.003   # a cone is one ring: make it fine, engraving cuts are shallow


def tool_solid(tool: Tool, tol_mm: float = TOOL_TOLERANCE_MM) -> ToolSolid:
    """The tool's cutter, shank and holder as circumscribed polyhedra within ``tol_mm``."""
    R = tool.diameter_mm / 2.0
    n = _ball_division(R, tol_mm)[1] if tool.shape == "ball" else revolution_count(R, tol_mm)
    if tool.shape == "vee":
        # the cut is as wide as the cone at the depth of cut: bound the error relative to it
        n = max(n, revolution_count(1.0, VEE_RELATIVE_TOLERANCE))
    cutter = revolve_profile(tool_profile(tool, tol_mm), n, R if tool.shape == "ball" else None)
    Lf = tool.flute_length_mm
    stick = tool.stick_out_mm if tool.stick_out_mm is not None else Lf + 10.0
    rs = (tool.shank_diameter_mm or tool.diameter_mm) / 2.0
    shank = None
    if stick > Lf + 1e-9:
        shank = revolve_profile([(rs, Lf), (rs, stick)], revolution_count(rs, tol_mm))
    holder, top, widest = None, max(stick, Lf), max(R, rs)
    if tool.holder_diameter_mm and tool.holder_length_mm > 0:
        rh = tool.holder_diameter_mm / 2.0
        holder = revolve_profile([(rh, stick), (rh, stick + tool.holder_length_mm)],
                                 revolution_count(rh, tol_mm))
        top, widest = stick + tool.holder_length_mm, max(widest, rh)
    return ToolSolid(tool, cutter, shank, holder, R, Lf, top, widest / math.cos(math.pi / n), tol_mm,
                     top_radius_mm=rh if holder is not None else rs)


def hull_of(points: np.ndarray, path: np.ndarray):
    """The sweep of a convex tool part (``points``, tip at the origin) along a path of tip
    positions (P, 3) whose hull it is: the hull of the part placed at every one of them."""
    import manifold3d as mf
    return mf.Manifold.hull_points((path[:, None, :] + points[None, :, :]).reshape(-1, 3))


def cut_off(points: np.ndarray, height_mm: float) -> np.ndarray:
    """The vertices of the hull of a tool part (``points``, tip at the origin, axis +z) cut off
    by the plane ``height_mm`` above its tip: the part below it."""
    import manifold3d as mf
    cut = mf.Manifold.hull_points(points).trim_by_plane((0.0, 0.0, -1.0), -height_mm)
    return np.array(cut.to_mesh64().vert_properties, dtype=np.float64)[:, :3]
